"""The RTI in closed loop with the nominal plant (RK4, `substeps` steps per sample, the
torque held), for the tests and the timing benchmark."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from pendubot_codegen.model import build_model

from .problem import Ocp, Reference
from .rti import Rti


@dataclass(frozen=True)
class NmpcRun:
    """Per sample k: x[k] the state the feedback saw (x has one more, the last state),
    u[k] the torque applied, the reference, the QP's status and iterations, the time of
    the preparation that built the QP and of the feedback; plan_x[k] (N+1 x 4), plan_u[k] (N)
    the RTI's prediction after that feedback."""
    dt: float
    x: np.ndarray
    u: np.ndarray
    x_ref: np.ndarray
    qp_status: np.ndarray
    qp_iterations: np.ndarray
    prep_s: np.ndarray
    feedback_s: np.ndarray
    plan_x: np.ndarray
    plan_u: np.ndarray


def run_closed_loop(ocp: Ocp, x0, reference: Callable[[int], Reference], samples: int,
                    u0: float = 0.0, substeps: int = 20) -> NmpcRun:
    """`samples` samples of the RTI from x0 (the torque before: u0); reference(k) is the
    reference from sample k on."""
    plant = build_model(ocp.plant, substeps=substeps)
    rti = Rti(ocp, reference(0))
    x, u = np.array(x0, float), float(u0)
    rti.reset(x, u)
    xs, rows = [x], []
    for k in range(samples):
        ref = reference(k)
        if ref is not rti.ref:
            rti.set_reference(ref)
            rti.rebuild()          # the QP of the new reference (as the C's feedback rebuilds it)
        s = rti.step(x, u)
        rows.append((s.u, s.qp_status, s.qp_iterations, s.prep_s, s.feedback_s, ref.x,
                     rti.plan_x, rti.plan_u))
        u = s.u
        x = plant.step(x, u, ocp.dt)
        xs.append(x)
    us, st, it, tp, tf, xr, px, pu = zip(*rows)
    return NmpcRun(ocp.dt, np.array(xs), np.array(us), np.array(xr), np.array(st),
                   np.array(it), np.array(tp), np.array(tf), np.array(px), np.array(pu))


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def reach_time(run: NmpcRun, target, tol: float = 0.05, measure: str = "angles") -> float:
    """The time from which the error to the target stays below tol; inf if the last state's
    is not. measure "angles": both angles' (wrapped) largest; "state": the Euclidean norm of
    the whole state's error (angles wrapped, rates in rad/s)."""
    e = run.x - np.asarray(target, float)
    e[:, [0, 2]] = wrap(e[:, [0, 2]])
    if measure == "angles":
        err = np.abs(e[:, [0, 2]]).max(axis=1)
    elif measure == "state":
        err = np.linalg.norm(e, axis=1)
    else:
        raise ValueError(f"measure = {measure!r}: must be 'angles' or 'state'")
    outside = np.nonzero(err >= tol)[0]
    if len(outside) and outside[-1] == len(err) - 1:
        return float("inf")
    return float((outside[-1] + 1) * run.dt) if len(outside) else 0.0

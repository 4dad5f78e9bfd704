"""Routes: the NMPC moving the pendubot from equilibrium to equilibrium, leg by leg
(issue 20, item 3), on the nominal plant (RK4 with `substeps` steps per sample).

A route is a list of the equilibria of Fig. 2 (pendubot_codegen.task.EQUILIBRIA), the
first the start. Leg i tracks equilibrium i + 1 from the moment leg i - 1 ended; a leg is
*reached* at the first sample from which the state stays within `tol_angle` (both angles,
wrapped) and `tol_rate` (both rates) of the reference for `settle` s, and *ends* `dwell` s
after that (held); a leg not reached within `leg_timeout` s ends the route incomplete. At
each leg's start the reference's angles move by whole turns to those nearest the state, so
a pendulum that went round once is not unwound.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pendubot_codegen.config import ConfigError
from pendubot_codegen.model import build_model
from pendubot_codegen.task import EQUILIBRIA

from .problem import Ocp, Reference, equilibrium_reference
from .rti import Rti


@dataclass(frozen=True)
class RouteSpec:
    legs: tuple          # equilibrium names, the first the start
    dwell: float = 2.0   # s held after a leg is reached
    settle: float = 0.5  # s within the tolerances that count as reached
    tol_angle: float = 0.05
    tol_rate: float = 0.5
    leg_timeout: float = 10.0


@dataclass(frozen=True)
class LegResult:
    target: str
    t_start: float
    t_reached: float | None   # None: not reached within leg_timeout
    t_end: float
    max_abs_u: float
    max_abs_du: float         # N m per sample
    within_bounds: bool
    final_error: tuple        # state minus reference at the leg's end (angles wrapped)

    @property
    def reached(self) -> bool:
        return self.t_reached is not None


@dataclass(frozen=True)
class RouteRun:
    spec: RouteSpec
    dt: float
    t: np.ndarray            # per sample
    x: np.ndarray            # the state each feedback saw
    u: np.ndarray
    x_ref: np.ndarray        # the reference of each sample
    leg: np.ndarray          # the leg index of each sample
    legs: tuple              # LegResult per leg

    @property
    def complete(self) -> bool:
        return len(self.legs) == len(self.spec.legs) - 1 and all(l.reached for l in self.legs)


def parse_route(text: str) -> tuple:
    """'down-down,mid,up-up' -> ('down-down', 'mid', 'up-up'); a bad name is named."""
    names = tuple(s.strip() for s in str(text).split(","))
    for n in names:
        if n not in EQUILIBRIA:
            raise ConfigError(f"--route: {n!r} is not an equilibrium (known: {', '.join(EQUILIBRIA)})")
    if len(names) < 2:
        raise ConfigError(f"--route = {text!r}: needs a start and at least one more equilibrium")
    for a, b in zip(names, names[1:]):
        if a == b:
            raise ConfigError(f"--route = {text!r}: {a!r} twice in a row (a leg must move)")
    return names


def check_spec(s: RouteSpec) -> None:
    for key, v, lo, hi in (("dwell", s.dwell, 0.0, 600.0), ("settle", s.settle, 0.0, 60.0),
                           ("tol_angle", s.tol_angle, 1e-6, math.pi), ("tol_rate", s.tol_rate, 1e-6, 100.0),
                           ("leg_timeout", s.leg_timeout, 0.01, 3600.0)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
            raise ConfigError(f"{key} = {v!r}: must be finite, from {lo:g} to {hi:g}")


def nearest_turn(x, x_ref) -> np.ndarray:
    """x_ref with its two angles moved by whole turns to the nearest of the state x's."""
    r = np.array(x_ref, float)
    for i in (0, 2):
        r[i] += 2 * math.pi * round((x[i] - r[i]) / (2 * math.pi))
    return r


def _error(x, r) -> np.ndarray:
    e = np.asarray(x, float) - r
    e[[0, 2]] = (e[[0, 2]] + math.pi) % (2 * math.pi) - math.pi
    return e


def run_route(ocp: Ocp, spec: RouteSpec, x0=None, u0: float = 0.0, substeps: int = 20,
              progress=None) -> RouteRun:
    """The route from x0 (default: at its first equilibrium)."""
    check_spec(spec)
    plant = build_model(ocp.plant, substeps=substeps)
    x = np.array(EQUILIBRIA[spec.legs[0]] if x0 is None else x0, float)
    u = float(u0)
    dt = ocp.dt
    settle_n = max(1, int(round(spec.settle / dt)))
    rti = None
    rows, legs, k = [], [], 0
    for li, name in enumerate(spec.legs[1:]):
        ref0 = equilibrium_reference(name)
        ref = Reference(nearest_turn(x, ref0.x), ref0.u)
        if rti is None:
            rti = Rti(ocp, ref)
            rti.reset(x, u)
        else:
            rti.set_reference(ref)
            rti.prepare()
        k0, inside, k_reached, k_end = k, 0, None, None
        timeout_n = int(round(spec.leg_timeout / dt))
        while True:
            s = rti.step(x, u)
            du = s.u - u
            rows.append((k * dt, x.copy(), s.u, du, ref.x.copy(), li))
            u = s.u
            x = plant.step(x, u, dt)
            k += 1
            e = _error(x, ref.x)
            ok = np.all(np.abs(e[[0, 2]]) < spec.tol_angle) and np.all(np.abs(e[[1, 3]]) < spec.tol_rate)
            inside = inside + 1 if ok else 0
            if k_reached is None and inside >= settle_n:
                k_reached = k - settle_n
                k_end = k_reached + max(settle_n, int(round(spec.dwell / dt)))
            if k_end is not None and k >= k_end:
                break
            if k_reached is None and k - k0 >= timeout_n:
                break
            if progress:
                progress(li, k)
        seg = rows[k0:]
        seg_u = np.array([r[2] for r in seg])
        seg_du = np.array([r[3] for r in seg])
        within = bool(np.all(seg_u <= ocp.u_max + 1e-12) and np.all(seg_u >= ocp.u_min - 1e-12)
                      and np.all(seg_du <= ocp.du_max + 1e-12) and np.all(seg_du >= ocp.du_min - 1e-12))
        legs.append(LegResult(name, k0 * dt, None if k_reached is None else k_reached * dt,
                              k * dt, float(np.max(np.abs(seg_u))), float(np.max(np.abs(seg_du))),
                              within, tuple(float(v) for v in _error(x, ref.x))))
        if k_reached is None:
            break
    t, xs, us, _, xr, lg = zip(*rows)
    return RouteRun(spec, dt, np.array(t), np.array(xs), np.array(us), np.array(xr),
                    np.array(lg), tuple(legs))


def route_metrics(run: RouteRun) -> dict:
    """The metrics JSON's content: per leg and the route's."""
    return {"route": list(run.spec.legs), "dwell_s": run.spec.dwell, "complete": run.complete,
            "duration_s": float(run.t[-1] + run.dt) if len(run.t) else 0.0,
            "legs": [{"target": l.target, "t_start_s": l.t_start, "reached": l.reached,
                      "time_to_reach_s": None if l.t_reached is None else l.t_reached - l.t_start,
                      "t_end_s": l.t_end, "max_abs_u": l.max_abs_u, "max_abs_du": l.max_abs_du,
                      "within_bounds": l.within_bounds, "final_error": list(l.final_error)}
                     for l in run.legs]}

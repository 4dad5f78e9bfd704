"""Closed-loop simulation: nonlinear plant (RK4, fine substeps), zero-order hold at T.

The controller is anything with `reset()` and `step(x) -> result` (result has
u, mode, iterations): the Python reference, or the generated C through ctypes.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from pendubot_codegen.config import Config, Plant
from pendubot_codegen import task
from pendubot_codegen.model import EQUILIBRIA, build_model

from pendubot.reference.angles import deviation
from pendubot.reference.supervisor import BALANCING, in_exit_region


def initial_state(cfg: Config, touch_q2: float | None = None,
                  touch_dq2: float | None = None) -> np.ndarray:
    """Down-down, with the gentle touch of the pendulum (angle offset and rate)."""
    s = cfg.simulation
    x0 = np.array(EQUILIBRIA["down-down"], float)
    x0[2] += s.touch_q2 if touch_q2 is None else touch_q2
    x0[3] += s.touch_dq2 if touch_dq2 is None else touch_dq2
    return x0


@dataclass
class Trajectory:
    t: np.ndarray        # K+1 sample times
    x: np.ndarray        # (K+1) x 4 measured states
    u: np.ndarray        # K torques (u[k] held over [t_k, t_k+1))
    mode: np.ndarray     # K
    iterations: np.ndarray
    status: np.ndarray
    T: float
    extra: dict = field(default_factory=dict)


def simulate(cfg: Config, controller, x0, duration: float, plant: Plant | None = None,
             input_offset: float = 0.0, stop_when=None) -> Trajectory:
    """Run `controller` on the plant from x0 for `duration` seconds.

    plant: the simulated plant's parameters (default: the design's), for
    mismatch tests. input_offset: a constant torque added at the plant input.
    """
    T = cfg.mpc.T
    model = build_model(plant or cfg.plant, substeps=cfg.simulation.substeps)
    K = int(round(duration / T))
    xs = np.zeros((K + 1, 4))
    us, modes, iters, stats = (np.zeros(K) for _ in range(4))
    xs[0] = x0
    controller.reset()
    for k in range(K):
        r = controller.step(xs[k])
        us[k], modes[k], iters[k], stats[k] = r.u, r.mode, r.iterations, int(r.status)
        xs[k + 1] = model.step(xs[k], r.u + input_offset, T)
        if stop_when is not None and stop_when(k, xs[: k + 2], modes[: k + 1]):
            K = k + 1
            break
    return Trajectory(t=np.arange(K + 1) * T, x=xs[: K + 1], u=us[:K], mode=modes[:K].astype(int),
                      iterations=iters[:K].astype(int), status=stats[:K].astype(int), T=T)


def metrics(traj: Trajectory, cfg: Config) -> dict:
    """The success figures of a run (see the README's metrics table)."""
    x_ref = task.x_ref(cfg.task.equilibrium)
    mode = traj.mode
    bal = mode == BALANCING
    # catches and falls (swing-up and brake are one side of it)
    switches = int(np.count_nonzero(np.diff(bal.astype(int)))) if len(mode) > 1 else 0
    first = int(np.argmax(bal)) if bal.any() else None
    last_on = None
    if bal.any():
        # start of the last balancing stretch
        idx = np.flatnonzero(np.diff(np.concatenate([[0], bal.astype(int)])) == 1)
        last_on = int(idx[-1])
    balanced = bool(
        bal.any() and bal[-1]
        and all(in_exit_region(traj.x[k], cfg.switching, x_ref)
                for k in range(last_on, len(traj.x))))
    err = deviation(traj.x[-1], x_ref)
    du = np.diff(np.concatenate([[0.0], traj.u]))
    du_bal = np.abs(du[bal]) if bal.any() else np.zeros(0)
    return {
        "switch_time_s": None if first is None else round(float(traj.t[first]), 10),
        "balanced": balanced,
        "final_error": [float(v) for v in err],
        "max_abs_final_angle_error": float(max(abs(err[0]), abs(err[2]))),
        "max_abs_u": float(np.abs(traj.u).max()) if len(traj.u) else 0.0,
        "max_abs_du_balancing": float(du_bal.max()) if du_bal.size else 0.0,
        "qp_iterations_max": int(traj.iterations.max()) if len(traj.u) else 0,
        "mode_switches": switches,
        "nonzero_status_steps": int(np.count_nonzero(traj.status)),
        "duration_s": float(traj.t[-1]),
    }


def write_csv(traj: Trajectory, path) -> None:
    """One row per sample: t, the four states, then the torque applied from t on."""
    K = len(traj.u)
    rows = np.column_stack([traj.t[:K], traj.x[:K], traj.u, traj.mode, traj.iterations,
                            traj.status])
    header = "t,q1,dq1,q2,dq2,u,mode,qp_iterations,status"
    fmt = ["%.4f"] + ["%.17g"] * 5 + ["%d"] * 3
    np.savetxt(path, rows, delimiter=",", header=header, comments="", fmt=fmt)


def json_safe(obj):
    """JSON has no NaN or infinity: an unknown figure is written as null."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def write_json(obj, path) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(obj, fh, indent=2, sort_keys=True, allow_nan=False)
        fh.write("\n")

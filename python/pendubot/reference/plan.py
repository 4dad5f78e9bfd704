"""Tracking the planned swing-up (pendubot_codegen.swingup_plan), the numpy twin of
plan_torque in runtime_c/pdb_controller.c.

The tracker's only memory is k, the plan's sample of this step (-1: off the plan).
In swing-up mode, each step:
  * off the plan and inside the start box (hanging near rest: |q1 + pi/2| and |q2|
    below start_angle, |dq1| and |dq2| below start_rate): k = 0;
  * on the plan, k past its end or the state more than `abort` rad (q1 or q2, wrapped)
    off x_k: off the plan (the energy law takes over: after a fall, a kick, or a
    plan that the rig did not follow);
  * on the plan: u = u_k + K_k (x - x_k), within the torque bounds and the rate
    bounds from the last torque; k += 1.
A hand-over to balancing (or a reset) puts the tracker off the plan.
"""
from __future__ import annotations

from pendubot_codegen.design import Design
from pendubot_codegen.task import EQUILIBRIA, START

from pendubot.reference.angles import wrap_scalar
from pendubot.reference.mpc import rate_limited


def in_start_box(x, design: Design) -> bool:
    """Hanging near rest, about the plan's start (task.START), whatever its end."""
    pl = design.config.swingup.plan
    x0 = EQUILIBRIA[START]
    return (abs(wrap_scalar(x[0] - x0[0])) < pl.start_angle
            and abs(wrap_scalar(x[2] - x0[2])) < pl.start_angle
            and abs(x[1]) < pl.start_rate and abs(x[3]) < pl.start_rate)


class PlanTracker:
    def __init__(self) -> None:
        self.k = -1

    def reset(self) -> None:
        self.k = -1

    def torque(self, x, u_prev: float, design: Design) -> float | None:
        """The tracking torque of this step, or None when off the plan."""
        L = design.plan_length
        if L == 0:
            return None
        pl = design.config.swingup.plan
        if self.k < 0 and in_start_box(x, design):
            self.k = 0
        if self.k < 0:
            return None
        if self.k >= L:
            self.k = -1
            return None
        xr = design.plan_x[self.k]
        e = [wrap_scalar(x[0] - xr[0]), x[1] - xr[1], wrap_scalar(x[2] - xr[2]), x[3] - xr[3]]
        if abs(e[0]) > pl.abort or abs(e[2]) > pl.abort:
            self.k = -1
            return None
        Kk = design.plan_K[self.k]
        u = float(design.plan_u[self.k])
        for i in range(4):
            u += float(Kk[i]) * e[i]
        self.k += 1
        return rate_limited(u, u_prev, design)

"""Tracking the planned swing-up (pendubot_codegen.swingup_plan), the numpy twin of
plan_torque and plan_climb in runtime_c/pdb_controller.c.

The tracker's memory is k, the plan's sample of this step (-1: off the plan), and the
rung: which plan of the ladder it tracks (design.plan_rungs: swingup.plan.alternates,
planned for other pendulum frictions with their own torque and rate fractions, and the
main plan in its place, in ascending order of friction). In swing-up mode, each step:
  * off the plan and inside the start box (hanging near rest: |q1 + pi/2| and |q2|
    below start_angle, |dq1| and |dq2| below start_rate): k = 0;
  * on the plan, k past its end or the state more than `abort` rad (q1 or q2, wrapped)
    off x_k: off the plan (the energy law takes over: after a fall, a kick, or a
    plan that the rig did not follow);
  * on the plan: u = u_k + K_k (x - x_k), within the torque bounds and the rate
    bounds from the last torque; k += 1.
A hand-over to balancing (or a reset) puts the tracker off the plan.

The ladder (issue 18, item 3: the pumping adapts to the energy the rig actually
gains). When a swing-up leaves its plan (the abort, or the end without a catch), the
pendulum's energy (the swing-up law's, swingup.energy, of the design's model) at that
state is compared with the equilibrium's plus swingup.plan.climb_margin (a plan left
late, with a large abort, may be left near the upright's energy without a catch: the
margin counts that as short). Short of it (the rig dissipates more than the plan
assumed: more pendulum friction, a heavier pendulum), the next swing-up tracks
the rung above, past the top the main plan again (a rung that fell short on a rig the
main plan suits, by a kick or a bad start, is not kept); not short (the pendulum went
over the top, or passed it too fast to be caught: less friction, or a joint that gains
energy), the rung below, at the bottom it stays. The rung is kept across falls and hand-overs (the
rig's friction stays), and only a reset (forget) returns to the main plan. Measured
on configs/campaigns/friction_wide.toml (docs/controller.md): one plan for 1e-2 N m s
at the full bounds fails half the nominal rigs (it overshoots them); the main plan
alone fails the rigs above 4e-3.
"""
from __future__ import annotations

from pendubot_codegen.design import Design
from pendubot_codegen.task import EQUILIBRIA, START

from pendubot.reference.angles import wrap_scalar
from pendubot.reference.mpc import rate_limited
from pendubot.reference.swingup import pendulum_energy


def in_start_box(x, design: Design) -> bool:
    """Hanging near rest, about the plan's start (task.START), whatever its end."""
    pl = design.config.swingup.plan
    x0 = EQUILIBRIA[START]
    return (abs(wrap_scalar(x[0] - x0[0])) < pl.start_angle
            and abs(wrap_scalar(x[2] - x0[2])) < pl.start_angle
            and abs(x[1]) < pl.start_rate and abs(x[3]) < pl.start_rate)


class PlanTracker:
    def __init__(self, design: Design | None = None) -> None:
        self.k = -1
        self.rung = 0      # the ladder's rung (design.plan_rungs): the main plan's
        if design is not None:
            self.forget(design)

    def reset(self) -> None:
        """Off the plan (a hand-over, a reset); the rung stays."""
        self.k = -1

    def forget(self, design: Design) -> None:
        """Back to the main plan (a reset: another rig, or a fresh start)."""
        self.rung = design.plan_start if design.plan_length else 0

    def _climb(self, x, design: Design) -> None:
        """The ladder's step on leaving the plan at x (the module's docstring)."""
        n = len(design.plan_rungs)
        if n < 2:
            return
        sc = design.config.swingup
        if (pendulum_energy(x, design.config.plant, sc.energy)
                < pendulum_energy(design.x_ref, design.config.plant, sc.energy)
                + sc.plan.climb_margin):
            self.rung = self.rung + 1 if self.rung + 1 < n else design.plan_start
        else:
            self.rung = max(self.rung - 1, 0)

    def torque(self, x, u_prev: float, design: Design) -> float | None:
        """The tracking torque of this step, or None when off the plan."""
        if design.plan_length == 0:
            return None
        px, pu, pK = design.plan_rungs[self.rung]
        L = int(pu.shape[0])
        pl = design.config.swingup.plan
        if self.k < 0 and in_start_box(x, design):
            self.k = 0
        if self.k < 0:
            return None
        if self.k >= L:
            self._climb(x, design)
            self.k = -1
            return None
        xr = px[self.k]
        e = [wrap_scalar(x[0] - xr[0]), x[1] - xr[1], wrap_scalar(x[2] - xr[2]), x[3] - xr[3]]
        if abs(e[0]) > pl.abort or abs(e[2]) > pl.abort:
            self._climb(x, design)
            self.k = -1
            return None
        Kk = pK[self.k]
        u = float(pu[self.k])
        for i in range(4):
            u += float(Kk[i]) * e[i]
        self.k += 1
        return rate_limited(u, u_prev, design)

"""The whole reference controller: supervisor + swing-up law + balancing MPC.

It keeps, between steps, the mode, the last applied torque u(k-1) (also through
the swing-up, so the rate bound holds at the hand-over) and the integrator of
q1 - q1* (wrapped; reset to 0 at each hand-over, clamped at +-mpc.integral.limit),
the regulated swing-up's SurplusState and the planned swing-up's PlanTracker
(plan.py: on the plan, its torque; off it, the energy law). A hand-over also needs the predictive
catch check (catch.py) when switching.catch_steps > 0. With [recovery], the energy law's
steps since it took over: past recovery.energy_time, or with the pendulum spinning, the
brake (supervisor.BRAKE) brings it to rest, and the swing-up starts again from there.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pendubot_codegen.design import Design

from pendubot.reference import supervisor
from pendubot.reference.catch import catch_ok
from pendubot.reference.angles import deviation
from pendubot.reference.mpc import BalancingMpc, Fallback, Status, rate_limited
from pendubot.reference import compensation
from pendubot.reference.estimator import AngleEstimator
from pendubot.reference.plan import PlanTracker
from pendubot.reference.swingup import SurplusState, pendulum_energy, swingup_torque


@dataclass
class StepResult:
    u: float
    mode: int
    status: Status
    iterations: int
    shortcut: bool
    fallback: Fallback
    rejected: int = 0     # step_angles: missing angle samples in a row (pdb_info_t.rejected)


class Controller:
    def __init__(self, design: Design, backend: str | None = None, **solver_overrides):
        self.d = design
        self.mpc = BalancingMpc(design, backend, **solver_overrides)
        self.estimator = AngleEstimator(design)
        self.surplus = SurplusState()
        self.plan = PlanTracker(design)
        self.comp = compensation.Compensator(design)
        self.compensate = compensation.enabled(design)
        self.energy_steps = design.config.recovery.energy_steps(design.config.mpc.T)
        self.reset()

    def reset(self) -> None:
        self.mode = supervisor.SWINGUP
        self.u_prev = 0.0
        self.eps = 0.0
        self.sw_steps = 0          # recovery: energy-law steps since the law took over
        self.surplus.reset()
        self.plan.reset()
        self.plan.forget(self.d)
        self.comp.forget()
        self.mpc.reset()
        self.estimator.reset()

    def set_history(self, mode: int, u_prev: float, eps: float = 0.0) -> None:
        """Bumpless transfer: continue from a known mode, last torque and integrator."""
        m = self.d.config.mpc
        modes = (supervisor.SWINGUP, supervisor.BALANCING) + (
            (supervisor.BRAKE,) if self.d.config.recovery.enabled else ())
        if mode not in modes:
            raise ValueError(f"mode = {mode!r}: must be one of "
                             + ", ".join(f"{k} ({supervisor.MODE_NAMES[k]})" for k in modes))
        if not (math.isfinite(u_prev) and m.u_min <= u_prev <= m.u_max):
            raise ValueError(f"u_prev = {u_prev!r}: must be finite and within "
                             f"[{m.u_min}, {m.u_max}]")
        if not math.isfinite(eps):
            raise ValueError(f"eps = {eps!r}: must be finite")
        lim = m.integral.limit
        self.mode, self.u_prev, self.eps = mode, float(u_prev), min(lim, max(-lim, float(eps)))
        self.sw_steps = 0
        self.plan.reset()
        self.comp.reset()

    def _recover_torque(self, x) -> float:
        """The torque outside balancing (pdb_controller.c, recover_torque): the plan, else
        the energy law (with [recovery]: for energy_time at most, and not while the
        pendulum spins), else the brake until the rest box. Moves self.mode between
        SWINGUP and BRAKE."""
        d = self.d
        m, sc, rc = d.config.mpc, d.config.swingup, d.config.recovery
        if self.mode == supervisor.BRAKE:
            if not supervisor.at_rest(x, rc):
                return rate_limited(supervisor.brake_torque(x, rc), self.u_prev, d)
            self.mode, self.sw_steps = supervisor.SWINGUP, 0   # the known phase
        u = self.plan.torque(x, self.u_prev, d)
        if u is not None:
            self.surplus.valid = False   # the energy law's last rate is stale after the plan
            self.sw_steps = 0
            return u
        if rc.enabled and (self.sw_steps >= self.energy_steps
                           or pendulum_energy(x, d.config.plant, sc.energy)
                           > sc.energy_target + self.surplus.surplus + rc.brake_energy):
            self.mode = supervisor.BRAKE   # not converging (no catch within its time), or spinning
            self.surplus.valid = False
            return rate_limited(supervisor.brake_torque(x, rc), self.u_prev, d)
        self.sw_steps += 1
        # the swing-up law is a saturated sign law: the rate bound is the MPC's, but
        # the torque bounds hold in every mode
        surplus = (self.surplus.update(x, sc, d.config.switching, d.config.plant, d.x_ref)
                   if sc.law == "regulated" else 0.0)
        return min(m.u_max, max(m.u_min, swingup_torque(x, d.config.plant, sc, d.x_ref,
                                                         surplus)))

    def mpc_state(self, x) -> np.ndarray:
        """The balancing controller's state: wrapped deviation, then the integrator."""
        e = deviation(x, self.d.x_ref)
        return np.append(e, self.eps) if self.d.integral else e

    def step(self, x) -> StepResult:
        d = self.d
        x = np.asarray(x, float)
        if x.shape != (4,):
            raise ValueError(f"measured state x has shape {x.shape}, expected (4,)")
        if not np.all(np.isfinite(x)):
            # the state is unknown: no law applies; bring the torque to 0 at the rate bound
            u = rate_limited(0.0, self.u_prev, d)
            self.u_prev = u
            self.comp.invalidate()
            return StepResult(u, self.mode, Status.NONFINITE_MEASUREMENT, 0, False,
                              Fallback.HOLD_RAMP)
        cost = supervisor.lq_cost(x, d.P[:4, :4], d.x_ref)
        new_mode = supervisor.next_mode(self.mode, x, d.config.switching, d.x_ref, cost)
        if (new_mode == supervisor.BALANCING and self.mode != supervisor.BALANCING
                and not catch_ok(x, self.u_prev, d)):
            new_mode = self.mode
        if new_mode == supervisor.BALANCING and self.mode != supervisor.BALANCING:
            self.eps = 0.0
            self.surplus.valid = False   # its last rate is stale after balancing
            self.plan.reset()
            self.comp.reset()
            self.mpc.reset()
        if new_mode != self.mode:
            self.sw_steps = 0            # a fall or a catch: the energy law's time starts again
        self.mode = new_mode
        if self.mode != supervisor.BALANCING:
            u = self._recover_torque(x)     # may move the mode to or from BRAKE
            res = StepResult(u, self.mode, Status.OK, 0, False, Fallback.NONE)
        else:
            e = self.mpc_state(x)
            if self.compensate:
                # the MPC plans in its own torque: the sum's rate bound holds from u_prev
                comp = self.comp.update(e, self.u_prev)
                r = self.mpc.solve(e, self.u_prev - comp)
                u = rate_limited(r.u + comp, self.u_prev, d)
            else:
                r = self.mpc.solve(e, self.u_prev)
                u = r.u
            res = StepResult(u, self.mode, r.status, r.iterations, r.shortcut, r.fallback)
            if d.integral:
                lim = d.config.mpc.integral.limit
                # the wrapped deviation, as the state is: a multi-turn encoder must not wind it up
                self.eps = min(lim, max(-lim, self.eps + float(deviation(x, d.x_ref)[0])))
        if not math.isfinite(res.u):  # never reached by construction; a last guard
            res.u = rate_limited(0.0, self.u_prev, d)
        self.u_prev = res.u
        return res

    def step_angles(self, q) -> StepResult:
        """The step from the two measured angles (rad): the estimator's state, then step().
        A pair the plausibility gate refuses is predicted through (estimator.py);
        res.rejected counts the missing samples in a row."""
        q = np.asarray(q, float)
        if q.shape != (2,):
            raise ValueError(f"measured angles q have shape {q.shape}, expected (2,)")
        u_prev = self.u_prev
        self.estimator.coulomb = self.comp.coulomb   # the friction the EKF models (coulomb_width)
        res = self.step(self.estimator.measure(q, self.mode, u_prev))
        res.rejected = self.estimator.missing
        self.estimator.after_step(res.u, res.mode, u_prev)
        return res

    def estimate(self) -> np.ndarray:
        """The state the last angle step handed to step() (a copy)."""
        return self.estimator.x_hat.copy()

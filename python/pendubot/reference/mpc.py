"""The balancing MPC of Algorithm 1, reference implementation (Python + DAQP or OSQP).

Each step: form the deviation state x = (x_meas - x*, eps), build the QP bounds
from the prediction matrices, and
  * if f = 0 is feasible, return it: with cost s f'f (s > 0) it is the exact optimum;
  * else solve the QP with the configured backend (DAQP or OSQP, warm-started
    from the previous step), and apply
    u = K x + f_0 (eq. 28 with the first perturbation).
When the solver fails, a documented fallback keeps the torque finite and inside
the bounds: the shifted tail of the last good perturbation sequence if it is still
feasible, else the LQ law saturated to the torque bounds and rate-limited.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pendubot_codegen.design import Design

from pendubot.reference.qpsolvers import make_qp
from pendubot.reference.status import Fallback, Status

__all__ = ["BalancingMpc", "MpcResult", "Status", "Fallback", "rate_limited"]


@dataclass
class MpcResult:
    u: float
    f: np.ndarray
    status: Status
    iterations: int
    shortcut: bool
    fallback: Fallback


def rate_limited(u: float, u_prev: float, design: Design) -> float:
    m = design.config.mpc
    u = min(max(u, m.u_min), m.u_max)
    return min(max(u, u_prev + m.du_min), u_prev + m.du_max)


class BalancingMpc:
    """Algorithm 1 with state (integrator, u(k-1), last perturbations) kept between steps."""

    def __init__(self, design: Design, backend: str | None = None, **solver_overrides):
        self.d = design
        self.k = design.K.reshape(-1)
        self.qp = make_qp(design, backend, **solver_overrides)
        self.feas_tol = 10 * max(design.config.solver.eps_abs, 1e-9)
        self.reset()

    def reset(self) -> None:
        self.f_prev = np.zeros(self.d.N)
        self.qp.reset()

    def solve(self, x: np.ndarray, u_prev: float) -> MpcResult:
        """One QP at augmented deviation state x (length n) and last torque u_prev."""
        d = self.d
        lo, hi = d.qp_bounds(x, u_prev)
        Kx = float(self.k @ x)
        if np.all(lo <= 0.0) and np.all(hi >= 0.0):
            f = np.zeros(d.N)
            self.f_prev = f
            return MpcResult(Kx, f, Status.OK, 0, True, Fallback.NONE)
        status, f, iters = self.qp.solve(lo, hi)
        if status == Status.OK:
            self.f_prev = f.copy()
            # the QP meets its bounds to the solver tolerance; the applied torque meets them exactly
            u = rate_limited(Kx + f[0], u_prev, d)
            return MpcResult(u, f, Status.OK, iters, False, Fallback.NONE)
        u, f_used, fb = self.fallback(x, u_prev, lo, hi)
        self.qp.reset()
        return MpcResult(u, f_used, status, iters, False, fb)

    def fallback(self, x, u_prev, lo, hi):
        """Shifted tail of the last good sequence if feasible now, else saturated LQ."""
        d = self.d
        tail = np.concatenate([self.f_prev[1:], [0.0]])
        r = d.Aqp @ tail
        if np.all(r >= lo - self.feas_tol) and np.all(r <= hi + self.feas_tol):
            self.f_prev = tail
            return rate_limited(float(self.k @ x) + tail[0], u_prev, d), tail, Fallback.SHIFTED_TAIL
        self.f_prev = np.zeros(d.N)
        return rate_limited(float(self.k @ x), u_prev, d), self.f_prev, Fallback.SATURATED_LQ

"""The balancing MPC of Algorithm 1, reference implementation (Python + OSQP).

Each step: form the deviation state x = (x_meas - x*, eps), build the QP bounds
from the prediction matrices, and
  * if f = 0 is feasible, return it: with cost s f'f (s > 0) it is the exact optimum;
  * else solve the QP with OSQP (warm-started from the previous step), and apply
    u = K x + f_0 (eq. 28 with the first perturbation).
When the solver fails, a documented fallback keeps the torque finite and inside
the bounds: the shifted tail of the last good perturbation sequence if it is still
feasible, else the LQ law saturated to the torque bounds and rate-limited.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import osqp

from pendubot_codegen.design import Design
from pendubot_codegen.qp import osqp_settings, qp_matrices


class Status(enum.IntEnum):
    """Step status; the C runtime uses the same numbers (pdb_status_t)."""
    OK = 0
    NONFINITE_MEASUREMENT = 1   # torque ramped toward 0 within the rate bound
    QP_MAX_ITER = 2             # fallback applied
    QP_INFEASIBLE = 3           # fallback applied
    QP_NONFINITE = 4            # fallback applied
    QP_FAILED = 5               # any other solver status; fallback applied


class Fallback(enum.IntEnum):
    NONE = 0
    SHIFTED_TAIL = 1
    SATURATED_LQ = 2
    HOLD_RAMP = 3


@dataclass
class MpcResult:
    u: float
    f: np.ndarray
    status: Status
    iterations: int
    shortcut: bool
    fallback: Fallback


def make_osqp(design: Design, **overrides) -> osqp.OSQP:
    P, A = qp_matrices(design)
    solver = osqp.OSQP()
    settings = osqp_settings(design)
    settings.update(overrides)
    # bounds at x = 0 just to set up; every step replaces l and u
    solver.setup(P, np.zeros(design.N), A, design.lo.copy(), design.hi.copy(), **settings)
    return solver


def rate_limited(u: float, u_prev: float, design: Design) -> float:
    m = design.config.mpc
    u = min(max(u, m.u_min), m.u_max)
    return min(max(u, u_prev + m.du_min), u_prev + m.du_max)


class BalancingMpc:
    """Algorithm 1 with state (integrator, u(k-1), last perturbations) kept between steps."""

    def __init__(self, design: Design, **osqp_overrides):
        self.d = design
        self.k = design.K.reshape(-1)
        self.solver = make_osqp(design, **osqp_overrides)
        self.feas_tol = 10 * max(design.config.solver.eps_abs, 1e-9)
        self.reset()

    def reset(self) -> None:
        self.f_prev = np.zeros(self.d.N)
        self.solver.warm_start(x=np.zeros(self.d.N), y=np.zeros(self.d.n_rows))

    def solve(self, x: np.ndarray, u_prev: float) -> MpcResult:
        """One QP at augmented deviation state x (length n) and last torque u_prev."""
        d = self.d
        lo, hi = d.qp_bounds(x, u_prev)
        Kx = float(self.k @ x)
        if np.all(lo <= 0.0) and np.all(hi >= 0.0):
            f = np.zeros(d.N)
            self.f_prev = f
            return MpcResult(Kx, f, Status.OK, 0, True, Fallback.NONE)
        self.solver.update(l=lo, u=hi)
        res = self.solver.solve(raise_error=False)
        st = res.info.status_val
        f = np.asarray(res.x, float)
        iters = int(res.info.iter)
        if st == osqp.SolverStatus.OSQP_SOLVED and np.all(np.isfinite(f)):
            self.f_prev = f.copy()
            # the QP meets its bounds to the solver tolerance; the applied torque meets them exactly
            u = rate_limited(Kx + f[0], u_prev, d)
            return MpcResult(u, f, Status.OK, iters, False, Fallback.NONE)
        if not np.all(np.isfinite(f)):
            status = Status.QP_NONFINITE
        elif st in (osqp.SolverStatus.OSQP_MAX_ITER_REACHED,
                    osqp.SolverStatus.OSQP_SOLVED_INACCURATE):
            # OSQP says "solved inaccurate" only when it stopped at the cap
            status = Status.QP_MAX_ITER
        elif st in (osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
                    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
            status = Status.QP_INFEASIBLE
        else:
            status = Status.QP_FAILED
        u, f_used, fb = self.fallback(x, u_prev, lo, hi)
        self.solver.warm_start(x=np.zeros(d.N), y=np.zeros(d.n_rows))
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

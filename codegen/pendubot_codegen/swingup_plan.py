"""The planned swing-up: an optimized torque sequence and its time-varying LQ.

Why a plan: the energy laws (eqs. 9-11, swingup.law) are sign laws whose pumping
depends on the model's energy; on a rig with other parameters or more friction
they stall or overshoot and the catch becomes a matter of luck (the campaigns of
issue 11). A plan optimized offline on the model and tracked by feedback puts
the pendulum at the mid equilibrium at a known time, at rest, where the catch is
easy, and the tracking feedback absorbs what the model got wrong. The target is
the task's x_ref (config [task], task.py): mid, up-up or up-down.

The plan (one nonlinear program, IPOPT through CasADi's Opti):
    min  sum u_k^2 + du_weight sum (u_k - u_k-1)^2 + arm_rate_weight sum dq1_k^2
         + velocity_weight sum (dq1_k^2 + dq2_k^2)   (defaults 10, 0.01 and 0)
    s.t. x_k+1 = F(x_k, u_k)   (RK4 of eqs. 4-5, `substeps` per sample, b2 =
                                 pendulum_friction), x_0 = down-down, x_M = x_f,
         |u_k| <= torque * bound, |u_k - u_k-1| <= rate * rate bound (u_-1 = u_M = 0),
         |q1_k - c_k| <= arm_range, c_k = q1_0 + (q1_f - q1_0) k / M,
with x_f = task.plan_target(x_0, x_ref): x_ref with its arm angle and the pendulum's
absolute angle moved by whole turns nearest to the start's (the same state; for mid
and up-up x_ref itself, for up-down q2 = -pi: the pendulum hangs throughout). The arm
stays within arm_range of the line from its start to its target (for mid, of its
start: the target arm angle is the start's).
Its samples are rounded to 12 significant digits (so the generated data does not
depend on the last bits of IPOPT's arithmetic), then the tracking gains come from
the Riccati recursion of the linearized plan (A_k, B_k the Jacobians of F):
    P_M = P (the balancing LQ's, its x block), K_k = -(r + B_k' P_k+1 B_k)^-1 B_k' P_k+1 A_k,
    P_k = Q + A_k' P_k+1 (A_k + B_k K_k),
and the tracking law is u = u_k + K_k (x - x_k), angles wrapped.

The ladder (swingup.plan.alternates, make_ladder): the same problem again for each
alternate's pendulum friction and torque and rate fractions, each with its own duration
(durations) and gains; the runtime tracks the next one after a swing-up that fell short
(python/pendubot/reference/plan.py).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .config import Config, PlanLadder, PlanRung
from .model import dynamics_expr, rk4_expr
from .task import START, plan_target, x_ref as equilibrium_state

DIGITS = 12        # significant digits kept of the plan's states and torques
IPOPT_ITER_MAX = 150    # the paper's plant converges in 25-35; an impossible plan fails fast
DURATION_STEP = 0.5     # s: the next duration tried when no plan exists within the last


class PlanError(RuntimeError):
    """IPOPT found no plan from any of its starting guesses."""


@dataclass(frozen=True)
class SwingUpPlan:
    x: np.ndarray      # (M + 1) x 4: planned states, x[0] down-down, x[M] x_ref (whole turns)
    u: np.ndarray      # M: planned torques, u[k] held over [t_k, t_k+1)
    K: np.ndarray      # M x 4: tracking gains, u = u[k] + K[k] (x - x[k])
    P0: np.ndarray     # 4 x 4: the recursion's cost-to-go at the start (reported)
    defect: float      # max |x_k+1 - F(x_k, u_k)| of the rounded plan
    cost: float        # the objective at IPOPT's solution

    @property
    def length(self) -> int:
        return int(self.u.shape[0])


def _round(a: np.ndarray) -> np.ndarray:
    """Each entry to DIGITS significant digits (zeros stay zeros)."""
    out = np.array(a, float)
    nz = out != 0
    mag = np.floor(np.log10(np.abs(out[nz])))
    scale = 10.0 ** (DIGITS - 1 - mag)
    out[nz] = np.round(out[nz] * scale) / scale
    return out


def plan_model(cfg: Config) -> ca.Function:
    """F(x, u): one sample of the plan's model (RK4, b2 = plan.pendulum_friction)."""
    pl = cfg.swingup.plan
    p = dataclasses.replace(cfg.plant, b2=pl.pendulum_friction)
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u")
    f = ca.Function("f", [x, u], [dynamics_expr(p, x, u)])
    return ca.Function("F", [x, u], [rk4_expr(f, x, u, cfg.mpc.T, pl.substeps)])


def _guess(M: int, T: float, x0: np.ndarray, xf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """IPOPT's starting point (q1, q2 along the plan): each angle rising from x0's to
    xf's as s^2 (mid: the pendulum only; up-up, up-down: the arm too), the arm swinging
    0.3 rad two times a second about that (the pumping a swing-up needs). One guess
    per duration: a failed solve costs 2-5 s here, and a longer duration is the
    likelier remedy."""
    s = np.linspace(0.0, 1.0, M + 1)
    return (x0[0] + (xf[0] - x0[0]) * s ** 2 + 0.3 * np.sin(2 * np.pi * (2.0 * M * T) * s),
            x0[2] + (xf[2] - x0[2]) * s ** 2)


def plan_problem(cfg: Config, F: ca.Function, M: int, x0: np.ndarray, xf: np.ndarray):
    """The plan's constraints (the module's docstring) on an Opti problem of M samples from
    x0 to xf: (opti, X (4 x M + 1), U (1 x M), dU (its changes, the ends' included)); the
    objective is the caller's."""
    m, pl = cfg.mpc, cfg.swingup.plan
    u_lo, u_hi = pl.torque * m.u_min, pl.torque * m.u_max
    du_lo, du_hi = pl.rate * m.du_min, pl.rate * m.du_max
    arm_path = x0[0] + (xf[0] - x0[0]) * np.linspace(0.0, 1.0, M + 1)
    opti = ca.Opti()
    X, U = opti.variable(4, M + 1), opti.variable(1, M)
    opti.subject_to(X[:, 0] == x0)
    opti.subject_to(X[:, M] == xf)
    for k in range(M):
        opti.subject_to(X[:, k + 1] == F(X[:, k], U[k]))
    opti.subject_to(opti.bounded(u_lo, U, u_hi))
    dU = ca.horzcat(U[0], U[1:] - U[:-1], -U[M - 1]) if M > 1 else ca.horzcat(U[0], -U[0])
    opti.subject_to(opti.bounded(du_lo, dU, du_hi))
    path = ca.DM(arm_path).T
    opti.subject_to(opti.bounded(path - pl.arm_range, X[0, :], path + pl.arm_range))
    return opti, X, U, dU


def _solve(cfg: Config, F: ca.Function, M: int, x_ref: np.ndarray):
    m, pl = cfg.mpc, cfg.swingup.plan
    x0 = equilibrium_state(START)
    xf = plan_target(x0, x_ref)
    q1_guess, q2_guess = _guess(M, m.T, x0, xf)
    opti, X, U, dU = plan_problem(cfg, F, M, x0, xf)
    J = ca.sumsqr(U) + pl.du_weight * ca.sumsqr(dU) + pl.arm_rate_weight * ca.sumsqr(X[1, :])
    if pl.velocity_weight > 0:   # (absent at 0: the same problem, to the bit, as before the key)
        J = J + pl.velocity_weight * (ca.sumsqr(X[1, :]) + ca.sumsqr(X[3, :]))
    opti.minimize(J)
    opti.set_initial(X[0, :], q1_guess)
    opti.set_initial(X[2, :], q2_guess)
    opti.solver("ipopt", {"print_time": False},
                {"print_level": 0, "sb": "yes", "max_iter": IPOPT_ITER_MAX, "tol": 1e-10})
    try:
        sol = opti.solve()
    except RuntimeError as exc:
        why = str(exc).splitlines()[-1] if str(exc) else "IPOPT failed"
        raise PlanError(f"IPOPT found no swing-up plan of {M * m.T:g} s ({why})") from None
    return (np.array(sol.value(X), float).reshape(4, M + 1).T,
            np.array(sol.value(U), float).reshape(M), float(sol.value(J)))


def tracking_gains(F: ca.Function, x: np.ndarray, u: np.ndarray, Qd, r: float,
                   P_end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The time-varying LQ along (x, u): gains K (M x 4) and P_0 (recursion above)."""
    xs, us = ca.SX.sym("x", 4), ca.SX.sym("u")
    Fx = F(xs, us)
    jac = ca.Function("plan_jacobian", [xs, us], [ca.jacobian(Fx, xs), ca.jacobian(Fx, us)])
    Q = np.diag(np.asarray(Qd, float))
    P = np.array(P_end, float)
    M = u.shape[0]
    K = np.zeros((M, 4))
    for k in range(M - 1, -1, -1):
        A, B = (np.array(v, float) for v in jac(x[k], u[k]))
        B = B.reshape(4, 1)
        Kk = -np.linalg.solve(r + B.T @ P @ B, B.T @ P @ A)
        K[k] = Kk.ravel()
        P = Q + A.T @ P @ (A + B @ Kk)
        P = 0.5 * (P + P.T)
    return K, P


_CACHE: dict = {}
_CACHE_MAX = 32


def make_plan(cfg: Config, P_end: np.ndarray, x_ref=None) -> SwingUpPlan:
    """The plan of cfg.swingup.plan from hanging to x_ref (default: the task's), tracked
    towards the balancing cost P_end (4 x 4).

    A pure function of the plant, the sample time, the bounds, [swingup.plan] and P_end:
    the result is kept for those (a design of another controller setting, e.g. in
    the configuration fuzz and the campaigns' variants, does not run IPOPT again)."""
    m = cfg.mpc
    P_end = np.ascontiguousarray(P_end, float)
    x_ref = np.array(equilibrium_state(cfg.task.equilibrium) if x_ref is None else x_ref, float)
    # the alternates are plans of their own (make_ladder): not this one's problem
    key = (cfg.plant, m.T, m.u_min, m.u_max, m.du_min, m.du_max,
           dataclasses.replace(cfg.swingup.plan, alternates=PlanLadder()), P_end.tobytes(),
           x_ref.tobytes())
    hit = _CACHE.get(key)
    if hit is None:
        hit = _make_plan(cfg, P_end, x_ref)
        for a in (hit.x, hit.u, hit.K, hit.P0):
            a.flags.writeable = False     # shared between designs
        if len(_CACHE) >= _CACHE_MAX:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = hit
    return hit


def rung_config(cfg: Config, rung: PlanRung) -> Config:
    """cfg with the main plan's problem moved to one alternate's friction and fractions."""
    pl = dataclasses.replace(cfg.swingup.plan, pendulum_friction=rung.pendulum_friction,
                             torque=rung.torque, rate=rung.rate, alternates=PlanLadder())
    return dataclasses.replace(cfg, swingup=dataclasses.replace(cfg.swingup, plan=pl))


def make_ladder(cfg: Config, P_end: np.ndarray, x_ref=None) -> tuple[SwingUpPlan, ...]:
    """The alternate plans of swingup.plan.alternates, in their (ascending friction) order:
    each the main plan's problem with its pendulum friction, torque and rate, its own
    duration found as the main plan's is (durations)."""
    plans = []
    for i, r in enumerate(cfg.swingup.plan.alternates.rungs):
        try:
            plans.append(make_plan(rung_config(cfg, r), P_end, x_ref))
        except PlanError as exc:
            raise PlanError(f"swingup.plan.alternates[{i}] (pendulum_friction = "
                            f"{r.pendulum_friction!r}, torque = {r.torque!r}, rate = {r.rate!r}): "
                            f"{str(exc).split(': allow')[0]}: give it more torque or rate, allow "
                            "more time (swingup.plan.duration_max) or remove it") from None
    return tuple(plans)


def durations(cfg: Config) -> list[int]:
    """The plan lengths tried, in samples: duration, then DURATION_STEP longer each time,
    up to duration_max (a heavier or weaker rig needs more swings)."""
    pl, T = cfg.swingup.plan, cfg.mpc.T
    first = int(round(pl.duration / T))
    step = max(1, int(round(DURATION_STEP / T)))
    last = max(first, int(math.floor(pl.duration_max / T + 1e-9)))
    return list(range(first, last + 1, step))


def _make_plan(cfg: Config, P_end: np.ndarray, x_ref: np.ndarray) -> SwingUpPlan:
    pl = cfg.swingup.plan
    F = plan_model(cfg)
    fails = []
    for M in durations(cfg):
        try:
            x, u, cost = _solve(cfg, F, M, x_ref)
            break
        except PlanError as exc:
            fails.append(str(exc))
    else:
        raise PlanError(f"no swing-up plan within {pl.duration_max:g} s ({fails[-1]}): allow "
                        "more torque (swingup.plan.torque), more time (swingup.plan.duration_max) "
                        "or turn the plan off (swingup.plan.enabled = false)")
    M = u.shape[0]
    x, u = _round(x), _round(u)
    defect = max(float(np.max(np.abs(np.array(F(x[k], u[k]), float).ravel() - x[k + 1])))
                 for k in range(M))
    K, P0 = tracking_gains(F, x, u, pl.q.v, pl.r, P_end)
    return SwingUpPlan(x=x, u=u, K=K, P0=P0, defect=defect, cost=cost)

"""The design stage: Config -> Design, the one contract read by Python and C alike."""
from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field

import numpy as np

from . import lqr
from .config import Config, ConfigError
from .linearize import linearize, zoh
from .model import build_model, thetas
from .prediction import predictions
from .swingup_plan import make_ladder, make_plan   # PlanError is a RuntimeError
from .terminal_set import size_terminal_set
from . import task


@dataclass(frozen=True)
class Design:
    """Everything the balancing MPC, the swing-up law and the supervisor need.

    Convention: u = K x for the deviation state x = (q1 - q1*, dq1, q2 - q2*, dq2
    [, eps]), angles wrapped to (-pi, pi]; eps is the integrator of q1 - q1*.

    The QP of Algorithm 1 in f (N perturbations) is
        min  s f'f   s.t.  lo - Lx x - Lu u_prev <= Aqp f <= hi - Lx x - Lu u_prev
    with rows [amplitude (N); rate (N or N+1); terminal (n_W)].
    """
    config: Config
    # model and linearization (eqs. 4-8)
    thetas: np.ndarray        # theta1..theta5
    x_ref: np.ndarray         # x* (4)
    u_ref: float
    A: np.ndarray
    B: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    # plain LQ (eqs. 12-15), reported for reference
    K_lq: np.ndarray          # 1 x 4
    P_lq: np.ndarray          # 4 x 4
    # the MPC's prediction system: augmented with the integrator when enabled (eq. 27)
    integral: bool
    A_mpc: np.ndarray         # n x n
    B_mpc: np.ndarray         # n x 1
    Q_mpc: np.ndarray
    K: np.ndarray             # 1 x n
    P: np.ndarray             # n x n
    Phi: np.ndarray           # A_mpc + B_mpc K
    # predictions (eqs. 19-24)
    M: np.ndarray
    Nu: np.ndarray
    Mdu: np.ndarray
    Ndu: np.ndarray
    G: np.ndarray
    H: np.ndarray
    s: float
    # terminal set (eq. 23)
    W: np.ndarray
    alpha_lo: np.ndarray
    alpha_hi: np.ndarray
    terminal_modes: tuple
    terminal_scale: float
    # the stacked QP
    Aqp: np.ndarray
    Lx: np.ndarray
    Lu: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    # the planned swing-up (swingup_plan.py), empty when swingup.plan.enabled is false
    plan_x: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))   # (L + 1) x 4
    plan_u: np.ndarray = field(default_factory=lambda: np.zeros(0))        # L
    plan_K: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))   # L x 4
    # its alternates (swingup.plan.alternates, make_ladder), one after the other: plan i
    # has ladder_len[i] samples, its states ladder_len[i] + 1 rows of ladder_x
    ladder_len: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    ladder_x: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    ladder_u: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ladder_K: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))

    @property
    def equilibrium(self) -> str:
        """The task's equilibrium (config [task]); x_ref is its state."""
        return self.config.task.equilibrium

    @property
    def pendulum_ref(self) -> float:
        """The pendulum's absolute angle q1* + q2* at x_ref (mid: pi/2, up-down: 3 pi/2)."""
        return task.pendulum_angle(self.x_ref)

    @property
    def pendulum_up(self) -> bool:
        """Whether the pendulum stands up at x_ref (mid, up-up) or hangs (up-down)."""
        return task.pendulum_up(self.x_ref)

    @property
    def plan_length(self) -> int:
        return int(self.plan_u.shape[0])

    @functools.cached_property
    def plan_rungs(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """(x, u, K) of every plan of the ladder in ascending order of its pendulum friction:
        the alternates, with the main plan at plan_start; [] without a plan."""
        if self.plan_length == 0:
            return []
        alts = []
        ox = ou = 0
        for L in self.ladder_len.tolist():
            alts.append((self.ladder_x[ox:ox + L + 1], self.ladder_u[ou:ou + L],
                         self.ladder_K[ou:ou + L]))
            ox, ou = ox + L + 1, ou + L
        s = self.plan_start
        return alts[:s] + [(self.plan_x, self.plan_u, self.plan_K)] + alts[s:]

    @property
    def plan_start(self) -> int:
        """The main plan's rung (the alternates with less pendulum friction are below it):
        where the ladder starts after a reset."""
        pl = self.config.swingup.plan
        return sum(r.pendulum_friction < pl.pendulum_friction for r in pl.alternates.rungs)

    @property
    def n(self) -> int:
        return self.Phi.shape[0]

    @property
    def N(self) -> int:
        return self.config.mpc.N

    @property
    def n_rows(self) -> int:
        return self.Aqp.shape[0]

    @property
    def row_kinds(self) -> dict[str, slice]:
        N, nr = self.N, self.Mdu.shape[0]
        return {"amplitude": slice(0, N), "rate": slice(N, N + nr),
                "terminal": slice(N + nr, self.n_rows)}

    def qp_bounds(self, x: np.ndarray, u_prev: float) -> tuple[np.ndarray, np.ndarray]:
        """l, u of the QP at deviation state x (length n) and the last applied torque."""
        off = self.Lx @ x + self.Lu * u_prev
        return self.lo - off, self.hi - off


class DesignError(ConfigError):
    """A design stage failed numerically on a configuration that passed the loader's
    checks: one line naming the stage and the keys that drive it (exit 2)."""


_PLANT = "plant.* (masses, lengths, inertias, friction, g), task.equilibrium"
_STAGE_KEYS = {
    "model": _PLANT,
    "discretization (ZOH)": "mpc.T, " + _PLANT,
    "LQ (Riccati equation)": "mpc.Q, mpc.r, mpc.T, " + _PLANT,
    "MPC LQ with integrator (Riccati equation)":
        "mpc.Q, mpc.r, mpc.integral.weight, mpc.integral.enabled, mpc.T, " + _PLANT,
    "predictions": "mpc.N, mpc.junction_rate_row (with the LQ's mpc.Q, mpc.r)",
    "terminal set": "mpc.u_min, mpc.u_max, mpc.du_min, mpc.du_max, mpc.terminal_set.method, "
                    "mpc.terminal_set.polygon_sides_max (with the LQ's mpc.Q, mpc.r, mpc.T)",
    "QP": "mpc.N, mpc.u_min, mpc.u_max, mpc.du_min, mpc.du_max, mpc.Q, mpc.r",
    "swing-up plan": "swingup.plan.* (duration, torque, rate, arm_range, pendulum_friction), "
                     "task.equilibrium, "
                     "mpc.u_min, mpc.u_max, mpc.du_min, mpc.du_max, mpc.T, " + _PLANT,
    "swing-up plan (alternates)": "swingup.plan.alternates, swingup.plan.* (duration, "
                                  "duration_max, arm_range), task.equilibrium, mpc.u_min, "
                                  "mpc.u_max, mpc.du_min, mpc.du_max, mpc.T, " + _PLANT,
}
# the Riccati solution is checked against eq. (15) to this relative residual
DARE_RESIDUAL_MAX = 1e-6
# x_ref must be an equilibrium of the model at u_ref = 0: |f(x_ref, 0)| below this (rad/s^2)
EQUILIBRIUM_RESIDUAL_MAX = 1e-9


def _fail(stage: str, why: str):
    why = " ".join(str(why).split()) or "no reason given"
    return DesignError(f"design stage '{stage}' failed: {why} (driven by {_STAGE_KEYS[stage]})")


def _run(stage: str, fn, *args, **kw):
    """fn(*args) with every numerical failure turned into the stage's one-line error."""
    try:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            out = fn(*args, **kw)
    except DesignError:
        raise
    except (ArithmeticError, ValueError, np.linalg.LinAlgError, RuntimeError, MemoryError) as exc:
        raise _fail(stage, f"{type(exc).__name__}: {exc}") from None
    return out


def _finite(stage: str, **arrays) -> None:
    for name, a in arrays.items():
        if not np.all(np.isfinite(np.asarray(a, dtype=float))):
            raise _fail(stage, f"{name} is not finite")


def _lq(stage: str, A, B, Q, r):
    K, P, eig = _run(stage, lqr.dlqr, A, B, Q, r)
    _finite(stage, K=K, P=P)
    res = _run(stage, lqr.dare_residual, A, B, Q, r, P)
    if not (np.isfinite(res) and res <= DARE_RESIDUAL_MAX):
        raise _fail(stage, f"the Riccati solution misses eq. (15) by {res:.3g} (relative; "
                    f"at most {DARE_RESIDUAL_MAX:g}): the weights are too far apart for this plant")
    rad = float(np.abs(eig).max())
    if not rad < 1.0:
        raise _fail(stage, f"the closed loop is not Schur stable (spectral radius {rad:.6g})")
    return K, P


def make_design(cfg: Config) -> Design:
    """Linearize at the task's equilibrium x_ref (u_ref = 0), discretize, design LQ
    (+ integrator), predictions, terminal set and the swing-up plan to x_ref.

    A stage that fails numerically raises DesignError (a ConfigError) naming the
    stage and the configuration keys that drive it."""
    m = cfg.mpc
    model = _run("model", build_model, cfg.plant)
    x_ref = task.x_ref(cfg.task.equilibrium)
    res = float(np.abs(np.array(_run("model", model.f, x_ref, 0.0), float)).max())
    if not res <= EQUILIBRIUM_RESIDUAL_MAX:
        raise _fail("model", f"x_ref = {x_ref.tolist()} is not an equilibrium at u = 0 "
                    f"(|f(x_ref, 0)| = {res:.3g})")
    A, B = _run("model", linearize, model, x_ref, 0.0)
    _finite("model", A=A, B=B)
    Ad, Bd = _run("discretization (ZOH)", zoh, A, B, m.T)
    _finite("discretization (ZOH)", Ad=Ad, Bd=Bd)
    Q = m.Q_array
    K_lq, P_lq = _lq("LQ (Riccati equation)", Ad, Bd, Q, m.r)
    if m.integral.enabled:
        C_int = np.array([[1.0, 0.0, 0.0, 0.0]])
        A_mpc, B_mpc = lqr.augment_integrator(Ad, Bd, C_int)
        Q_mpc = np.zeros((5, 5))
        Q_mpc[:4, :4] = Q
        Q_mpc[4, 4] = m.integral.weight
        K, P = _lq("MPC LQ with integrator (Riccati equation)", A_mpc, B_mpc, Q_mpc, m.r)
    else:
        A_mpc, B_mpc, Q_mpc = Ad, Bd, Q
        K, P = K_lq, P_lq
    Phi = A_mpc + B_mpc @ K
    pr = _run("predictions", predictions, Phi, B_mpc, K, P, m.r, m.N, junction=m.junction_rate_row)
    _finite("predictions", M=pr.M, Nu=pr.Nu, Mdu=pr.Mdu, Ndu=pr.Ndu, G=pr.G, H=pr.H, s=pr.s)
    ts = _run("terminal set", size_terminal_set, Phi, K, P, m.u_min, m.u_max, m.du_min, m.du_max,
              method=m.terminal_set.method, max_sides=m.terminal_set.polygon_sides_max)
    _finite("terminal set", W=ts.W, alpha_hi=ts.alpha_hi)
    if not np.all(ts.alpha_hi > 0):
        raise _fail("terminal set", f"a face's distance came out {ts.alpha_hi.min():.3g} (must be > 0)")
    nr = pr.Mdu.shape[0]
    Aqp = np.vstack([pr.Nu, pr.Ndu, ts.W @ pr.H])
    Lx = np.vstack([pr.M, pr.Mdu, ts.W @ pr.G])
    # u0 = [-u(k-1), 0, ...] enters the first rate row (eq. 22)
    Lu = np.zeros(Aqp.shape[0])
    Lu[m.N] = -1.0
    lo = np.concatenate([np.full(m.N, m.u_min), np.full(nr, m.du_min), ts.alpha_lo])
    hi = np.concatenate([np.full(m.N, m.u_max), np.full(nr, m.du_max), ts.alpha_hi])
    _finite("QP", Aqp=Aqp, Lx=Lx)
    # DAQP normalizes every row (export.daqp_ldp): none may vanish
    norms = np.linalg.norm(Aqp, axis=1)
    if not (pr.s > 0 and np.all(norms > 1e-300 * max(1.0, float(norms.max())))):
        raise _fail("QP", "a row of the QP's constraint matrix vanishes, or S = s I has s <= 0")
    plan = {}
    if cfg.swingup.plan.enabled:
        pl = _run("swing-up plan", make_plan, cfg, P[:4, :4], x_ref)
        _finite("swing-up plan", x=pl.x, u=pl.u, K=pl.K)
        plan = {"plan_x": pl.x, "plan_u": pl.u, "plan_K": pl.K}
        ladder = _run("swing-up plan (alternates)", make_ladder, cfg, P[:4, :4], x_ref)
        if ladder:
            for i, a in enumerate(ladder):
                _finite(f"swing-up plan (alternate {i})", x=a.x, u=a.u, K=a.K)
            plan.update(ladder_len=np.array([a.length for a in ladder], dtype=np.int64),
                        ladder_x=np.vstack([a.x for a in ladder]),
                        ladder_u=np.concatenate([a.u for a in ladder]),
                        ladder_K=np.vstack([a.K for a in ladder]))
    return Design(
        **plan, config=cfg, thetas=np.array(thetas(cfg.plant)), x_ref=x_ref, u_ref=0.0,
        A=A, B=B, Ad=Ad, Bd=Bd, K_lq=K_lq, P_lq=P_lq,
        integral=m.integral.enabled, A_mpc=A_mpc, B_mpc=B_mpc, Q_mpc=Q_mpc, K=K, P=P, Phi=Phi,
        M=pr.M, Nu=pr.Nu, Mdu=pr.Mdu, Ndu=pr.Ndu, G=pr.G, H=pr.H, s=pr.s,
        W=ts.W, alpha_lo=ts.alpha_lo, alpha_hi=ts.alpha_hi, terminal_modes=ts.modes,
        terminal_scale=ts.scale, Aqp=Aqp, Lx=Lx, Lu=Lu, lo=lo, hi=hi)


def design_arrays(d: Design) -> dict[str, np.ndarray | float | bool]:
    """The numeric fields of a Design by name (for export and hashing)."""
    out = {}
    for f in dataclasses.fields(d):
        if f.name in ("config", "terminal_modes"):
            continue
        out[f.name] = getattr(d, f.name)
    return out

"""The NMPC of issue 20 (python/pendubot/nmpc/, docs/nmpc.md) against independent truths:

- the Riccati interior-point QP solver against DAQP on the full sparse QP (equality rows for
  the dynamics, assembled here from the stage lists, not by the condensing code) and against
  the KKT conditions checked here, on random feasible instances with active rows;
- unconstrained, with the DARE's P at the end: every stage's input is scipy's LQ gain;
- the shooting map's Jacobians against central differences of the map itself;
- the forced reference against the model's f = 0;
- the RTI iterated on one state against IPOPT on the plain (x, u) transcription;
- a closed loop on the paper's plant from mid to the top within the bounds, and a move of
  the reference to a forced equilibrium;
- the configuration's [controller] and [nmpc] errors naming the key and the value.
"""
from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import solve_discrete_are

from pendubot_codegen.config import ConfigError, config_from_dict, load_config
from pendubot_codegen.model import build_model

from pendubot.nmpc import condensed, riccati_ipm
from pendubot.nmpc.closed_loop import reach_time, run_closed_loop
from pendubot.nmpc.dynamics import stage_functions
from pendubot.nmpc.nlp import solve_nlp
from pendubot.nmpc.problem import Reference, equilibrium_reference, forced_reference, ocp_from_config
from pendubot.nmpc.qp import OcpQp
from pendubot.nmpc.rti import Rti

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "configs" / "paper.toml"
TOP = np.array([np.pi / 2, 0.0, 0.0, 0.0])
MID = np.array([-np.pi / 2, 0.0, np.pi, 0.0])


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


# --- random stage QPs ---------------------------------------------------------------------

def random_qp(rng, N=15, nz=5, nv=1, m=4) -> tuple[OcpQp, np.ndarray]:
    """A feasible stage QP with rows made tight by a strong linear cost: a random point
    (z0, v*) and its trajectory satisfy every row with a slack in [0, 0.3)."""
    def pd(n):
        X = rng.standard_normal((n, n))
        return X @ X.T / n + 0.1 * np.eye(n)
    A = [np.eye(nz) + 0.1 * rng.standard_normal((nz, nz)) for _ in range(N)]
    B = [rng.standard_normal((nz, nv)) for _ in range(N)]
    b = [0.1 * rng.standard_normal(nz) for _ in range(N)]
    z0 = 0.3 * rng.standard_normal(nz)
    vs = 0.3 * rng.standard_normal((N, nv))
    zs = [z0]
    for k in range(N):
        zs.append(A[k] @ zs[k] + B[k] @ vs[k] + b[k])
    Gz = [rng.standard_normal((m, nz)) for _ in range(N + 1)]
    Gv = [rng.standard_normal((m, nv)) for _ in range(N)] + [np.zeros((m, nv))]
    h = [Gz[k] @ zs[k] + (Gv[k] @ vs[k] if k < N else 0) + 0.3 * rng.random(m) for k in range(N + 1)]
    qp = OcpQp(Q=[pd(nz) for _ in range(N + 1)], q=[5 * rng.standard_normal(nz) for _ in range(N + 1)],
               R=[pd(nv) for _ in range(N)], S=[0.1 * rng.standard_normal((nv, nz)) for _ in range(N)],
               r=[5 * rng.standard_normal(nv) for _ in range(N)], A=A, B=B, b=b, Gz=Gz, Gv=Gv, h=h)
    return qp, z0


def sparse_qp(qp: OcpQp, z0):
    """The QP in w = (z_1..z_N, v_0..v_{N-1}): 1/2 w'Hw + g'w, E w = e, G w <= h, assembled
    stage by stage here (independent of the solvers' code)."""
    N, nz, nv = qp.N, qp.nz, qp.nv
    nZ = N * nz
    n = nZ + N * nv
    iz = lambda k: slice((k - 1) * nz, k * nz)                    # noqa: E731, k >= 1
    iv = lambda k: slice(nZ + k * nv, nZ + (k + 1) * nv)          # noqa: E731
    H, g = np.zeros((n, n)), np.zeros(n)
    E, e = np.zeros((nZ, n)), np.zeros(nZ)
    G_rows, h_rows = [], []
    for k in range(N + 1):
        if k >= 1:
            H[iz(k), iz(k)] += qp.Q[k]
            g[iz(k)] += qp.q[k]
        if k < N:
            H[iv(k), iv(k)] += qp.R[k]
            g[iv(k)] += qp.r[k] + (qp.S[k] @ z0 if k == 0 else 0)
            if k >= 1:
                H[iv(k), iz(k)] += qp.S[k]
                H[iz(k), iv(k)] += qp.S[k].T
            # z_{k+1} - A z_k - B v_k = b_k
            r = slice(k * nz, (k + 1) * nz)
            E[r, iz(k + 1)] = np.eye(nz)
            E[r, iv(k)] = -qp.B[k]
            if k >= 1:
                E[r, iz(k)] = -qp.A[k]
                e[r] = qp.b[k]
            else:
                e[r] = qp.b[k] + qp.A[k] @ z0
        Gk = np.zeros((len(qp.h[k]), n))
        hk = qp.h[k].copy()
        if k >= 1:
            Gk[:, iz(k)] = qp.Gz[k]
        else:
            hk = hk - qp.Gz[k] @ z0
        if k < N:
            Gk[:, iv(k)] = qp.Gv[k]
        G_rows.append(Gk)
        h_rows.append(hk)
    return H, g, E, e, np.vstack(G_rows), np.concatenate(h_rows)


def dense_truth(qp: OcpQp, z0):
    """DAQP on the sparse QP, the dynamics as equality rows: (z_1..N, v)."""
    import daqp
    H, g, E, e, G, h = sparse_qp(qp, z0)
    A = np.vstack([E, G])
    hi = np.concatenate([e, h])
    lo = np.concatenate([e, np.full(len(h), -1e30)])
    sense = np.concatenate([np.full(len(e), 5), np.zeros(len(h))]).astype(np.intc)  # 5: equality
    x, _f, flag, _info = daqp.solve(H, g, A, hi, lo, sense, primal_tol=1e-12)
    assert flag == 1
    N, nz = qp.N, qp.nz
    return np.asarray(x[:N * nz]).reshape(N, nz), np.asarray(x[N * nz:]).reshape(N, qp.nv)


def active_rows(qp, sol, tol=1e-7) -> int:
    return sum(int(np.sum(l > tol)) for l in sol.lam)


@pytest.mark.parametrize("seed", range(6))
def test_riccati_ipm_equals_the_dense_solution(seed):
    qp, z0 = random_qp(np.random.default_rng(seed))
    sol = riccati_ipm.solve(qp, z0, tol=1e-12)
    assert sol.status == 0
    assert active_rows(qp, sol) >= 2               # the rows matter on these instances
    z, v = dense_truth(qp, z0)
    assert np.abs(sol.v - v).max() <= 1e-8
    assert np.abs(sol.z[1:] - z).max() <= 1e-8
    assert np.array_equal(sol.z[0], z0)
    # the condensed DAQP fallback on the same QP
    dsol = condensed.solve(qp, z0)
    assert dsol.status == 0
    assert np.abs(dsol.v - v).max() <= 1e-8


@pytest.mark.parametrize("seed", range(3))
def test_riccati_ipm_satisfies_the_kkt_conditions(seed):
    qp, z0 = random_qp(np.random.default_rng(100 + seed), N=25)
    sol = riccati_ipm.solve(qp, z0, tol=1e-12)
    H, g, E, e, G, h = sparse_qp(qp, z0)
    w = np.concatenate([sol.z[1:].reshape(-1), sol.v.reshape(-1)])
    lam = np.concatenate(sol.lam)
    nu = -sol.pi[1:].reshape(-1)            # pi multiplies A z + B v + b - z_{k+1}: E's rows negated
    assert np.abs(H @ w + g + E.T @ nu + G.T @ lam).max() <= 1e-8          # stationarity
    assert np.abs(E @ w - e).max() <= 1e-10                               # dynamics
    assert (G @ w - h).max() <= 1e-10                                     # rows
    assert lam.min() >= 0
    assert np.abs(lam * (h - G @ w)).max() <= 1e-10                       # complementarity


def test_unconstrained_is_the_lq_regulator():
    """No rows, time-invariant stages, Q_N = the DARE's P: v_k = K z_k with scipy's K."""
    rng = np.random.default_rng(7)
    nz, nv, N = 5, 1, 30
    A = np.eye(nz) + 0.2 * rng.standard_normal((nz, nz))
    B = rng.standard_normal((nz, nv))
    X = rng.standard_normal((nz, nz))
    Q = X @ X.T + 0.1 * np.eye(nz)
    R = np.array([[2.0]])
    S = 0.1 * rng.standard_normal((nv, nz))
    P = solve_discrete_are(A, B, Q, R, s=S.T)
    K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A + S)
    qp = OcpQp(Q=[Q] * N + [P], q=[np.zeros(nz)] * (N + 1), R=[R] * N, S=[S] * N,
               r=[np.zeros(nv)] * N, A=[A] * N, B=[B] * N, b=[np.zeros(nz)] * N,
               Gz=[np.zeros((0, nz))] * (N + 1), Gv=[np.zeros((0, nv))] * (N + 1),
               h=[np.zeros(0)] * (N + 1))
    z0 = rng.standard_normal(nz)
    sol = riccati_ipm.solve(qp, z0)
    assert sol.status == 0 and sol.iterations == 1
    for k in range(N):
        assert np.abs(sol.v[k] - K @ sol.z[k]).max() <= 1e-9 * max(1.0, np.abs(sol.v[k]).max())
        assert np.abs(sol.z[k + 1] - (A @ sol.z[k] + B @ sol.v[k])).max() <= 1e-10


# --- the model side -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def cfg():
    return load_config(PAPER)


def test_linearization_matches_finite_differences(cfg):
    ocp = ocp_from_config(cfg, N=5, substeps=2)
    fns = stage_functions(ocp)
    rng = np.random.default_rng(3)
    h = 1e-6
    f = build_model(cfg.plant).f
    for _ in range(5):
        z = np.concatenate([rng.uniform(-3, 3, 4) * [1, 3, 1, 3], [rng.uniform(-1, 1)]])
        v = rng.uniform(-0.5, 0.5)
        zn, A, B = (np.array(o) for o in fns.stage(z, v))
        Fa = lambda zz, vv: np.array(fns.stage(zz, vv)[0]).reshape(-1)  # noqa: E731
        A_fd = np.column_stack([(Fa(z + h * d, v) - Fa(z - h * d, v)) / (2 * h) for d in np.eye(5)])
        B_fd = (Fa(z, v + h) - Fa(z, v - h)) / (2 * h)
        assert np.abs(A - A_fd).max() <= 1e-6 * max(1.0, np.abs(A).max())
        assert np.abs(B.reshape(-1) - B_fd).max() <= 1e-6 * max(1.0, np.abs(B).max())
        # the augmented map: (F(x, u), u) with u = u_prev + v, F one interval of the model
        u = z[4] + v
        # (the interval by scipy's adaptive integrator on the model's f: RK4 with 2 steps of
        # 5 ms is that close at these rates, up to 10 rad/s)
        ivp = solve_ivp(lambda t, xx: np.array(f(xx, u)).reshape(-1), (0, ocp.dt), z[:4],
                        rtol=1e-12, atol=1e-12)
        assert zn[4, 0] == u
        assert np.abs(zn[:4, 0] - ivp.y[:, -1]).max() <= 3e-6


def test_forced_reference_is_an_equilibrium(cfg):
    f = build_model(cfg.plant).f
    for q1 in (-1.2, -0.3, 0.4, 1.1):
        for up in (True, False):
            ref = forced_reference(cfg.plant, q1, up)
            assert np.abs(np.array(f(ref.x, ref.u))).max() <= 1e-12
            assert ref.u != 0.0
    assert np.abs(np.array(f(equilibrium_reference("up-up").x, 0.0))).max() <= 1e-12


# --- the RTI --------------------------------------------------------------------------------

@pytest.mark.parametrize("bounds,active,gap", [
    ({}, 0, 1e-9),                                              # the paper's bounds: none active
    ({"u_min": -0.5, "u_max": 0.5, "du_min": -0.1, "du_max": 0.1}, 2, 1e-6),
])
def test_rti_iterated_converges_to_ipopt(cfg, bounds, active, gap):
    """Gauss-Newton SQP (the RTI without shift) on one state against IPOPT's converged NLP
    in the plain variables. With rate rows active IPOPT stays ~1e-8 inside them (its barrier),
    so the gap allowed there is 1e-6; without, both are exact."""
    ocp = ocp_from_config(cfg, N=30, **bounds)
    ref = equilibrium_reference("up-up")
    x0 = TOP + np.array([0.25, 0.0, -0.35, 1.0])
    rti = Rti(ocp, ref)
    rti.reset(x0, 0.0)
    for _ in range(40):
        rti.iterate(x0, 0.0)
    u_rti = rti.Zb[:-1, 4] + rti.Vb[:, 0]
    nlp = solve_nlp(ocp, ref, x0, 0.0)
    assert nlp.status == "Solve_Succeeded"
    du = np.diff(np.concatenate([[0.0], nlp.u]))
    assert np.sum(np.abs(du) > ocp.du_max - 1e-6) == active
    assert np.abs(u_rti - nlp.u).max() <= gap
    assert np.abs(rti.Zb[:, :4] - nlp.x).max() <= gap


@pytest.mark.parametrize("feedback", ["qp", "tangent"])
def test_sqp_iterations_solve_the_nlp_before_the_feedback(cfg, feedback):
    """[nmpc] sqp_iterations = K: the preparation's K - 1 full steps at z_0 and the feedback's
    QP are K Gauss-Newton steps, so from a cold guess the first plan is IPOPT's NLP solution
    (the independent transcription), where the RTI's one step is far from it."""
    import dataclasses
    base = ocp_from_config(cfg, N=30, u_min=-0.5, u_max=0.5, du_min=-0.1, du_max=0.1,
                           feedback=feedback)
    ref = equilibrium_reference("up-up")
    x0 = TOP + np.array([0.25, 0.0, -0.35, 1.0])
    nlp = solve_nlp(base, ref, x0, 0.0)
    assert nlp.status == "Solve_Succeeded"
    gaps = {}
    for K in (1, 20):
        rti = Rti(dataclasses.replace(base, sqp_iterations=K), ref)
        rti.reset(x0, 0.0)
        assert rti.sqp_steps == K
        step = rti.feedback(x0, 0.0)
        assert step.qp_status == 0
        gaps[K] = (np.abs(rti.plan_u - nlp.u).max(), np.abs(rti.plan_x - nlp.x).max())
    print(f"{feedback}: plan vs IPOPT after 1 / 20 QPs: {gaps}")
    assert min(gaps[1]) > 1e-3          # one step from a cold guess: not the NLP's solution
    assert max(gaps[20]) <= 1e-6        # IPOPT's barrier keeps it ~1e-8 inside the active rows


def test_rti_with_an_active_state_box_converges_to_ipopt(cfg):
    """The same with the arm's rate boxed below its unconstrained peak (0.70 rad/s there)."""
    x_max = np.array([np.inf, 0.63, np.inf, np.inf])
    ocp = ocp_from_config(cfg, N=30, x_min=-np.full(4, np.inf), x_max=x_max)
    ref = equilibrium_reference("up-up")
    x0 = TOP + np.array([0.25, 0.0, -0.35, 1.0])
    rti = Rti(ocp, ref)
    rti.reset(x0, 0.0)
    for _ in range(40):
        step = rti.iterate(x0, 0.0)
    assert step.qp_status == 0
    nlp = solve_nlp(ocp, ref, x0, 0.0)
    assert nlp.status == "Solve_Succeeded"
    assert np.sum(nlp.x[1:, 1] > 0.63 - 1e-6) >= 2
    assert rti.plan_x[1:, 1].max() <= 0.63 + 1e-9
    assert np.abs(rti.plan_u - nlp.u).max() <= 1e-6
    assert np.abs(rti.plan_x - nlp.x).max() <= 1e-6


def test_an_infeasible_qp_takes_the_previous_plan(cfg):
    """A state the box cannot hold (the arm at 2 rad/s, dq1 <= 0.5 on x_1..x_N): the IPM
    reports divergence and the torque is the previous plan's, within the rate bounds."""
    ocp = ocp_from_config(cfg, N=30, x_min=-np.full(4, np.inf),
                          x_max=np.array([np.inf, 0.5, np.inf, np.inf]))
    rti = Rti(ocp, equilibrium_reference("up-up"))
    x = TOP + np.array([0.1, 0.0, -0.1, 0.0])
    rti.reset(x, 0.0)
    first = rti.step(x, 0.0)
    assert first.qp_status == 0
    planned = rti.plan_u[0]                        # the plan's next torque, after the shift
    bad = rti.step(x + np.array([0.0, 2.0, 0.0, 0.0]), first.u)
    assert bad.qp_status == 3
    expected = min(max(planned, first.u + ocp.du_min), first.u + ocp.du_max)
    assert bad.u == pytest.approx(expected, abs=1e-12)


def test_rti_qp_solvers_agree(cfg):
    """One RTI step with the Riccati IPM and with the condensed DAQP: the same torque."""
    ref = equilibrium_reference("up-up")
    x0 = TOP + np.array([0.2, 0.5, -0.3, 0.0])
    us = []
    for solver in ("riccati", "daqp"):
        rti = Rti(ocp_from_config(cfg, N=40, qp_solver=solver), ref)
        rti.reset(x0, 0.2)
        steps = [rti.step(x0, 0.2) for _ in range(3)]
        us.append([s.u for s in steps])
        assert all(s.qp_status == 0 for s in steps)
    assert np.abs(np.subtract(*us)).max() <= 1e-8


def test_closed_loop_mid_to_top(cfg):
    ref = equilibrium_reference("up-up")
    ocp = ocp_from_config(cfg, N=50)
    run = run_closed_loop(ocp, MID, lambda k: ref, 500)
    assert np.all(run.qp_status == 0)
    assert reach_time(run, TOP) <= 3.5               # from then on within 0.05 rad
    err = np.abs(_wrap(run.x[:, [0, 2]] - TOP[[0, 2]])).max(axis=1)
    assert err[0] > 3 and err[-150:].max() < 0.05      # it moved, and holds
    assert np.abs(run.u).max() <= 1.0 + 1e-9
    assert np.abs(np.diff(np.concatenate([[0.0], run.u]))).max() <= 0.5 + 1e-9
    assert np.abs(_wrap(run.x[-1] - TOP)).max() <= 1e-2


def test_closed_loop_to_a_forced_equilibrium_and_back(cfg):
    """The reference changes between samples: from the top to the arm 0.4 rad lower (held
    by a torque), then back."""
    forced = forced_reference(cfg.plant, np.pi / 2 - 0.4)
    top = Reference(TOP, 0.0)
    run = run_closed_loop(ocp_from_config(cfg, N=50), TOP, lambda k: forced if k < 300 else top, 600)
    assert np.all(run.qp_status == 0)
    assert np.abs(run.x[300] - forced.x).max() <= 2e-2
    assert abs(run.u[299] - forced.u) <= 1e-2 and abs(forced.u) > 0.1
    assert np.abs(run.x[-1] - TOP).max() <= 2e-2
    assert np.abs(run.u).max() <= 1.0 + 1e-9


# --- configuration --------------------------------------------------------------------------

def _raw(**tables):
    raw = tomllib.loads(PAPER.read_text())
    raw.update(tables)
    return raw


@pytest.mark.parametrize("tables,expected", [
    ({"controller": {"kind": "mpc"}}, "controller.kind = 'mpc': must be"),
    ({"nmpc": {"N": 0}}, "nmpc.N = 0: out of range"),
    ({"nmpc": {"N": 1}}, "nmpc.N = 1: out of range: a horizon of 2 to"),
    ({"nmpc": {"N": 2.5}}, "nmpc.N = 2.5: must be an integer"),
    ({"nmpc": {"substeps": 0}}, "nmpc.substeps = 0: out of range"),
    ({"nmpc": {"R": -1.0}}, "nmpc.R = -1.0: out of range"),
    ({"nmpc": {"dt": -0.01}}, "nmpc.dt = -0.01: must be 0 (mpc.T)"),
    ({"nmpc": {"terminal": "lqr"}}, "nmpc.terminal = 'lqr': must be \"dare\" or a 4 x 4"),
    ({"nmpc": {"terminal": [[1, 2, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}},
     "nmpc.terminal = [[1.0, 2.0, 0.0, 0.0]"),
    ({"nmpc": {"Q": [[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}},
     "must be positive semi-definite"),
    ({"nmpc": {"Q": [[1, 0], [0, 1]]}}, "nmpc.Q = [[1.0, 0.0], [0.0, 1.0]]: must be 4 x 4"),
    ({"nmpc": {"u_max": -1.0}}, "nmpc.u_max = -1.0: must be 0 ([mpc]'s)"),
    ({"nmpc": {"u_min": -2.0, "u_max": 0.0}}, None),   # u_max from [mpc]: valid
    ({"nmpc": {"x_min": [0, 0, 0, 0], "x_max": [1, 1, 0, 1]}}, "nmpc.x_min = [0.0, 0.0, 0.0, 0.0]: entry 2"),
    ({"nmpc": {"qp_solver": "hpipm"}}, "nmpc.qp_solver = 'hpipm': must be"),
    ({"nmpc": {"horizon": 10}}, "nmpc.horizon: unknown key"),
    ({"nmpc": {"estimator": {"delay": 1}}}, "is the NMPC's own estimator: only with controller.kind"),
    ({"controller": {"kind": "nmpc"}, "nmpc": {"estimator": {"lag": 1}}},
     "nmpc.estimator.lag: unknown key (the [estimator] keys: kind, delay"),
    ({"controller": {"kind": "nmpc"}, "nmpc": {"estimator": {"delay": 9}}},
     "nmpc.estimator.delay = 9: "),
    ({"controller": {"kind": "nmpc"}, "nmpc": {"estimator": {"delay": 1.5}}},
     "nmpc.estimator.delay = 1.5: must be an integer"),
    ({"controller": {"kind": "nmpc"}, "nmpc": {"estimator": {"process_noise": [1, 2]}}},
     "nmpc.estimator.process_noise"),
    ({"controller": {"kind": "nmpc"}, "nmpc": {"estimator": 3}},
     "nmpc.estimator = 3: must be a table of [estimator] keys"),
    ({"nmpc": {"lost_Q": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}},
     "nmpc.lost_Q = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], "
     "[0.0, 0.0, 0.0, 1.0]]: is read with nmpc.swing_up = \"lmpc\" only"),
    ({"nmpc": {"swing_up": "lmpc", "lost_R": 3.0, "hold_R": 2.0}},
     "nmpc.lost_R = 3.0: and nmpc.hold_Q / hold_R: not both"),
    ({"nmpc": {"swing_up": "lmpc", "lost_Q": [[1, 0], [0, 1]]}}, "nmpc.lost_Q = [[1.0, 0.0], [0.0, 1.0]]: must be 4 x 4"),
    ({"nmpc": {"swing_up": "lmpc", "lost_Q": [[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}},
     "nmpc.lost_Q"),
    ({"nmpc": {"swing_up": "lmpc", "lost_R": -1.0}}, "nmpc.lost_R = -1.0: must be 0 (nmpc.R) or from"),
    ({"nmpc": {"guess_rate": -1.0}}, "nmpc.guess_rate = -1.0: must be 0 (no check) or a rate up to 1e4"),
    ({"nmpc": {"guess_rate": float("nan")}}, "nmpc.guess_rate = nan: must be finite"),
    ({"nmpc": {"guess_rate": 2e4}}, "nmpc.guess_rate = 20000.0: must be 0 (no check)"),
    ({"nmpc": {"qp_lam_scale": -1.0}}, "nmpc.qp_lam_scale = -1.0: must be 0 (the multipliers start at 1)"),
    ({"nmpc": {"qp_lam_scale": 1.0, "qp_solver": "daqp"}}, "nmpc.qp_lam_scale = 1.0: is the interior-point"),
    ({"nmpc": {"feedback": "sensitivity"}}, "nmpc.feedback = 'sensitivity': must be \"qp\""),
    ({"nmpc": {"sqp_iterations": 0}}, "nmpc.sqp_iterations = 0: out of range: 1 (the real-time iteration)"),
    ({"nmpc": {"sqp_iterations": 21}}, "nmpc.sqp_iterations = 21: out of range"),
    ({"nmpc": {"sqp_iterations": 2.5}}, "nmpc.sqp_iterations = 2.5"),
    ({"nmpc": {"sqp_iterations": "3"}}, "nmpc.sqp_iterations = '3'"),
    ({"nmpc": {"feedback": "tangent", "qp_solver": "daqp"}},
     "nmpc.feedback = 'tangent': needs nmpc.qp_solver = \"riccati\""),
    # a key of [estimator] the table makes wrong is named as [estimator]'s, with the table
    ({"controller": {"kind": "nmpc"}, "nmpc": {"estimator": {"kind": "kf"}}},
     "nmpc.estimator = {'kind': 'kf'}: with it, estimator.disturbance_noise = 0.005: "),
    ({"controller": {"kind": "nmpc"}, "nmpc": {"estimator": {"coulomb_width": 0.05}}},
     "nmpc.estimator.coulomb_width = 0.05: the NMPC's estimator is handed no Coulomb estimate"),
])
def test_bad_nmpc_values_are_named(tables, expected):
    if expected is None:
        cfg = config_from_dict(_raw(**tables))
        assert cfg.nmpc.resolved(cfg.mpc).u_max == cfg.mpc.u_max
        return
    with pytest.raises(ConfigError) as e:
        config_from_dict(_raw(**tables))
    assert expected in str(e.value) and "\n" not in str(e.value)


def test_nmpc_estimator_overrides_and_its_generated_folder(tmp_path):
    """[nmpc.estimator]: its keys replace [estimator]'s for the NMPC's own estimator, the rest
    [estimator]'s, as a linear MPC (nothing recurses); generate writes that estimator's own
    generated folder inside (checked as any), and regenerating without the table removes it.
    A configuration without it keeps its design hash: no key added to design.json."""
    import json
    from pendubot_codegen.config import NMPC_ESTIMATOR_DIR, nmpc_estimator_config
    from pendubot_codegen.contract import check_generated
    from pendubot_codegen.design import make_design
    from pendubot_codegen.export import generate
    base = _raw(controller={"kind": "nmpc"}, nmpc={"N": 20, "dt": 0.02})
    plain = config_from_dict(base)
    assert nmpc_estimator_config(plain) is None
    raw = _raw(controller={"kind": "nmpc"},
               nmpc={"N": 20, "dt": 0.02, "estimator": {"delay": 1, "process_noise": [1e-5, 1e-2, 1e-5, 1e-2]}})
    cfg = config_from_dict(raw)
    own = nmpc_estimator_config(cfg)
    assert own.estimator.delay == 1 and own.estimator.process_noise.v == (1e-5, 1e-2, 1e-5, 1e-2)
    assert own.estimator.angle_noise == cfg.estimator.angle_noise and cfg.estimator.delay == plain.estimator.delay
    assert own.controller.kind == "lmpc" and not own.nmpc.estimator.v
    generate(make_design(cfg), tmp_path)
    sub = tmp_path / NMPC_ESTIMATOR_DIR
    assert check_generated(sub)["hash"] == json.loads((sub / "design.json").read_text())["hash"]
    assert check_generated(tmp_path)    # the parent's manifest lists the subfolder's files
    assert json.loads((sub / "design.json").read_text())["config"]["estimator"]["delay"] == 1
    got = json.loads((tmp_path / "design.json").read_text())["config"]["nmpc"]["estimator"]
    assert got == {"delay": 1, "process_noise": {"v": [1e-5, 1e-2, 1e-5, 1e-2]}}
    generate(make_design(plain), tmp_path)
    assert not sub.exists() and check_generated(tmp_path)
    written = json.loads((tmp_path / "design.json").read_text())["config"]["nmpc"]
    assert not {"estimator", "lost_Q", "lost_R", "guess_rate", "feedback", "qp_lam_scale",
                "sqp_iterations"} & set(written)
    header = (tmp_path / "pdb_nmpc_data.h").read_text()
    assert "PDB_NMPC_FEEDBACK " not in header and "PDB_NMPC_SQP_ITERATIONS" not in header
    raw = _raw(controller={"kind": "nmpc"}, nmpc={"N": 20, "dt": 0.02, "guess_rate": 60.0,
                                                  "feedback": "tangent", "sqp_iterations": 3})
    generate(make_design(config_from_dict(raw)), tmp_path)   # set: written (another design)
    written = json.loads((tmp_path / "design.json").read_text())["config"]["nmpc"]
    assert written["guess_rate"] == 60.0 and written["feedback"] == "tangent"
    assert written["sqp_iterations"] == 3
    header = (tmp_path / "pdb_nmpc_data.h").read_text()
    assert "#define PDB_NMPC_FEEDBACK 1 " in header and "#define PDB_NMPC_SQP_ITERATIONS 3 " in header


def test_the_nmpcs_estimator_is_checked_where_it_comes_from():
    """The kf refused for the NMPC ([nmpc.estimator]'s when it has one, [estimator]'s else),
    named by the key it comes from; the linear MPC's own kf with an ekf of the NMPC's passes."""
    from pendubot.nmpc.route_controller import check_estimator
    own_kf = config_from_dict(_raw(controller={"kind": "nmpc"},
                                   nmpc={"estimator": {"kind": "kf", "disturbance_noise": 0.0}}))
    with pytest.raises(ConfigError, match='^nmpc.estimator.kind = "kf"'):
        check_estimator(own_kf)
    raw = _raw(controller={"kind": "nmpc"}, nmpc={"estimator": {"kind": "ekf", "disturbance_noise": 3e-3}})
    raw["estimator"] = dict(raw["estimator"], kind="kf", disturbance_noise=0.0)
    check_estimator(config_from_dict(raw))
    raw["nmpc"] = {}
    with pytest.raises(ConfigError, match='^estimator.kind = "kf"'):
        check_estimator(config_from_dict(raw))


def test_defaults_resolve_from_mpc_and_generate_takes_nmpc(cfg, tmp_path):
    from pendubot_codegen.design import make_design
    from pendubot_codegen.export import generate
    assert cfg.controller.kind == "lmpc"
    ocp = ocp_from_config(cfg)
    assert (ocp.dt, ocp.u_min, ocp.u_max, ocp.du_min, ocp.du_max) == (
        cfg.mpc.T, cfg.mpc.u_min, cfg.mpc.u_max, cfg.mpc.du_min, cfg.mpc.du_max)
    assert not np.any(np.isfinite(ocp.x_min)) and ocp.terminal == "dare"
    n_cfg = config_from_dict(_raw(controller={"kind": "nmpc"}, nmpc={"N": 20, "dt": 0.02}))
    assert ocp_from_config(n_cfg).dt == 0.02
    generate(make_design(n_cfg), tmp_path)   # the NMPC's C beside the linear MPC's
    assert "#define PDB_NMPC_N 20 " in (tmp_path / "pdb_nmpc_data.h").read_text()


# --- the tangent feedback (the advanced step) ------------------------------------------------

@pytest.mark.parametrize("seed", range(4))
def test_ipm_gains_are_the_qp_solutions_derivative(seed):
    """riccati_ipm's K (its last Newton system's gains): swept along the stages from a change
    dz_0, they give the solution's change to first order: against finite differences of the
    solution map (two solves, eps = 1e-5) on random QPs with tight rows."""
    rng = np.random.default_rng(seed)
    qp, z0 = random_qp(rng)
    s0 = riccati_ipm.solve(qp, z0)
    assert s0.status == 0 and s0.K is not None and s0.K.shape == (qp.N, 1, 5)
    d = rng.standard_normal(5)
    eps = 1e-5
    fd = (riccati_ipm.solve(qp, z0 + eps * d).v - s0.v) / eps
    dz, dv = d.copy(), []
    for k in range(qp.N):
        e = s0.K[k] @ dz
        dv.append(e)
        dz = qp.A[k] @ dz + qp.B[k] @ e
    assert np.abs(fd - np.array(dv)).max() <= 1e-3 * np.abs(fd).max()


def test_tangent_feedback_is_the_qp_feedback_to_first_order(cfg):
    """From one guess, a measurement eps away from the state prepared for: the tangent's
    torque is the QP's but for O(eps^2) (here the QP is affine in dz_0 where its active set
    holds: to the barrier's rounding), and it is not the unperturbed torque."""
    ocp = ocp_from_config(cfg, N=40)
    ref = equilibrium_reference("up-up")
    x = TOP + np.array([0.05, 0.1, -0.08, 0.0])
    d = np.array([1.0, -2.0, 0.5, 3.0])
    rq, rt = Rti(ocp, ref), Rti(dataclasses.replace(ocp, feedback="tangent"), ref)
    rt.reset(x, 0.0)
    u0 = rt.feedback(x, 0.0).u
    for eps in (1e-2, 1e-3):
        rq.reset(x, 0.0)
        rt.reset(x, 0.0)
        uq, ut = rq.feedback(x + eps * d, 0.0).u, rt.feedback(x + eps * d, 0.0).u
        assert abs(ut - uq) <= 1e-3 * abs(uq - u0) + 1e-9, (eps, ut, uq, u0)
        assert abs(uq - u0) >= 10 * eps * 1e-3


def test_tangent_closed_loop_reaches_the_top(cfg):
    """mid -> top (test_rti_closed_loop's) with the tangent feedback: no QP on the measurement,
    the same equilibrium reached, within the bounds; its QPs solved in the preparations."""
    ocp = dataclasses.replace(ocp_from_config(cfg, N=50), feedback="tangent")
    run = run_closed_loop(ocp, MID, lambda k: equilibrium_reference("up-up"), 500)
    assert np.all(run.qp_status == 0)
    assert np.abs(run.u).max() <= ocp.u_max + 1e-12
    assert np.abs(np.diff(run.u)).max() <= ocp.du_max + 1e-12
    assert np.abs(_wrap(run.x[-1] - TOP)).max() <= 1e-2


@pytest.mark.parametrize("seed", range(3))
def test_ipm_cold_start_is_at_the_costs_scale(seed):
    """The cold start's multipliers at the cost's scale (lam_scale 1), the complementarity
    tolerance at least 1e-14 of it: a QP whose cost is multiplied by c has the same minimizer, and the IPM
    finds it in about the same number of iterations for c from 1 to 1e6 (+1 to +3 here; from
    lam = 1 and an absolute tolerance: 9-13 -> 20-26 iterations)."""
    rng = np.random.default_rng(seed)
    qp, z0 = random_qp(rng)
    ref = riccati_ipm.solve(qp, z0, lam_scale=1.0)
    assert ref.status == 0
    for c in (1e2, 1e4, 1e6):
        sq = OcpQp([c * x for x in qp.Q], [c * x for x in qp.q], [c * x for x in qp.R],
                   [c * x for x in qp.S], [c * x for x in qp.r], qp.A, qp.B, qp.b, qp.Gz, qp.Gv, qp.h)
        s = riccati_ipm.solve(sq, z0, lam_scale=1.0)
        assert s.status == 0 and s.iterations <= ref.iterations + 4, (c, s.status, s.iterations)
        assert np.abs(s.v - ref.v).max() <= 1e-6 * (1 + np.abs(ref.v).max())

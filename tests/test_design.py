"""Design stage: ZOH, DARE, integrator, predictions and the terminal set, against independent truths."""
import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm
from scipy.optimize import linprog

from pendubot_codegen import lqr
from pendubot_codegen.design import make_design
from pendubot_codegen.linearize import zoh
from pendubot_codegen.prediction import predictions
from pendubot_codegen.terminal_set import TerminalSetError, build_W, size_terminal_set

from conftest import replace_section


def test_zoh_equals_quadrature(design):
    T = design.config.mpc.T
    np.testing.assert_allclose(design.Ad, expm(design.A * T), rtol=1e-13, atol=1e-14)
    integral, _ = quad_vec(lambda s: expm(design.A * s), 0.0, T, epsabs=1e-15, epsrel=1e-13)
    np.testing.assert_allclose(design.Bd, integral @ design.B, rtol=1e-10, atol=1e-14)


def test_zoh_closed_form_double_integrator():
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    Ad, Bd = zoh(A, B, 0.1)
    np.testing.assert_allclose(Ad, [[1, 0.1], [0, 1]], atol=1e-15)
    np.testing.assert_allclose(Bd, [[0.005], [0.1]], atol=1e-15)


def test_dare_closed_form_scalar():
    # x+ = a x + b u, q, r: P solves b^2 P^2 + (r - a^2 r - q b^2) P - q r = 0
    a, b, q, r = 1.2, 0.5, 2.0, 0.3
    K, P, eig = lqr.dlqr(np.array([[a]]), np.array([[b]]), np.array([[q]]), r)
    B2, B1, B0 = b * b, r - a * a * r - q * b * b, -q * r
    P_true = (-B1 + np.sqrt(B1 * B1 - 4 * B2 * B0)) / (2 * B2)
    assert P[0, 0] == pytest.approx(P_true, rel=1e-12)
    assert K[0, 0] == pytest.approx(-a * b * P_true / (b * b * P_true + r), rel=1e-12)
    assert abs(eig[0]) < 1


def test_dare_residuals_and_schur(design):
    m = design.config.mpc
    assert lqr.dare_residual(design.Ad, design.Bd, m.Q_array, m.r, design.P_lq) < 1e-12
    assert lqr.dare_residual(design.A_mpc, design.B_mpc, design.Q_mpc, m.r, design.P) < 1e-12
    assert np.abs(np.linalg.eigvals(design.Phi)).max() < 1
    assert np.abs(np.linalg.eigvals(design.Ad + design.Bd @ design.K_lq)).max() < 1
    # K is the LQ gain of eq. (14) with our sign: u = K x
    B, P, A = design.B_mpc, design.P, design.A_mpc
    np.testing.assert_allclose(design.K, -np.linalg.solve(B.T @ P @ B + m.r, B.T @ P @ A), rtol=1e-12)


def test_two_integrators_are_not_stabilizable(design):
    """Eq. (27) as printed (integrators of q1 and q2): PBH rank 5 < 6 at z = 1."""
    C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
    A2, B2 = lqr.augment_integrator(design.Ad, design.Bd, C)
    assert lqr.pbh_rank_at_one(A2, B2) == 5
    A1, B1 = lqr.augment_integrator(design.Ad, design.Bd, C[:1])
    assert lqr.pbh_rank_at_one(A1, B1) == 5  # full rank for n = 5: stabilizable


def test_predictions_equal_stepwise_simulation(design, rng):
    d = design
    N = d.N
    for _ in range(5):
        x0 = rng.normal(size=d.n) * 0.1
        f = rng.normal(size=N) * 0.1
        u_prev = rng.normal() * 0.1
        x = x0.copy()
        us = []
        for i in range(N):
            u = float(d.K[0] @ x) + f[i]
            us.append(u)
            x = d.A_mpc @ x + d.B_mpc.ravel() * u
        u_N = float(d.K[0] @ x)
        us = np.array(us)
        np.testing.assert_allclose(d.M @ x0 + d.Nu @ f, us, rtol=1e-10, atol=1e-12)
        du = np.diff(np.concatenate([[u_prev], us, [u_N]]))
        u0 = np.zeros(d.Mdu.shape[0])
        u0[0] = -u_prev
        np.testing.assert_allclose(d.Mdu @ x0 + d.Ndu @ f + u0, du, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(d.G @ x0 + d.H @ f, x, rtol=1e-10, atol=1e-12)


def test_cost_identity_eq19(design, rng):
    """J = x'Px + s f'f equals the simulated infinite-horizon LQ cost (eq. 19)."""
    d = design
    Q, r = d.Q_mpc, d.config.mpc.r
    x0 = rng.normal(size=d.n) * 0.05
    f = rng.normal(size=d.N) * 0.05
    x, J = x0.copy(), 0.0
    for i in range(3000):
        u = float(d.K[0] @ x) + (f[i] if i < d.N else 0.0)
        J += x @ Q @ x + r * u * u
        x = d.A_mpc @ x + d.B_mpc.ravel() * u
    assert J == pytest.approx(x0 @ d.P @ x0 + d.s * f @ f, rel=1e-9)


def _lp_max(c, W, lo, hi):
    res = linprog(-c, A_ub=np.vstack([W, -W]), b_ub=np.concatenate([hi, -lo]),
                  bounds=[(None, None)] * W.shape[1], method="highs")
    assert res.status == 0
    return -res.fun


def _certify(W, lo, hi, Phi, K, m, tol=1e-9):
    """LP certificate over the polytope {lo <= W x <= hi} itself (no modal coordinates)."""
    n = Phi.shape[0]
    k = K.reshape(n)
    for i in range(W.shape[0]):      # invariance: lo <= W Phi x <= hi
        assert _lp_max(W[i] @ Phi, W, lo, hi) <= hi[i] + tol
        assert -_lp_max(-(W[i] @ Phi), W, lo, hi) >= lo[i] - tol
    assert _lp_max(k, W, lo, hi) <= m.u_max + tol
    assert -_lp_max(-k, W, lo, hi) >= m.u_min - tol
    kd = k @ (Phi - np.eye(n))
    assert _lp_max(kd, W, lo, hi) <= m.du_max + tol
    assert -_lp_max(-kd, W, lo, hi) >= m.du_min - tol


@pytest.mark.parametrize("method", ["ellipsoid", "uniform"])
def test_terminal_set_invariant_and_admissible(cfg, method):
    c = replace_section(cfg, "mpc.terminal_set", method=method)
    d = make_design(c)
    _certify(d.W, d.alpha_lo, d.alpha_hi, d.Phi, d.K, c.mpc)
    # and not trivially small: some admissibility constraint is tight
    k = d.K.reshape(-1)
    tight = max(_lp_max(k, d.W, d.alpha_lo, d.alpha_hi) / c.mpc.u_max,
                _lp_max(k @ (d.Phi - np.eye(d.n)), d.W, d.alpha_lo, d.alpha_hi) / c.mpc.du_max)
    assert tight > 0.999


def test_polygon_for_lightly_damped_pair():
    """A pair with |Re l| + |Im l| > 1 cannot keep a box: the set gets a polygon."""
    rho, om = 0.98, 0.5
    lam_block = rho * np.array([[np.cos(om), -np.sin(om)], [np.sin(om), np.cos(om)]])
    assert rho * (abs(np.cos(om)) + abs(np.sin(om))) > 1
    rng = np.random.default_rng(3)
    S = rng.normal(size=(3, 3))
    Phi = S @ np.block([[lam_block, np.zeros((2, 1))], [np.zeros((1, 2)), np.array([[0.5]])]]) @ np.linalg.inv(S)
    K = rng.normal(size=(1, 3))
    P = np.eye(3)
    W, _, modes = build_W(Phi, 64)
    assert [m.sides for m in modes if m.sides > 2][0] > 4
    ts = size_terminal_set(Phi, K, P, -1.0, 1.0, -0.5, 0.5, "ellipsoid", 64)

    class M:  # bounds in the shape _certify expects
        u_min, u_max, du_min, du_max = -1.0, 1.0, -0.5, 0.5
    _certify(ts.W, ts.alpha_lo, ts.alpha_hi, Phi, K, M)
    with pytest.raises(TerminalSetError, match="polygon sides"):
        build_W(Phi, 4)


def test_unstable_phi_is_refused():
    with pytest.raises(TerminalSetError, match="not Schur"):
        build_W(np.diag([1.01, 0.5]), 64)


def test_qp_rows(design):
    d = design
    assert d.n_rows == d.N + (d.N + 1) + d.W.shape[0]
    lo, hi = d.qp_bounds(np.zeros(d.n), 0.0)
    assert np.all(lo < 0) and np.all(hi > 0)   # f = 0 strictly feasible at x*


def test_design_without_integrator(cfg):
    d = make_design(replace_section(cfg, "mpc.integral", enabled=False))
    assert d.n == 4
    np.testing.assert_allclose(d.K, d.K_lq)
    _certify(d.W, d.alpha_lo, d.alpha_hi, d.Phi, d.K, cfg.mpc)


def test_predictions_without_junction_row(design):
    d = design
    pr = predictions(d.Phi, d.B_mpc, d.K, d.P, d.config.mpc.r, d.N, junction=False)
    assert pr.Mdu.shape == (d.N, d.n)
    np.testing.assert_allclose(pr.Ndu, d.Ndu[: d.N])

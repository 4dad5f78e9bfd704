"""The balancing QP (Algorithm 1): answers against an independent exact solve and KKT,
the f = 0 shortcut, and the fallbacks."""
import math

import numpy as np
import pytest

from pendubot.reference.controller import Controller
from pendubot.reference.mpc import BalancingMpc, Fallback, Status
from pendubot.reference.supervisor import BALANCING
from qp_truth import exact_solve, kkt_residuals


def sample_qps(design, rng, count):
    """Seeded states in and near the balancing region, feasible QPs only."""
    out = []
    scale = np.array([0.3, 2.0, 0.2, 3.0, 30.0])[: design.n]
    while len(out) < count:
        x = rng.normal(size=design.n) * scale * rng.uniform(0, 1)
        u_prev = rng.uniform(-1, 1)
        lo, hi = design.qp_bounds(x, u_prev)
        try:
            f = exact_solve(design.s, design.Aqp, lo, hi)
        except ValueError:   # quadprog: constraints inconsistent (x outside the feasible set)
            continue
        out.append((x, u_prev, lo, hi, f))
    return out


def test_exact_solutions_are_kkt_points_with_every_row_kind_active(design, rng):
    kinds = set()
    for x, u_prev, lo, hi, f in sample_qps(design, rng, 60):
        viol, stat, sign_err, act = kkt_residuals(design.s, design.Aqp, lo, hi, f)
        assert viol < 1e-9 and stat < 1e-9 and sign_err < 1e-9
        for kind, sl in design.row_kinds.items():
            if any(sl.start <= a < sl.stop for a in act):
                kinds.add(kind)
    assert kinds == {"amplitude", "rate", "terminal"}


@pytest.mark.parametrize("backend, tol", [("daqp", 1e-9), ("osqp", 1e-4)])
def test_qp_answers_match_the_exact_solve(design, rng, backend, tol):
    # OSQP's ADMM takes up to about 850 iterations on these states with the default
    # weights (r = 10): past the configured cap of 400, which bounds the step and makes
    # the fallback act (tested below); here the answers themselves are compared
    mpc = BalancingMpc(design, backend, **({"max_iter": 4000} if backend == "osqp" else {}))
    solved = 0
    for x, u_prev, lo, hi, f_exact in sample_qps(design, rng, 60):
        r = mpc.solve(x, u_prev)
        if r.status != Status.OK:
            # a hard state may hit the iteration cap: then the fallback must be sane
            assert r.fallback in (Fallback.SHIFTED_TAIL, Fallback.SATURATED_LQ)
            continue
        solved += 1
        assert np.abs(r.f - f_exact).max() < tol
        viol, _, _, _ = kkt_residuals(design.s, design.Aqp, lo, hi, r.f)
        assert viol < 10 * tol
        m = design.config.mpc
        assert m.u_min <= r.u <= m.u_max
        assert m.du_min - 1e-12 <= r.u - u_prev <= m.du_max + 1e-12
    assert solved >= 50


def test_shortcut_is_the_exact_optimum(design, rng):
    mpc = BalancingMpc(design)
    hits = 0
    for _ in range(200):
        x = rng.normal(size=design.n) * 0.005
        lo, hi = design.qp_bounds(x, 0.0)
        r = mpc.solve(x, float(design.K[0] @ x))
        if r.shortcut:
            hits += 1
            assert r.iterations == 0 and np.all(r.f == 0)
            np.testing.assert_allclose(exact_solve(design.s, design.Aqp, lo, hi), 0, atol=1e-12)
    assert hits > 150


@pytest.mark.parametrize("backend, cap", [("daqp", 1), ("osqp", 3)])
def test_iteration_cap_falls_back_within_bounds(design, rng, backend, cap):
    mpc = BalancingMpc(design, backend, max_iter=cap)
    m = design.config.mpc
    seen = set()
    for x, u_prev, *_ in sample_qps(design, rng, 30):
        r = mpc.solve(x, u_prev)
        if r.shortcut:
            continue
        assert r.status == Status.QP_MAX_ITER
        seen.add(r.fallback)
        assert math.isfinite(r.u) and m.u_min <= r.u <= m.u_max
        assert m.du_min - 1e-12 <= r.u - u_prev <= m.du_max + 1e-12
    assert Fallback.SATURATED_LQ in seen


@pytest.mark.parametrize("backend", ["daqp", "osqp"])
def test_infeasible_qp_falls_back_within_bounds(design, backend):
    mpc = BalancingMpc(design, backend)
    x = np.zeros(design.n)
    x[0], x[1], x[2], x[3] = 1.0, 5.0, -1.0, -8.0   # far outside anything 1 N m can bring back
    lo, hi = design.qp_bounds(x, 0.9)
    with pytest.raises(ValueError):                  # quadprog agrees: no feasible f
        exact_solve(design.s, design.Aqp, lo, hi)
    r = mpc.solve(x, 0.9)
    assert r.status in ((Status.QP_INFEASIBLE,) if backend == "daqp"   # DAQP proves it
                        else (Status.QP_INFEASIBLE, Status.QP_MAX_ITER))
    m = design.config.mpc
    assert math.isfinite(r.u) and m.u_min <= r.u <= m.u_max and abs(r.u - 0.9) <= m.du_max + 1e-12


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nonfinite_measurement_ramps_torque_down(design, bad):
    c = Controller(design)
    c.u_prev = 0.9
    r = c.step([-math.pi / 2, 0.0, bad, 0.0])
    assert r.status == Status.NONFINITE_MEASUREMENT and r.fallback == Fallback.HOLD_RAMP
    assert r.u == pytest.approx(0.4)
    r = c.step([bad, 0.0, 0.0, 0.0])
    assert r.u == pytest.approx(0.0)


def test_wrong_shape_is_named(design):
    with pytest.raises(ValueError, match=r"measured state x has shape \(3,\)"):
        Controller(design).step([0.0, 0.0, 0.0])


@pytest.mark.parametrize("backend, tol", [("daqp", 1e-9), ("osqp", 1e-4)])
def test_warm_started_sequence_matches_exact(design, backend, tol):
    """Along a balancing transient the warm-started solver stays within tolerance of exact."""
    from pendubot_codegen.model import X_MID, build_model
    c = Controller(design, backend)
    model = build_model(design.config.plant)
    x = X_MID + np.array([0.1, 0.5, -0.08, -0.6])
    c.mode = BALANCING
    worst = 0.0
    for _ in range(150):
        xs = c.mpc_state(x)
        lo, hi = design.qp_bounds(xs, c.u_prev)
        r = c.step(x)
        assert r.status == Status.OK
        if not r.shortcut:
            worst = max(worst, np.abs(c.mpc.f_prev - exact_solve(design.s, design.Aqp, lo, hi)).max())
        x = model.step(x, r.u, design.config.mpc.T)
    assert worst < tol


def test_daqp_handed_the_exact_working_set_needs_one_iteration(design):
    """The premise of the bench's warm-start floor: given the optimal working set (here
    from quadprog's answer, not DAQP's), DAQP factors it and stops after one iteration
    at the exact answer, so no guess of the working set saves more than the iterations:
    the factorization remains."""
    import daqp
    from pendubot.cside import verify
    xs, ups, eps = verify.random_cases(design, 90, seed=3)
    ref = Controller(design)
    N, m = design.N, design.n_rows
    model = daqp.Model()
    model.setup(2.0 * design.s * np.eye(N), np.zeros(N), np.ascontiguousarray(design.Aqp),
                design.hi.copy(), design.lo.copy(), np.zeros(m, dtype=np.intc))
    model.settings = dict(primal_tol=design.config.solver.primal_tol)
    largest = 0
    for x, up, ep in list(zip(xs, ups, eps))[2::3]:          # the edge band
        ref.set_history(BALANCING, up, ep)
        lo, hi = design.qp_bounds(ref.mpc_state(x), up)
        try:
            f = exact_solve(design.s, design.Aqp, lo, hi)
        except ValueError:
            continue
        r = design.Aqp @ f
        upper = hi - r <= 1e-9 * (1 + np.abs(hi))
        lower = (r - lo <= 1e-9 * (1 + np.abs(lo))) & ~upper
        if not (upper | lower).any():
            continue
        sense = (upper | lower).astype(np.intc) | np.where(lower, 2, 0).astype(np.intc)
        model.update(bupper=hi.copy(), blower=lo.copy(), sense=sense)
        x_daqp, _, flag, info = model.solve()
        assert flag == 1 and info["iterations"] == 1
        assert np.abs(np.asarray(x_daqp) - f).max() < 1e-9
        largest = max(largest, int((upper | lower).sum()))
    assert largest >= 30      # the hard states: tens of active rows to factor

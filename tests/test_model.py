"""Model stage: eqs. (4)-(5) against independent truths."""
import dataclasses

import numpy as np
import pytest

from pendubot_codegen.model import EQUILIBRIA, build_model, thetas
from pendubot.reference.swingup import pendulum_energy


def f_from_eq3(p, x, u):
    """xdot from eq. (3), D(q) qdd + C(q, qd) qd + F(qd) + g(q) = tau, solved with numpy."""
    th1, th2, th3, th4, th5 = thetas(p)
    q1, dq1, q2, dq2 = x
    c2, s2 = np.cos(q2), np.sin(q2)
    D = np.array([[th1 + th2 + 2 * th3 * c2, th2 + th3 * c2], [th2 + th3 * c2, th2]])
    C = np.array([[-th3 * s2 * dq2, -th3 * s2 * dq2 - th3 * s2 * dq1], [th3 * s2 * dq1, 0.0]])
    F = np.array([p.b1 * dq1, p.b2 * dq2])
    g = np.array([th4 * p.g * np.cos(q1) + th5 * p.g * np.cos(q1 + q2), th5 * p.g * np.cos(q1 + q2)])
    qdd = np.linalg.solve(D, np.array([u, 0.0]) - C @ np.array([dq1, dq2]) - F - g)
    return np.array([dq1, qdd[0], dq2, qdd[1]])


def random_states(rng, n):
    return np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-8, 8, n),
                            rng.uniform(-np.pi, np.pi, n), rng.uniform(-15, 15, n)])


def test_dynamics_equal_eq3(cfg, rng):
    m = build_model(cfg.plant)
    for x in random_states(rng, 200):
        u = rng.uniform(-1, 1)
        got = np.asarray(m.f(x, u)).ravel()
        np.testing.assert_allclose(got, f_from_eq3(cfg.plant, x, u), rtol=1e-12, atol=1e-10)


def test_jacobians_equal_central_differences(cfg, rng):
    m = build_model(cfg.plant)
    h = 1e-6
    for x in random_states(rng, 30):
        u = rng.uniform(-1, 1)
        A, B = (np.asarray(v) for v in m.jac(x, u))
        A_fd = np.column_stack([(np.asarray(m.f(x + h * e, u)) - np.asarray(m.f(x - h * e, u))).ravel() / (2 * h)
                                for e in np.eye(4)])
        B_fd = ((np.asarray(m.f(x, u + h)) - np.asarray(m.f(x, u - h))) / (2 * h)).ravel()
        np.testing.assert_allclose(A, A_fd, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(B.ravel(), B_fd, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("name", list(EQUILIBRIA))
def test_equilibria_are_rest_points(cfg, name):
    m = build_model(cfg.plant)
    np.testing.assert_allclose(np.asarray(m.f(EQUILIBRIA[name], 0.0)).ravel(), 0.0, atol=1e-12)


def test_rk4_conserves_energy_to_fourth_order_without_friction(cfg):
    p = dataclasses.replace(cfg.plant, b1=0.0, b2=0.0)
    x0 = np.array([-1.2, 2.0, 0.7, -3.0])
    drifts = []
    for substeps in (5, 10, 20):
        m = build_model(p, substeps=substeps)
        x = x0.copy()
        for _ in range(100):  # 1 s
            x = m.step(x, 0.0, 0.01)
        drifts.append(abs(float(m.energy_total(x)) - float(m.energy_total(x0))))
    # halving the step divides the global error of RK4 by about 2^4
    assert drifts[2] < 1e-9
    for coarse, fine in zip(drifts, drifts[1:]):
        assert 3.5 < np.log2(coarse / fine) < 5.0


def test_friction_only_removes_energy(cfg):
    m = build_model(cfg.plant)
    x = np.array([-1.0, 3.0, 1.0, -4.0])
    e = [float(m.energy_total(x))]
    for _ in range(50):
        x = m.step(x, 0.0, 0.01)
        e.append(float(m.energy_total(x)))
    assert np.all(np.diff(e) <= 1e-12)


@pytest.mark.parametrize("variant", ["physical", "paper"])
def test_pendulum_energy_twin_and_zero_at_upright(cfg, rng, variant):
    m = build_model(cfg.plant, energy_variant=variant)
    for x in random_states(rng, 50):
        assert pendulum_energy(x, cfg.plant, variant) == pytest.approx(float(m.energy_pendulum(x)), rel=1e-13, abs=1e-15)
    assert pendulum_energy(EQUILIBRIA["mid"], cfg.plant, variant) == pytest.approx(0.0, abs=1e-15)
    hang = pendulum_energy(EQUILIBRIA["down-down"], cfg.plant, variant)
    if variant == "paper":   # eq. (10): -2 m2 g l2 at the bottom
        assert hang == pytest.approx(-2 * cfg.plant.m2 * cfg.plant.g * cfg.plant.l2)
    else:
        assert hang == pytest.approx(-2 * cfg.plant.m2 * cfg.plant.g * cfg.plant.lc2)

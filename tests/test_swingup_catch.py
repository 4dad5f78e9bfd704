"""The regulated swing-up and the predictive catch check (issue 11, items 1-2),
against independent truths: the energy rate of the CasADi model, a CasADi RK4
simulation, the supervisor's hysteresis, and the C library (C vs Python)."""
import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

from pendubot.reference import catch, supervisor
from pendubot.reference.controller import Controller
from pendubot.reference.swingup import SurplusState, pendulum_energy, swingup_torque
from pendubot_codegen.config import ConfigError, config_from_dict, load_config
from pendubot_codegen.design import make_design
from pendubot_codegen.model import X_MID, dynamics_expr

from conftest import built_library, c_and_python_touches, replace_section

REPO = __import__("pathlib").Path(__file__).resolve().parents[1]


def _casadi_f(p):
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u")
    xd = dynamics_expr(p, x, u)
    return ca.Function("f", [x, u], [xd, ca.jacobian(xd, u)])


def _energy_grad(x, p, variant):
    """dE/dx of the pendulum's energy by central differences."""
    g = np.zeros(4)
    for i in range(4):
        h = np.zeros(4)
        h[i] = 1e-6
        g[i] = (pendulum_energy(x + h, p, variant) - pendulum_energy(x - h, p, variant)) / 2e-6
    return g


def test_pump_sign_is_the_energy_rate_sign(cfg, rng):
    """d/du of dE/dt = grad E . F(x) has the sign of w c (c = -cos q2): the law's
    torque sign(w c) (E_ref - E) pumps energy in when E < E_ref and out above."""
    p = cfg.plant
    f = _casadi_f(p)
    checked = 0
    for _ in range(400):
        x = np.array([X_MID[0] + rng.uniform(-1.2, 1.2), rng.uniform(-8, 8),
                      rng.uniform(-np.pi, np.pi), rng.uniform(-12, 12)])
        w, c = x[1] + x[3], -math.cos(x[2])
        if abs(w * c) < 0.2:
            continue
        dedu = float(_energy_grad(x, p, "physical") @ np.asarray(f(x, 0.0)[1]).ravel())
        assert math.copysign(1.0, dedu) == math.copysign(1.0, w * c), (x, dedu)
        # and the regulated law (no centring, inside the arm limit) moves E toward E_ref
        s = dataclasses.replace(cfg.swingup, law="regulated", arm_kp=0.0, arm_kd=0.0,
                                arm_limit=10.0, centring_yield=False)
        E = pendulum_energy(x, p, "physical")
        for surplus in (-0.05, 0.0, 0.3):
            u = swingup_torque(x, p, s, X_MID, surplus)
            e_ref = s.energy_target + surplus
            assert u * dedu * (e_ref - E) >= 0.0
        checked += 1
    assert checked > 200


def test_regulated_without_surplus_and_yield_is_the_paper_law(cfg, rng):
    """With a zero surplus and no yield, the regulated law's torque equals the paper's
    to rounding (the paper's expression is kept as it was for exact reproduction)."""
    paper = dataclasses.replace(cfg.swingup, law="paper")
    reg = dataclasses.replace(cfg.swingup, law="regulated", centring_yield=False)
    for _ in range(200):
        x = np.array([X_MID[0] + rng.uniform(-1.5, 1.5), rng.uniform(-8, 8),
                      rng.uniform(-np.pi, np.pi), rng.uniform(-12, 12)])
        a = swingup_torque(x, cfg.plant, paper, X_MID)
        b = swingup_torque(x, cfg.plant, reg, X_MID, 0.0)
        assert abs(a - b) <= 1e-14


def test_centring_yields_to_a_saturated_pump(cfg):
    s = dataclasses.replace(cfg.swingup, law="regulated", centring_yield=True,
                            arm_kp=0.3, arm_kd=0.05, k_s=10.0)
    # hanging, far below the target energy, arm out: the pump saturates, no centring
    x = np.array([X_MID[0] + 0.5, 0.0, 0.1, 2.0])
    u = swingup_torque(x, cfg.plant, s, X_MID, 0.0)
    assert abs(u) == s.u_sat
    # at the target energy the pump is 0: only the centring acts
    s0 = dataclasses.replace(s, energy_target=pendulum_energy(x, cfg.plant, "physical"))
    u0 = swingup_torque(x, cfg.plant, s0, X_MID, 0.0)
    assert u0 == pytest.approx(-s.arm_kp * 0.5 - s.arm_kd * 0.0, abs=1e-12)


def _state(defl, w, phi=0.0):
    """A state with arm deflection phi, pendulum deflection defl from upright and
    pendulum absolute rate w (arm at rest)."""
    q1 = X_MID[0] + phi
    return np.array([q1, 0.0, math.pi / 2 + defl - q1, w])


def test_surplus_grows_at_a_short_turning_point_and_shrinks_at_a_fast_pass(cfg):
    s = dataclasses.replace(cfg.swingup, law="regulated", surplus_step=0.01,
                            surplus_min=-0.03, surplus_max=0.025, surplus_gain=0.0,
                            surplus_window=math.pi / 2)
    sw = cfg.switching
    st = SurplusState()
    assert st.update(_state(0.8, 1.0), s, sw, cfg.plant, X_MID) == 0.0          # first step: no history
    assert st.update(_state(0.8, -0.5), s, sw, cfg.plant, X_MID) == 0.01        # turned short of upright
    assert st.update(_state(0.79, -0.6), s, sw, cfg.plant, X_MID) == 0.01       # no event
    st.update(_state(0.7, 0.5), s, sw, cfg.plant, X_MID)
    assert st.surplus == 0.02
    st.update(_state(0.7, -0.5), s, sw, cfg.plant, X_MID)
    assert st.surplus == 0.025                                 # clamped at surplus_max
    # a turning point in the lower half or inside the enter box is no event
    st.update(_state(2.0, 0.5), s, sw, cfg.plant, X_MID)
    st.update(_state(0.1, -0.5), s, sw, cfg.plant, X_MID)
    st.update(_state(0.1, 0.5), s, sw, cfg.plant, X_MID)
    assert st.surplus == 0.025
    # passing upright faster than the enter box admits: the surplus shrinks
    st.update(_state(0.05, sw.enter_dpendulum + 1), s, sw, cfg.plant, X_MID)
    st.update(_state(-0.05, sw.enter_dpendulum + 1), s, sw, cfg.plant, X_MID)
    assert st.surplus == pytest.approx(0.015)
    # a slow pass is no event
    st.update(_state(0.05, -1.0), s, sw, cfg.plant, X_MID)
    st.update(_state(-0.05, -1.0), s, sw, cfg.plant, X_MID)
    assert st.surplus == pytest.approx(0.015)
    for k in range(10):
        st.update(_state(0.05 * (-1) ** k, sw.enter_dpendulum + 1), s, sw, cfg.plant, X_MID)
    assert st.surplus == -0.03                                 # clamped at surplus_min
    st.reset()
    assert st.surplus == 0.0 and not st.valid


def test_model_twin_and_prediction_match_casadi(cfg, design, rng):
    """catch.model_f against CasADi's dynamics; catch.predict against an RK4 with
    CasADi's f and the LQ law written here again."""
    f = _casadi_f(cfg.plant)
    for _ in range(50):
        x = X_MID + rng.normal(0, 0.5, 4)
        u = rng.uniform(-1, 1)
        np.testing.assert_allclose(catch.model_f(list(x), u, cfg.plant),
                                   np.asarray(f(x, u)[0]).ravel(), rtol=1e-12, atol=1e-12)
    d = make_design(replace_section(cfg, "switching", catch_steps=25, catch_substeps=3,
                                    catch_torque=0.8))
    K = np.asarray(d.K).ravel()
    m = d.config.mpc
    for _ in range(5):
        x0 = X_MID + np.array([0.3, 1.0, -0.2, -1.5]) * rng.uniform(-1, 1, 4)
        xs, us = catch.predict(x0, 0.1, d)
        z, eps, up = x0.copy(), 0.0, 0.1
        dt = m.T / 3
        for k in range(25):
            e = z - X_MID
            e[0] = (e[0] + np.pi) % (2 * np.pi) - np.pi
            e[2] = (e[2] + np.pi) % (2 * np.pi) - np.pi
            u = K[:4] @ e + (K[4] * eps if d.integral else 0.0)
            eps += e[0]
            u = np.clip(np.clip(u, 0.8 * m.u_min, 0.8 * m.u_max), up + m.du_min, up + m.du_max)
            up = u
            assert us[k] == pytest.approx(u, abs=1e-12)
            for _ in range(3):
                k1 = np.asarray(f(z, u)[0]).ravel()
                k2 = np.asarray(f(z + dt / 2 * k1, u)[0]).ravel()
                k3 = np.asarray(f(z + dt / 2 * k2, u)[0]).ravel()
                k4 = np.asarray(f(z + dt * k3, u)[0]).ravel()
                z = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            np.testing.assert_allclose(xs[k + 1], z, rtol=1e-10, atol=1e-10)


def test_catch_check_refuses_a_pass_the_box_admits(cfg):
    """A pass inside the enter box that runs out of the exit box in the prediction."""
    d = make_design(replace_section(cfg, "switching", catch_steps=30))
    sw = d.config.switching
    ok = _state(0.02, 0.1)
    assert catch.catch_ok(ok, 0.0, d)
    bad = _state(0.24, 5.9, phi=0.55)     # in the box, leaning out fast, arm far out
    assert supervisor.in_enter_region(bad, sw, X_MID)
    assert not catch.catch_ok(bad, 0.0, d)
    off = make_design(replace_section(cfg, "switching", catch_steps=0))
    assert catch.catch_ok(bad, 0.0, off)


def test_hysteresis_with_the_check(cfg):
    """Swing-up to balancing only inside the enter box and with the check passed;
    balancing stays until the exit box is left."""
    d = make_design(replace_section(cfg, "switching", catch_steps=30))
    sw = d.config.switching
    c = Controller(d)
    between = _state((sw.enter_pendulum + sw.exit_pendulum) / 2, 0.0)
    assert c.step(between).mode == supervisor.SWINGUP      # in exit box, not in enter box
    c.reset()
    assert c.step(_state(0.02, 0.1)).mode == supervisor.BALANCING
    assert c.step(between).mode == supervisor.BALANCING    # kept: hysteresis
    assert c.step(_state(sw.exit_pendulum + 0.05, 0.0)).mode == supervisor.SWINGUP
    c.reset()
    assert c.step(_state(0.24, 5.9, phi=0.55)).mode == supervisor.SWINGUP   # refused


@pytest.mark.parametrize("key,value,msg", [
    ("swingup.law", "energy", "swingup.law = 'energy'"),
    ("swingup.surplus_step", -0.1, "swingup.surplus_step = -0.1: must be >= 0"),
    ("swingup.surplus_max", -0.1, "swingup.surplus_max = -0.1: must be >= 0"),
    ("swingup.surplus_min", 0.1, "swingup.surplus_min = 0.1: must be <= 0"),
    ("swingup.surplus_min", -1.0, "swingup.surplus_min = -1.0: must be >= -swingup.energy_target"),
    ("swingup.centring_yield", 1, "swingup.centring_yield = 1: must be true or false"),
    ("switching.catch_steps", 500, "switching.catch_steps = 500: must be in [0, 200]"),
    ("switching.catch_substeps", 0, "switching.catch_substeps = 0: must be in [1, 20]"),
    ("switching.catch_torque", 0.0, "switching.catch_torque = 0.0: must be in (0, 1]"),
    ("swingup.k_pump", -1.0, "swingup.k_pump = -1.0: must be >= 0"),
    ("swingup.approach", 3.5, "swingup.approach = 3.5: must be in [0, pi)"),
    ("swingup.approach_kp", -1.0, "swingup.approach_kp = -1.0: must be >= 0"),
    ("swingup.approach_kd", -1.0, "swingup.approach_kd = -1.0: must be >= 0"),
    ("switching.catch_box", 1.5, "switching.catch_box = 1.5: must be in (0, 1]"),
    ("swingup.surplus_gain", -1.0, "swingup.surplus_gain = -1.0: must be >= 0"),
    ("swingup.surplus_window", 4.0, "swingup.surplus_window = 4.0: must be in (0, pi]"),
    ("switching.catch_cost", -1.0, "switching.catch_cost = -1.0: must be >= 0"),
])
def test_new_keys_are_checked(key, value, msg):
    import tomllib
    raw = tomllib.loads((REPO / "configs" / "paper.toml").read_text())
    sec, name = key.split(".")
    raw[sec][name] = value
    with pytest.raises(ConfigError) as e:
        config_from_dict(raw)
    assert str(e.value).startswith(msg)
    assert "\n" not in str(e.value)


def test_paper_original_is_the_paper_law(cfg):
    """configs/paper_original.toml: the paper's plant, weights (Section 5: Q = diag(10, 0,
    8, 0), r = 1) and law, none of issue 11's additions; energy_regulated.toml: the
    paper's weights with the regulated law and the catch check, no plan, no observer."""
    orig = load_config(REPO / "configs" / "paper_original.toml")
    assert orig.swingup.law == "paper" and orig.switching.catch_steps == 0
    assert orig.plant == cfg.plant and orig.solver == cfg.solver
    assert np.array_equal(orig.mpc.Q_array, np.diag([10.0, 0.0, 8.0, 0.0])) and orig.mpc.r == 1.0
    assert not orig.swingup.plan.enabled and orig.compensation.observer_tau == 0
    assert orig.estimator.disturbance_noise == 0
    reg = load_config(REPO / "configs" / "energy_regulated.toml")
    assert reg.swingup.law == "regulated" and reg.switching.catch_steps > 0
    assert reg.mpc == orig.mpc and reg.plant == cfg.plant
    assert not reg.swingup.plan.enabled and reg.compensation.observer_tau == 0


def test_c_matches_python_on_the_regulated_law_with_the_check(cfg, tmp_path_factory):
    """The C step against the Python reference, closed loop from several touches on
    the nominal model and on a heavier pendulum (where the surplus moves)."""
    c2 = replace_section(cfg, "swingup", law="regulated", surplus_step=0.01,
                         surplus_min=-0.04, surplus_max=0.15, centring_yield=True)
    c2 = replace_section(c2, "switching", catch_steps=30, catch_substeps=2, catch_torque=0.9,
                         catch_cost=50.0)
    d, lib, h = built_library(c2, tmp_path_factory, "reg")
    heavy = dataclasses.replace(c2.plant, m2=c2.plant.m2 * 1.15, b2=3e-3)
    cases = ((None, 0.0), (None, 0.3), (heavy, 0.0), (heavy, -0.2))
    for plant, q2, tc, tp in c_and_python_touches(c2, d, lib, h, cases):
        # the swing-up is chaotic: equal to 1e-9 up to the first catch, then the same modes
        n = len(tc.u)
        k = int(np.argmax(tp.mode == supervisor.BALANCING)) if np.any(tp.mode) else n
        gap = np.max(np.abs(np.asarray(tc.x)[:k + 1] - np.asarray(tp.x)[:k + 1]))
        assert gap <= 1e-9, (plant, q2, gap)
        assert np.array_equal(np.asarray(tc.mode)[:k + 1], np.asarray(tp.mode)[:k + 1])


def test_surplus_gain_adds_the_missing_energy(cfg):
    """At a turning point w = 0 the model's energy is the potential theta5 g (cos - 1):
    surplus_gain 1 adds exactly what was missing to reach E_ref, within the window."""
    s = dataclasses.replace(cfg.swingup, law="regulated", surplus_step=0.0, surplus_gain=1.0,
                            surplus_min=-0.05, surplus_max=1.0, surplus_window=1.0)
    sw = cfg.switching
    p = cfg.plant
    th5 = p.m2 * p.lc2
    st = SurplusState()
    st.update(_state(0.6, 0.01), s, sw, p, X_MID)
    got = st.update(_state(0.6, -1e-9), s, sw, p, X_MID)
    assert got == pytest.approx(s.energy_target + th5 * p.g * (1 - math.cos(0.6)), rel=1e-6)
    st.reset()
    st.update(_state(1.2, 0.01), s, sw, p, X_MID)                    # outside the window: no event
    assert st.update(_state(1.2, -1e-9), s, sw, p, X_MID) == 0.0


def test_catch_box_is_the_predicted_excursion(cfg, rng):
    """catch_ok with a shrunk box is exactly: the predicted excursion (largest ratio of
    |arm|, |pendulum|, |rate| to the exit box over the prediction) below catch_box."""
    sw = cfg.switching
    seen = set()
    for b in (1.0, 0.6, 0.4):
        d = make_design(replace_section(cfg, "switching", catch_steps=20, catch_box=b))
        r0 = np.random.default_rng(7)
        for _ in range(60):
            x = _state(r0.uniform(-1, 1) * sw.enter_pendulum, r0.uniform(-1, 1) * sw.enter_dpendulum,
                       phi=r0.uniform(-1, 1) * sw.enter_q1)
            xs, _ = catch.predict(x, 0.0, d)
            ratio = max(max(a / sw.exit_q1, p / sw.exit_pendulum, w / sw.exit_dpendulum)
                        for a, p, w in (supervisor.region(z, X_MID) for z in xs[1:]))
            assert catch.catch_ok(x, 0.0, d) == (ratio < b)
            seen.add((b, ratio < b))
    assert {(0.4, True), (0.4, False), (1.0, True), (1.0, False)} <= seen


def test_k_pump_below_and_approach_pd(cfg):
    """k_pump is the gain below E_ref and k_s above; inside `approach` of upright the
    torque is the arm PD alone."""
    base = dataclasses.replace(cfg.swingup, law="regulated", arm_kp=0.0, arm_kd=0.0,
                               centring_yield=False, arm_limit=10.0, u_sat=100.0,
                               k_s=10.0, k_pump=25.0, approach=0.0)
    p = cfg.plant
    x = _state(2.0, 3.0)                                   # low, moving: E < E_ref
    E = pendulum_energy(x, p, "physical")
    w, c = x[1] + x[3], -math.cos(x[2])
    u = swingup_torque(x, p, base, X_MID, 0.0)
    assert u == pytest.approx(25.0 * (base.energy_target - E) * math.copysign(1, w * c), rel=1e-12)
    hi = dataclasses.replace(base, energy_target=0.0)
    xf = _state(0.1, 8.0)                                  # fast near the top: E > E_ref
    Ef = pendulum_energy(xf, p, "physical")
    assert Ef > 0
    wf, cf = xf[1] + xf[3], -math.cos(xf[2])
    assert swingup_torque(xf, p, hi, X_MID, 0.0) == pytest.approx(
        10.0 * (0.0 - Ef) * math.copysign(1, wf * cf), rel=1e-12)
    ap = dataclasses.replace(base, approach=0.5, approach_kp=1.5, approach_kd=0.2)
    xa = _state(0.3, 2.0, phi=0.4)
    xa[1] = -1.0
    assert swingup_torque(xa, p, ap, X_MID, 0.0) == pytest.approx(-1.5 * 0.4 + 0.2 * 1.0, abs=1e-12)
    assert swingup_torque(x, p, ap, X_MID, 0.0) == u     # outside the window: unchanged

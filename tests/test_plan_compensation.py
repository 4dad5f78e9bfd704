"""The planned swing-up and the disturbance observer (issue 11, items 1 and 4),
against independent truths: a finer numpy RK4 of eqs. (4)-(5), the Riccati recursion
on finite-difference Jacobians, the closed form of a first-order lag, the truth plant
with Coulomb friction, and the C library (C vs Python)."""
import dataclasses
import math
import re

import numpy as np
import pytest

from pendubot.reference import catch, compensation, supervisor
from pendubot.reference.controller import Controller
from pendubot.reference.plan import PlanTracker, in_start_box
from pendubot.sim.rig import draw_run, reference_angles, rig_metrics, simulate_rig
from pendubot.sim.scenario import scenario_from_dict
from pendubot.sim.simulate import initial_state, simulate
from pendubot_codegen.config import ConfigError
from pendubot_codegen.design import DesignError, make_design
from pendubot_codegen.model import EQUILIBRIA, X_MID, truth_functions

from conftest import built_library, c_and_python_touches, replace_section

COUNT = 2 * math.pi / 8000     # one encoder count at 8000 counts/rev, rad


def _plan_plant(cfg):
    return dataclasses.replace(cfg.plant, b2=cfg.swingup.plan.pendulum_friction)


# --- the plan --------------------------------------------------------------------

def test_plan_follows_the_model_within_its_bounds(cfg, design):
    """Each planned sample is where 40 RK4 steps of the numpy model (catch.model_f,
    not CasADi) take the last one under its torque; the ends, bounds and arm range hold."""
    pl, m = cfg.swingup.plan, cfg.mpc
    p = _plan_plant(cfg)
    X, U = design.plan_x, design.plan_u
    L = design.plan_length
    assert L == round(pl.duration / m.T) and X.shape == (L + 1, 4) and design.plan_K.shape == (L, 4)
    np.testing.assert_allclose(X[0], EQUILIBRIA["down-down"], atol=1e-10)
    np.testing.assert_allclose(X[-1], EQUILIBRIA["mid"], atol=1e-10)
    for k in range(L):
        z = catch.rk4(X[k], float(U[k]), p, m.T, 40)
        assert np.max(np.abs(np.array(z) - X[k + 1])) < 1e-5, k   # RK4 with 4 vs 40 steps
    tol = 1e-7      # IPOPT's bounds hold to its bound_relax_factor (1e-8, relative)
    assert np.all(U <= pl.torque * m.u_max + tol) and np.all(U >= pl.torque * m.u_min - tol)
    du = np.diff(np.concatenate([[0.0], U, [0.0]]))
    assert np.all(du <= pl.rate * m.du_max + tol) and np.all(du >= pl.rate * m.du_min - tol)
    assert np.max(np.abs(X[:, 0] - X_MID[0])) <= pl.arm_range + tol
    # a swing-up: the pendulum goes over, the torque is used
    assert np.max(np.abs(U)) > 0.5 * pl.torque * m.u_max


def test_tracking_gains_solve_the_riccati_recursion(cfg, design):
    """K_k = -(r + B'P B)^-1 B'P A with A, B by central differences of the numpy
    RK4 (the plan's substeps), P from the balancing P backwards."""
    pl, T = cfg.swingup.plan, cfg.mpc.T
    p = _plan_plant(cfg)
    X, U, K = design.plan_x, design.plan_u, design.plan_K
    P = np.array(design.P)[:4, :4]
    Q = np.diag(pl.q.v)
    h = 1e-6
    for k in range(design.plan_length - 1, -1, -1):
        A = np.zeros((4, 4))
        for j in range(4):
            dx = np.zeros(4)
            dx[j] = h
            A[:, j] = (np.array(catch.rk4(X[k] + dx, U[k], p, T, pl.substeps))
                       - np.array(catch.rk4(X[k] - dx, U[k], p, T, pl.substeps))) / (2 * h)
        B = ((np.array(catch.rk4(X[k], U[k] + h, p, T, pl.substeps))
              - np.array(catch.rk4(X[k], U[k] - h, p, T, pl.substeps))) / (2 * h)).reshape(4, 1)
        Kk = -np.linalg.solve(pl.r + B.T @ P @ B, B.T @ P @ A)
        np.testing.assert_allclose(K[k], Kk.ravel(), rtol=1e-4, atol=1e-5 * np.abs(Kk).max())
        P = Q + A.T @ P @ (A + B @ Kk)
        P = 0.5 * (P + P.T)


def test_tracker_starts_in_the_box_aborts_and_ends(cfg, design):
    pl = cfg.swingup.plan
    t = PlanTracker()
    rest = np.array(EQUILIBRIA["down-down"])
    assert in_start_box(rest, design)
    outside = rest + np.array([0.0, 0.0, pl.start_angle + 0.01, 0.0])
    assert not in_start_box(outside, design) and t.torque(outside, 0.0, design) is None
    u = t.torque(rest, 0.0, design)
    # (the plan's start is rounded to 12 digits: rest differs from it by ~1e-12)
    assert u == pytest.approx(design.plan_u[0], abs=1e-10) and t.k == 1
    # on the plan: u_k + K_k (x - x_k), rate-limited from the last torque
    x = design.plan_x[1] + np.array([0.01, -0.1, 0.02, 0.1])
    want = design.plan_u[1] + float(design.plan_K[1] @ (x - design.plan_x[1]))
    m = cfg.mpc
    got = t.torque(x, want, design)
    assert got == pytest.approx(want, abs=1e-12)
    assert t.torque(x, want - 2.0 * m.du_max, design) == pytest.approx(want - m.du_max, abs=1e-12)
    # more than `abort` off: off the plan, and it stays off away from the start box
    far = design.plan_x[3] + np.array([pl.abort + 0.05, 0.0, 0.0, 0.0])
    assert t.torque(far, 0.0, design) is None and t.k == -1
    assert t.torque(design.plan_x[50], 0.0, design) is None
    # the end of the plan: off
    t.k = design.plan_length
    assert t.torque(X_MID, 0.0, design) is None and t.k == -1


def test_plan_switches_within_a_second_and_a_half_nominal(cfg, design):
    """From the default touch, the plan brings the pendulum into the catch within its
    duration (+ 0.2 s) and the MPC holds it, on the nominal model."""
    tr = simulate(cfg, Controller(design), initial_state(cfg), 4.0)
    k = int(np.argmax(np.asarray(tr.mode) == supervisor.BALANCING))
    assert tr.mode[k] == supervisor.BALANCING and k * cfg.mpc.T <= cfg.swingup.plan.duration + 0.2
    assert np.all(np.asarray(tr.mode)[k:] == supervisor.BALANCING)
    assert abs(math.remainder(tr.x[-1][0] + tr.x[-1][2] - math.pi / 2, 2 * math.pi)) < 1e-3


def test_the_velocity_weight_trades_the_rates_for_torque(cfg, design):
    """[swingup.plan] velocity_weight > 0: the plan's rates' squares (dq1^2 + dq2^2, summed
    over its samples) fall and its torque's rise against the default plan's, it still ends
    at the equilibrium within its bounds; the key is in design.json only when set."""
    from pendubot_codegen.contract import config_dict
    pl, m = cfg.swingup.plan, cfg.mpc
    heavy = replace_section(cfg, "swingup.plan", velocity_weight=0.1)
    d = make_design(heavy)
    X0, U0 = design.plan_x, design.plan_u
    X, U = d.plan_x, d.plan_u
    rates = lambda X: float(np.sum(X[:, 1] ** 2 + X[:, 3] ** 2))  # noqa: E731
    assert rates(X) < 0.8 * rates(X0)
    assert float(np.sum(U ** 2)) > float(np.sum(U0 ** 2))
    np.testing.assert_allclose(X[-1], EQUILIBRIA["mid"], atol=1e-10)
    tol = 1e-7
    assert np.all(np.abs(U) <= pl.torque * m.u_max + tol)
    assert "velocity_weight" not in config_dict(cfg)["swingup"]["plan"]
    assert config_dict(heavy)["swingup"]["plan"]["velocity_weight"] == 0.1


def test_the_torque_change_weight_smooths_the_plan(cfg, design):
    """[swingup.plan] du_weight above its default 10: the plan's torque changes (squared,
    summed, the ends' included) fall against the default plan's, it still ends at the
    equilibrium; the key is in design.json only when set."""
    from pendubot_codegen.contract import config_dict
    smooth = replace_section(cfg, "swingup.plan", du_weight=100.0)
    dU = lambda U: float(np.sum(np.diff(np.concatenate([[0.0], U, [0.0]])) ** 2))  # noqa: E731
    d = make_design(smooth)
    assert dU(d.plan_u) < 0.8 * dU(design.plan_u)
    np.testing.assert_allclose(d.plan_x[-1], EQUILIBRIA["mid"], atol=1e-10)
    assert "du_weight" not in config_dict(cfg)["swingup"]["plan"]
    assert config_dict(smooth)["swingup"]["plan"]["du_weight"] == 100.0


def test_the_plan_minimises_the_configured_cost(cfg):
    """The objective IPOPT reports is the cost of [swingup.plan]'s weights recomputed from
    the plan's own torques and states (sum u^2 + du_weight sum du^2 + arm_rate_weight
    sum dq1^2 + velocity_weight sum (dq1^2 + dq2^2)), for weights other than the defaults."""
    import pendubot_codegen.swingup_plan as SP
    c = replace_section(cfg, "swingup.plan", du_weight=3.0, arm_rate_weight=0.05,
                        velocity_weight=0.02)
    pl = c.swingup.plan
    M = int(round(pl.duration / c.mpc.T))
    x, u, J = SP._solve(c, SP.plan_model(c), M, np.array(EQUILIBRIA["mid"]))
    du = np.diff(np.concatenate([[0.0], u, [0.0]]))
    mine = (np.sum(u ** 2) + pl.du_weight * np.sum(du ** 2) + pl.arm_rate_weight * np.sum(x[:, 1] ** 2)
            + pl.velocity_weight * np.sum(x[:, 1] ** 2 + x[:, 3] ** 2))
    assert J == pytest.approx(float(mine), rel=1e-9)


def test_an_impossible_plan_is_a_design_error_naming_the_stage(cfg):
    """0.1 s (and no longer) is too short to swing up with 0.7 N m: IPOPT fails, and the
    design says which stage, which keys, and what to change."""
    bad = replace_section(cfg, "swingup.plan", duration=0.1, duration_max=0.1)
    with pytest.raises(DesignError) as e:
        make_design(bad)
    msg = str(e.value)
    assert "design stage 'swing-up plan' failed" in msg and "\n" not in msg
    assert "swingup.plan.duration_max" in msg and "swingup.plan.enabled = false" in msg


def test_a_heavier_rig_gets_a_longer_plan(cfg):
    """Every mass, length and inertia 20 % up: no plan within 1.5 s at 0.7 N m; a longer
    one (0.5 s steps, up to duration_max) that still ends at the mid equilibrium."""
    heavy = dataclasses.replace(cfg, plant=cfg.plant.scaled(1.2))
    d = make_design(heavy)
    assert d.plan_length in (200, 250, 300)
    np.testing.assert_allclose(d.plan_x[-1], EQUILIBRIA["mid"], atol=1e-10)


# --- the disturbance observer ------------------------------------------------------

def test_observer_is_a_first_order_lag_of_a_constant_offset(cfg, design):
    """On the linear model with a constant torque offset d0, the residual is exactly
    Bd d0: d_hat after k updates is d0 (1 - (1 - g)^k) (g = 1 - exp(-T / tau))."""
    c = compensation.Compensator(design)
    g = 1.0 - math.exp(-cfg.mpc.T / cfg.compensation.observer_tau)
    Ad, Bd = np.asarray(design.Ad), np.asarray(design.Bd).reshape(4)
    d0 = 0.037
    e = np.array([0.01, 0.0, -0.02, 0.05])
    u = 0.0
    comp = c.update(np.append(e, 0.0), u)    # first step: no residual yet (the MPC state: e, eps)
    assert comp == 0.0
    for k in range(1, 40):
        u = 0.1 * math.sin(k)                # any applied torque
        e = Ad @ e + Bd * (u + d0)
        c.update(np.append(e, 0.0), u)
        assert c.d_hat == pytest.approx(d0 * (1 - (1 - g) ** k), rel=1e-9, abs=1e-12)


def test_observer_is_clipped_reset_and_invalidated(cfg, design):
    c = compensation.Compensator(design)
    lim = cfg.compensation.observer_limit
    Ad, Bd = np.asarray(design.Ad), np.asarray(design.Bd).reshape(4)
    e = np.zeros(5)                          # the MPC state: the deviation, eps
    c.update(e, 0.0)
    for _ in range(300):
        e = np.append(Ad @ e[:4] + Bd * 50.0, 0.0)   # an absurd offset
        c.update(e, 0.0)
    assert c.d_hat == pytest.approx(lim)
    c.invalidate()
    before = c.d_hat
    c.update(e + 1.0, 0.0)                   # no residual across the gap
    assert c.d_hat == before
    c.reset()
    assert c.d_hat == 0.0 and not c.valid


def test_feedforward_is_a_smooth_sign_of_the_law(cfg):
    """A fixed configured friction (no observer, no estimate, no low-pass): coulomb1
    tanh(K e / coulomb_intent), K the design's LQ gain, whatever the measured arm rate."""
    c2 = replace_section(cfg, "compensation", observer_tau=0.0, coulomb_gain=0.0,
                         coulomb1=0.03, coulomb_intent=0.02, coulomb_intent_tau=0.0)
    d2 = make_design(c2)
    K = np.asarray(d2.K, float).reshape(-1)
    c = compensation.Compensator(d2)
    for e in ([0.0, 0.0, 0.0, 0.0, 0.0], [0.001, 0.3, -0.002, 0.0, 0.1],
              [-0.01, -0.5, 0.0, 0.2, -3.0], [0.0, 2.0, 0.0, 0.0, 0.0]):
        assert c.update(e, 0.0) == pytest.approx(0.03 * math.tanh(float(K @ e) / 0.02), abs=1e-15)


def test_feedforward_acts_on_the_law_low_passed(cfg):
    """With coulomb_intent_tau: at a constant state the law's torque u = K e reaches
    the sign through a first-order lag, u (1 - (1 - g)^k) after k steps, g = 1 -
    exp(-T / tau); a hand-over starts it again from 0."""
    tau = 0.03
    c2 = replace_section(cfg, "compensation", observer_tau=0.0, coulomb_gain=0.0,
                         coulomb1=0.03, coulomb_intent=0.02, coulomb_intent_tau=tau)
    d2 = make_design(c2)
    g = 1.0 - math.exp(-cfg.mpc.T / tau)
    e = [0.001, 0.02, -0.0005, 0.01, 0.2]
    u = float(np.asarray(d2.K, float).reshape(-1) @ e)
    c = compensation.Compensator(d2)
    for k in range(1, 30):
        assert c.update(e, 0.0) == pytest.approx(0.03 * math.tanh(u * (1 - (1 - g) ** k) / 0.02),
                                                 rel=1e-12)
    c.reset()
    assert c.update(e, 0.0) == pytest.approx(0.03 * math.tanh(u * g / 0.02), rel=1e-12)


def _friction_sequence(design, fc, d0, steps, rng):
    """States of the linear model (eqs. 7-8) with an offset d0 and a friction
    fc tanh(dq1_mid / width) on the sample's mean arm rate: each dq1_k solves its
    implicit equation by bisection (the left side is increasing in dq1_k)."""
    w = design.config.compensation.coulomb_width
    Ad, Bd = np.asarray(design.Ad), np.asarray(design.Bd).reshape(4)
    assert Bd[1] > 0
    K = np.asarray(design.K, float).reshape(-1)[:4]
    e = np.array([0.0, 0.1, 0.0, 0.0])
    out = [(e.copy(), 0.0)]
    for k in range(steps):
        # the LQ law holds the unstable model; the rest excites both signs of the rate
        u = float(K @ e) + 0.15 * math.sin(0.07 * k) + 0.05 * rng.normal()
        free = Ad @ e + Bd * (u + d0)
        lo, hi = free[1] - 1.0, free[1] + 1.0
        for _ in range(200):
            v = 0.5 * (lo + hi)
            if v - free[1] + Bd[1] * fc * math.tanh(0.5 * (v + e[1]) / w) > 0:
                hi = v
            else:
                lo = v
        s = math.tanh(0.5 * (v + e[1]) / w)
        e = free - Bd * fc * s
        out.append((e.copy(), u))
    return out


def test_coulomb_fit_converges_to_the_generating_friction(cfg, design, rng):
    """On the linear model with a friction of exactly the fit's form, the estimate
    converges to its magnitude and the fit's offset to the model's offset (the samples
    scaled by 1 / coulomb_gain: 4000 at the default's 0.03, where 1e-6 is reached at
    about 1100)."""
    c = compensation.Compensator(design)
    fc, d0 = 0.04, -0.015
    seq = _friction_sequence(design, fc, d0, int(120 / cfg.compensation.coulomb_gain), rng)
    c.update(np.append(seq[0][0], 0.0), 0.0)
    for e, u in seq[1:]:
        c.update(np.append(e, 0.0), u)
    assert c.coulomb == pytest.approx(fc, rel=1e-6)
    assert c.fit_offset == pytest.approx(d0, rel=1e-6)


def test_coulomb_estimate_is_kept_over_a_hand_over_and_clipped(cfg, design, rng):
    c = Controller(design)
    comp = c.comp
    assert comp.coulomb == cfg.compensation.coulomb1
    # beyond coulomb_max, long enough for the configured step and sign to get there (the
    # wider the fit's sign, the smaller s at these rates and the slower the estimate)
    seq = _friction_sequence(design, 0.5, 0.0, int(100 / cfg.compensation.coulomb_gain), rng)
    for e, u in seq:
        comp.update(np.append(e, 0.0), u)
    assert comp.coulomb == cfg.compensation.coulomb_max
    c.set_history(supervisor.BALANCING, 0.0)               # a hand-over: the offset goes
    assert comp.coulomb == cfg.compensation.coulomb_max and comp.fit_offset == 0.0
    c.reset()                                              # a reset: the rig's estimate goes
    assert comp.coulomb == cfg.compensation.coulomb1


def test_compensated_torque_keeps_both_bounds(cfg, design, rng):
    """Whatever the observer holds, the balancing torque stays within the torque
    bounds and the rate bounds from the last torque."""
    m = cfg.mpc
    c = Controller(design)
    for _ in range(200):
        u_prev = rng.uniform(m.u_min, m.u_max)
        c.set_history(supervisor.BALANCING, u_prev)
        c.comp.d_hat = rng.uniform(-1, 1) * cfg.compensation.observer_limit
        c.comp.valid = False
        x = X_MID + rng.normal(0, [0.05, 0.3, 0.05, 0.5])
        r = c.step(x)
        assert m.u_min <= r.u <= m.u_max
        assert m.du_min - 1e-12 <= r.u - u_prev <= m.du_max + 1e-12


def _friction_run(cfg, design, coulomb1, index=0):
    sc = scenario_from_dict({
        "campaign": {"runs": 1, "seed": 4, "duration": 8.0},
        "initial": {"kind": "balance"},
        "truth": {"friction": {"coulomb1": coulomb1, "width": 0.01}},
    })
    spec = draw_run(sc, cfg, index)
    spec = dataclasses.replace(spec, x0=tuple(X_MID + np.array([0.05, 0.0, -0.05, 0.2])))
    _, rk4 = truth_functions(cfg.simulation.substeps)
    tr = simulate_rig(spec, Controller(design), rk4, cfg.mpc.T)
    return tr, rig_metrics(tr, spec, cfg.mpc.T, reference_angles(cfg))


@pytest.mark.parametrize("coulomb1", [0.02, 0.05])
def test_coulomb_feedforward_stops_the_hunting(cfg, design, coulomb1):
    """Coulomb friction on the arm (0.05 N m: the friction scenario's worst; the truth's
    smooth sign is 0.01 rad/s wide, narrower than the fit's): with the default
    compensation the last 2 s swing by at most +-2 encoder counts (issue 11), and with
    the observer alone (no Coulomb estimate) by more."""
    tr, _ = _friction_run(cfg, design, coulomb1)
    x = np.asarray(tr.x)[-200:]
    assert np.all(tr.mode == supervisor.BALANCING)
    half = max(np.ptp(x[:, 0]), np.ptp(x[:, 2])) / 2
    assert half <= 2 * COUNT, half / COUNT
    off = replace_section(cfg, "compensation", coulomb_gain=0.0)
    tr2, _ = _friction_run(off, make_design(off), coulomb1)
    x2 = np.asarray(tr2.x)[-200:]
    assert max(np.ptp(x2[:, 0]), np.ptp(x2[:, 2])) / 2 > 2 * COUNT


@pytest.mark.parametrize("section,key,value,msg", [
    ("swingup.plan", "torque", 1.2, "swingup.plan.torque = 1.2"),
    ("swingup.plan", "rate", 0.0, "swingup.plan.rate = 0.0"),
    ("swingup.plan", "duration", 1.505, "swingup.plan.duration = 1.505: must be a whole number of samples"),
    ("swingup.plan", "duration_max", 1.0, "swingup.plan.duration_max = 1.0: must be >= swingup.plan.duration"),
    ("swingup.plan", "pendulum_friction", -1e-3, "swingup.plan.pendulum_friction = -0.001"),
    ("swingup.plan", "substeps", 0, "swingup.plan.substeps = 0"),
    ("swingup.plan", "velocity_weight", -0.1, "swingup.plan.velocity_weight = -0.1"),
    ("swingup.plan", "velocity_weight", 2e3, "swingup.plan.velocity_weight = 2000.0"),
    ("swingup.plan", "du_weight", -1.0, "swingup.plan.du_weight = -1.0"),
    ("swingup.plan", "arm_rate_weight", 2e3, "swingup.plan.arm_rate_weight = 2000.0"),
    ("compensation", "observer_tau", 0.001, "compensation.observer_tau = 0.001: must be 0 (off) or at least mpc.T"),
    ("compensation", "observer_limit", 1.5, "compensation.observer_limit = 1.5"),
    ("compensation", "coulomb1", -0.1, "compensation.coulomb1 = -0.1"),
    ("compensation", "coulomb_width", 0.0, "compensation.coulomb_width = 0.0"),
    ("compensation", "coulomb_intent", 0.0, "compensation.coulomb_intent = 0.0"),
    ("compensation", "coulomb_intent_tau", 0.005, "compensation.coulomb_intent_tau = 0.005: must be 0 (none) or at least mpc.T"),
    ("compensation", "coulomb_intent_tau", -1.0, "compensation.coulomb_intent_tau = -1.0"),
    ("compensation", "coulomb_gain", 1.5, "compensation.coulomb_gain = 1.5"),
    ("compensation", "coulomb_max", 1.0, "compensation.coulomb_max = 1.0: must be below the torque bounds"),
    ("compensation", "coulomb1", 0.15, "compensation.coulomb1 = 0.15: must be at most compensation.coulomb_max = 0.1"),
    ("compensation", "coulomb_max", -0.1, "compensation.coulomb_max = -0.1: out of range"),
    ("compensation", "coulomb_max", 0.85, "compensation.coulomb_max = 0.85: with compensation.observer_limit = 0.2"),
    ("estimator", "disturbance_noise", -1.0, "estimator.disturbance_noise = -1.0"),
])
def test_new_keys_are_checked(cfg, section, key, value, msg):
    from pendubot_codegen.config import _validate
    bad = replace_section(cfg, section, **{key: value})
    with pytest.raises(ConfigError) as e:
        _validate(bad)
    assert msg in str(e.value) and "\n" not in str(e.value)


def test_coulomb_estimate_needs_the_observer(cfg):
    from pendubot_codegen.config import _validate
    with pytest.raises(ConfigError, match=re.escape("compensation.coulomb_gain = 0.1: the estimate needs the observer's residual")):
        _validate(replace_section(cfg, "compensation", coulomb_gain=0.1, observer_tau=0.0))


def test_an_estimate_clipped_to_zero_is_refused(cfg):
    from pendubot_codegen.config import _validate
    with pytest.raises(ConfigError, match=re.escape("compensation.coulomb_gain = 0.1: an estimate clipped to compensation.coulomb_max = 0 stays 0")):
        _validate(replace_section(cfg, "compensation", coulomb_gain=0.1, coulomb_max=0.0))


def test_disturbance_state_needs_the_ekf(cfg):
    from pendubot_codegen.config import _validate
    with pytest.raises(ConfigError, match=re.escape(f"estimator.disturbance_noise = "
                                                    f"{cfg.estimator.disturbance_noise!r}: a disturbance "
                                                    'state needs kind = "ekf"')):
        _validate(replace_section(cfg, "estimator", kind="kf"))


# --- C against Python ----------------------------------------------------------------

@pytest.fixture(scope="module")
def comp_variant(cfg, tmp_path_factory):
    """The default with the Coulomb estimate starting from a configured friction."""
    c2 = replace_section(cfg, "compensation", coulomb1=0.02, coulomb_width=0.05)
    return (c2,) + built_library(c2, tmp_path_factory, "plan")


def test_c_matches_python_on_plan_observer_and_feedforward(comp_variant):
    """The C step against the Python reference, closed loop from touches on the
    nominal model and on a heavier, more damped pendulum, with the observer and the
    Coulomb estimate starting from a configured friction."""
    c2, d, lib, h = comp_variant
    heavy = dataclasses.replace(c2.plant, m2=c2.plant.m2 * 1.15, b2=3e-3)
    cases = ((None, 0.0), (None, 0.1), (heavy, 0.0), (heavy, -0.1))
    for plant, q2, tc, tp in c_and_python_touches(c2, d, lib, h, cases):
        gap = np.max(np.abs(np.asarray(tc.x) - np.asarray(tp.x)))
        assert gap <= 1e-9, (plant, q2, gap)
        assert np.array_equal(np.asarray(tc.mode), np.asarray(tp.mode))
        assert np.any(np.asarray(tp.mode) == supervisor.BALANCING)


def test_c_keeps_and_forgets_the_coulomb_estimate_as_python(comp_variant, rng):
    """One workspace through balancing on a rig with friction, a non-finite sample, a
    fall to swing-up and a catch, a bumpless set_history and a reset: C equals Python
    at every step, and the estimate outlives the fall (it is the rig's) but not the
    reset."""
    from pendubot.cside.cbinding import CController
    c2, d, lib, h = comp_variant
    P, C = Controller(d), CController(lib, h)
    seq = [X_MID + e for e, _ in _friction_sequence(d, 0.06, 0.01, 700, rng)]
    out = X_MID + np.array([1.0, 0.0, 1.0, 0.0])          # far out of the balancing box
    script = ([("hist",)] + [("x", x) for x in seq[:300]] + [("x", np.full(4, np.nan))]
              + [("x", x) for x in seq[300:350]] + [("x", out)] * 3
              + [("x", x) for x in seq[350:450]] + [("hist",)] + [("x", x) for x in seq[450:550]]
              + [("reset",), ("hist",)] + [("x", x) for x in seq[550:700]])
    gap, modes, est = 0.0, [], []
    for a in script:
        if a[0] == "hist":
            P.set_history(supervisor.BALANCING, 0.0)
            C.set_history(supervisor.BALANCING, 0.0)
        elif a[0] == "reset":
            P.reset()
            C.reset()
            est.append(("reset", P.comp.coulomb))
        else:
            rp, rc = P.step(a[1]), C.step(a[1])
            assert rp.mode == rc.mode and rp.status == rc.status
            gap = max(gap, abs(rp.u - rc.u))
            modes.append(rp.mode)
            est.append((rp.mode, P.comp.coulomb))
    assert gap <= 1e-9, gap
    assert supervisor.SWINGUP in modes and modes[-1] == supervisor.BALANCING
    # the estimate at the fall and after the catch is the same, and well above its start
    fall = next(i for i, (m, _) in enumerate(est) if m == supervisor.SWINGUP)
    catch = next(i for i in range(fall, len(est)) if est[i][0] == supervisor.BALANCING)
    assert est[catch][1] == est[fall - 1][1] > 0.03
    assert ("reset", c2.compensation.coulomb1) in est

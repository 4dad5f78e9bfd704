"""DFKI's plant, simulation loop, leaderboard measures and controller interface
(python/pendubot/integrations: dfki_plant, dfki_sim, dfki_scores, dfki_benchmark,
double_pendulum; issue 19 items 3 and 4).

Truths: their equations of motion written out again here as matrices (M, C, G, F with
their motor inertia and Coulomb friction) and solved with numpy; their simulator's
rules stated as closed forms (the delay in samples, the step response's geometric
approach, an unactuated joint's torque doing nothing); their score formulas on
hand-made trajectories; and the swing-up of their plant by our generated C through
their interface, checked on their success test.
"""
import math
from pathlib import Path

import numpy as np
import pytest

from pendubot.integrations import dfki_scores as S
from pendubot.integrations.dfki_benchmark import (load_dfki_scenario, run_benchmark, run_one,
                                                  summarize, table_lines)
from pendubot.integrations.dfki_plant import DfkiPlant, ee_height, rhs, rk4_step
from pendubot.integrations.dfki_sim import (Imperfections, gauss_perturbations, simulate,
                                            v3_schedule)
from pendubot.integrations.double_pendulum import PendubotController, make_controller
from pendubot_codegen.config import ConfigError, load_config

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "configs" / "campaigns" / "dfki"
LEADERBOARD = DfkiPlant(m1=0.5234602302310271, m2=0.6255677234174437, l1=0.2, l2=0.3, r1=0.2,
                        r2=0.25569305436052964, I1=0.031887199591513114, I2=0.05086984812807257)


def their_matrices(p: DfkiPlant, x):
    """plant.py's mass_matrix, coriolis_matrix, gravity_vector, coulomb_vector and B."""
    q1, q2, dq1, dq2 = x
    c2, s2 = np.cos(q2), np.sin(q2)
    M = np.array([[p.I1 + p.I2 + p.m2 * p.l1**2 + 2 * p.m2 * p.l1 * p.r2 * c2 + p.gr**2 * p.Ir + p.Ir,
                   p.I2 + p.m2 * p.l1 * p.r2 * c2 - p.gr * p.Ir],
                  [p.I2 + p.m2 * p.l1 * p.r2 * c2 - p.gr * p.Ir, p.I2 + p.gr**2 * p.Ir]])
    C = np.array([[-2 * p.m2 * p.l1 * p.r2 * s2 * dq2, -p.m2 * p.l1 * p.r2 * s2 * dq2],
                  [p.m2 * p.l1 * p.r2 * s2 * dq1, 0.0]])
    G = np.array([-p.m1 * p.g * p.r1 * np.sin(q1)
                  - p.m2 * p.g * (p.l1 * np.sin(q1) + p.r2 * np.sin(q1 + q2)),
                  -p.m2 * p.g * p.r2 * np.sin(q1 + q2)])
    F = np.array([p.b1 * dq1 + p.cf1 * np.arctan(100 * dq1), p.b2 * dq2 + p.cf2 * np.arctan(100 * dq2)])
    B = np.diag([1.0, 0.0]) if p.tl2 == 0 else (np.diag([0.0, 1.0]) if p.tl1 == 0 else np.eye(2))
    return M, C, G, F, B


@pytest.mark.parametrize("seed", range(4))
def test_plant_rhs_is_their_forward_dynamics(seed):
    rng = np.random.default_rng(seed)
    p = LEADERBOARD.with_(b1=rng.uniform(-0.1, 0.1), b2=rng.uniform(-0.1, 0.1),
                          cf1=rng.uniform(-0.2, 0.2), cf2=rng.uniform(-0.2, 0.2),
                          Ir=rng.uniform(0, 1e-4), tl2=[0.0, 6.0][seed % 2])
    for _ in range(50):
        x = np.concatenate([rng.uniform(-7, 7, 2), rng.uniform(-15, 15, 2)])
        tau = rng.uniform(-6, 6, 2)
        M, C, G, F, B = their_matrices(p, x)
        ddq = np.linalg.solve(M, G + B @ tau - C @ x[2:] - F)
        got = rhs(p, x, *tau)
        np.testing.assert_allclose(got[:2], x[2:], rtol=0, atol=0)
        np.testing.assert_allclose(got[2:], ddq, rtol=1e-12, atol=1e-12)


def test_frictionless_plant_keeps_its_energy():
    """Kinetic (1/2 dq' M dq) plus potential energy is conserved without friction and
    torque, the motor inertia included: M and C belong together."""
    p = LEADERBOARD.with_(Ir=8e-5)

    def energy(x):
        M = their_matrices(p, x)[0]
        pot = (p.m1 * p.g * -p.r1 * np.cos(x[0])
               + p.m2 * p.g * (-p.l1 * np.cos(x[0]) - p.r2 * np.cos(x[0] + x[1])))
        return 0.5 * x[2:] @ M @ x[2:] + pot
    x = (2.0, -1.0, 3.0, -4.0)
    e0 = energy(np.array(x))
    for _ in range(2000):
        x = rk4_step(p, x, 0.0, 0.0, 5e-4)
    assert abs(energy(np.array(x)) - e0) < 1e-7


def test_plant_refuses_bad_values():
    with pytest.raises(ConfigError, match="I2 = -0.1"):
        LEADERBOARD.with_(I2=-0.1)
    with pytest.raises(ConfigError, match="cf1 = nan"):
        LEADERBOARD.with_(cf1=float("nan"))
    with pytest.raises(ConfigError, match="no joint"):
        LEADERBOARD.with_(tl1=0.0)


class Recorder:
    """A controller of their interface returning a fixed torque and keeping what it saw."""

    def __init__(self, u=(0.0, 0.0)):
        self.u, self.seen = np.asarray(u, float), []

    def get_control_output(self, x, t):
        self.seen.append(np.array(x))
        return self.u


def test_delay_is_their_whole_samples():
    """int(delay / dt) + 1 back in the record: whole samples, rounded down (0.0079 s: 3)."""
    for delay, back in ((0.0, 0), (0.004, 2), (0.006, 3), (0.0079, 3)):
        rec = Recorder()
        tr = simulate(LEADERBOARD, rec, (0.5, 0.2, 0.0, 0.0), 0.1, 0.002,
                      Imperfections(delay=delay))
        for k in range(back + 1, 40):
            np.testing.assert_array_equal(rec.seen[k], tr.X[k - back])


def test_step_response_and_unactuated_elbow():
    """u_out = u_last + k (u - u_last): 1 - (1 - k)^n toward a constant command; the
    elbow's torque and pulses change nothing (tl2 = 0), the shoulder's do."""
    tr = simulate(LEADERBOARD, Recorder((1.0, 3.0)), (0, 0, 0, 0), 0.02, 0.002,
                  Imperfections(u_responsiveness=0.3))
    n = np.arange(1, len(tr.U) + 1)
    np.testing.assert_allclose(tr.U[:, 0], 1 - 0.7 ** n, rtol=0, atol=1e-15)
    base = simulate(LEADERBOARD, Recorder((1.0, 0.0)), (0, 0, 0, 0), 0.02, 0.002)
    elbow = np.zeros((2, 10))
    elbow[1] = 5.0
    pulsed = simulate(LEADERBOARD, Recorder((1.0, 3.0)), (0, 0, 0, 0), 0.02, 0.002,
                      Imperfections(u_responsiveness=1.0, perturbation=elbow))
    np.testing.assert_array_equal(pulsed.X, base.X)
    elbow[0] = 0.5
    shoulder = simulate(LEADERBOARD, Recorder((1.0, 0.0)), (0, 0, 0, 0), 0.02, 0.002,
                        Imperfections(perturbation=elbow))
    assert np.max(np.abs(shoulder.X - base.X)) > 1e-6
    np.testing.assert_allclose(shoulder.U[:10, 0], 1.5)   # added after the clip


def test_torque_noise_and_clip():
    rng = np.random.default_rng(3)
    tr = simulate(LEADERBOARD, Recorder((5.5, 0.0)), (0, 0, 0, 0), 2.0, 0.002,
                  Imperfections(u_sigma=1.0), rng)
    assert np.max(tr.U[:, 0]) == 6.0 and np.all(tr.U[:, 1] == 0.0)
    assert 0.3 < np.mean(tr.U[:, 0] == 6.0) < 0.4   # P(5.5 + N(0, 1) > 6) = 0.31


def test_gauss_pulses_follow_their_rules():
    rng = np.random.default_rng(5)
    for _ in range(20):
        arr, mu, sig, amp = gauss_perturbations(10.0, 0.002, rng, 3, 1.0, (0.05, 0.1), (0.5, 5.0))
        assert arr.shape == (2, 5000)
        m = np.sort(mu.ravel())
        assert m[0] >= 1.0 and np.all(np.diff(m) >= 1.0) and m[-1] < 10.0
        assert np.all((sig >= 0.05) & (sig <= 0.1))
        assert np.all((np.abs(amp) >= 0.5) & (np.abs(amp) <= 5.0))
        j, i = 0, int(np.argmax(np.abs(amp[0])))
        k = int(round(mu[j, i] / 0.002))   # the pulse's centre, the others >= 1 s away
        assert arr[j, k] == pytest.approx(amp[j, i], abs=1e-3 + abs(amp[j, i]) * 2e-3)


def test_v3_schedule_is_their_draws():
    """GlobalPolicyTestingControllerV2's constructor draws, from the same legacy seed."""
    s = v3_schedule(np.random.RandomState(333))
    r = np.random.RandomState(333)
    states = r.uniform(0.0, 2 * np.pi, (151, 4)) - np.pi
    times = np.linspace(60 / 16, 60 - 60 / 16, 15) + 2.0 * (r.rand(15) - 0.5)
    np.testing.assert_array_equal(s.times, times)
    np.testing.assert_array_equal(np.array(s.postures), states[:15, :2])


def test_final_success_wraps_as_theirs():
    goal, eps = (math.pi, 0.0, 0.0, 0.0), (0.35, 0.35, 1.0, 1.0)
    assert S.final_success((math.pi + 4 * math.pi, 2 * math.pi - 0.1, 0.5, -0.5), goal, eps)
    assert not S.final_success((math.pi, 0.0, 1.0, 0.0), goal, eps)     # |dq1| not < 1
    assert not S.final_success((math.pi - 0.36, 0.0, 0.0, 0.0), goal, eps)
    assert not S.final_success((0.0, math.pi, 0.0, 0.0), goal, eps)     # arm down


def test_performance_score_by_hand():
    """A run hanging, then up from t = 4 s: swing-up time 4 s; the score's formula."""
    class Tr:
        pass
    n = 5001
    T = np.arange(n) * 0.002
    X = np.zeros((n, 4))
    X[T >= 4.0, 0] = math.pi
    X[:, 2] = 1.0                        # velocity cost: 1 per s
    U = np.zeros((n - 1, 2))
    U[::2, 0] = 1.0                      # torque cost 0.5 per s; smoothness: diffs of +-1
    tr = Tr()
    tr.T, tr.X, tr.U = T, X, U
    c = S.performance_v2(tr, LEADERBOARD)
    t_up = T[np.argmax(T >= 4.0)]
    assert c["success"] and c["swingup_time"] == t_up
    n_saved = n - 1
    assert c["velocity_cost"] == pytest.approx(0.002 * (n_saved - 1))
    assert c["tau_cost"] == pytest.approx(0.002 * len(range(0, n_saved - 1, 2)))
    assert c["tau_smoothness"] == pytest.approx(1.0, abs=1e-3)
    assert c["energy"] == pytest.approx(math.pi * (U[np.argmax(T >= 4.0) - 1, 0]))
    want = 1 - (math.tanh(math.pi * t_up / 20) + math.tanh(math.pi * c["energy"] / 60)
                + math.tanh(math.pi * c["tau_cost"] / 20) + math.tanh(math.pi * c["tau_smoothness"] / 0.1)
                + math.tanh(math.pi * c["velocity_cost"] / 400)) / 5
    assert c["score"] == pytest.approx(want, rel=1e-12)
    X[-2, 0] = 0.0      # the last saved sample down: their scan starts before it, still a success
    assert S.performance_v2(tr, LEADERBOARD)["success"]
    X[-3, 0] = 0.0                       # the next-to-last saved sample down: no success
    assert S.performance_v2(tr, LEADERBOARD)["score"] == 0.0


def test_criterion_rules():
    assert S.criterion_score([[True, False], [True, True]], "each") == 0.75
    assert S.criterion_score([[True, False], [True, True], [False, False, True]], "majority") == 1 / 3
    with pytest.raises(ValueError, match="rule = 'mean'"):
        S.criterion_score([[True]], "mean")


# -- the interface -------------------------------------------------------------------
class FakeC:
    """A C controller stand-in: the torque is the number of steps taken."""

    def __init__(self):
        self.n, self.resets, self.angles, self.states = 0, 0, [], []

    def reset(self):
        self.resets += 1

    def step_angles(self, q):
        self.n += 1
        self.angles.append(list(q))
        return type("R", (), {"u": float(self.n)})()

    def step(self, x):
        self.n += 1
        self.states.append(np.array(x))
        return type("R", (), {"u": float(self.n)})()


def test_interface_decimates_and_holds():
    c = FakeC()
    ctl = PendubotController(c, 0.01)
    ctl.init()
    t, out = 0.0, []
    for _ in range(26):                  # their loop: t accumulates dt
        out.append(ctl.get_control_output([0.3, 0.1, 0.0, 0.0], t)[0])
        t += 0.002
    assert c.n == 6 and out == [1.0] * 5 + [2.0] * 5 + [3.0] * 5 + [4.0] * 5 + [5.0] * 5 + [6.0]
    np.testing.assert_allclose(c.angles[0], [0.3 - math.pi / 2, 0.1])
    ramp = PendubotController(FakeC(), 0.01, hold="ramp")
    got = [ramp.get_control_output([0, 0, 0, 0], 0.002 * k)[0] for k in range(11)]
    np.testing.assert_allclose(got, [1, 1, 1, 1, 1, 1, 1.2, 1.4, 1.6, 1.8, 2.0])
    st = FakeC()
    PendubotController(st, 0.01, measure="state").get_control_output([0.3, 0.1, 2.0, 3.0], 0.0)
    np.testing.assert_allclose(st.states[0], [0.3 - math.pi / 2, 2.0, 0.1, 3.0])


def test_interface_restarts_on_a_gap_or_time_going_back():
    c = FakeC()
    ctl = PendubotController(c, 0.01)
    ctl.init()
    for k in range(10):
        ctl.get_control_output([0, 0, 0, 0], 0.002 * k)
    assert c.resets == 1 and ctl.restarts == 0
    ctl.get_control_output([0, 0, 0, 0], 0.3)       # their v3 reset: 0.2 s without calls
    assert c.resets == 2 and ctl.restarts == 1
    ctl.get_control_output([0, 0, 0, 0], 0.0)       # a new run without init()
    assert c.resets == 3 and ctl.restarts == 2


def test_interface_refuses_bad_input():
    with pytest.raises(ConfigError, match="measure = 'rates'"):
        PendubotController(FakeC(), 0.01, measure="rates")
    with pytest.raises(ConfigError, match="hold = 'foh'"):
        PendubotController(FakeC(), 0.01, hold="foh")
    with pytest.raises(ConfigError, match="T = 0"):
        PendubotController(FakeC(), 0)
    with pytest.raises(ConfigError, match="gap = 0.005"):
        PendubotController(FakeC(), 0.01, gap=0.005)
    ctl = PendubotController(FakeC(), 0.01)
    with pytest.raises(ValueError, match="shape"):
        ctl.get_control_output([0, 0, 0], 0.0)
    with pytest.raises(ValueError, match="t = nan"):
        ctl.get_control_output([0, 0, 0, 0], float("nan"))


# -- scenarios ---------------------------------------------------------------------
def test_shipped_scenarios_are_their_protocols():
    rob = load_dfki_scenario(SCEN / "robustness_v2.toml")
    assert [c.name for c in rob.criteria] == ["model", "measurement_noise", "u_noise",
                                              "u_responsiveness", "delay", "perturbation"]
    assert len(rob.specs()) == 210 + 210 + 210 + 21 + 21 + 50
    model = rob.criteria[0]
    lv = dict.fromkeys(lab for lab, _ in model.levels(rob.plant))
    assert list(lv) == ["Ir", "m1r1", "I1", "b1", "cf1", "m2r2", "m2", "I2", "b2", "cf2"]
    i1 = [v for lab, v in model.levels(rob.plant) if lab == "I1"]
    np.testing.assert_allclose(i1, np.linspace(0.75, 1.25, 21) * 0.031887199591513114)
    assert load_dfki_scenario(SCEN / "simulation_v2.toml").kind == "performance"
    v3 = load_dfki_scenario(SCEN / "simulation_v3.toml")
    assert (v3.kind, v3.t_final, v3.n_disturbances, v3.seed) == ("resets", 60.0, 15, 333)


@pytest.mark.parametrize("edit, msg", [
    (("kind = \"robustness\"", "kind = \"speed\""), "dfki.kind = 'speed'"),
    (("rule = \"majority\"", "rule = \"most\""), "rule = 'most'"),
    (("dt = 0.002", "dt = -1"), "dfki.run.dt = -1"),
    (("m2 = 0.6255677234174437", "m2 = 0.0"), "m2 = 0.0"),
    (("b2 = [\"abs\"", "b3 = [\"abs\""), "parameters.b3: unknown"),
    (("hold = \"zoh\"", "hold = \"spline\""), "hold = 'spline'"),
    (("seed = 0", "seed = 0\nspeed = 1"), "dfki.speed: unknown key"),
])
def test_scenario_errors_name_the_value(tmp_path, edit, msg):
    text = (SCEN / "robustness_v2.toml").read_text()
    assert edit[0] in text
    p = tmp_path / "bad.toml"
    p.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(ConfigError, match=msg.replace("[", r"\[")):
        load_dfki_scenario(p)


# -- our C behind their interface, on their plant -------------------------------------
@pytest.fixture(scope="module")
def dfki_generated(tmp_path_factory):
    from pendubot.cside.build import build
    from pendubot_codegen.design import make_design
    from pendubot_codegen.export import generate
    cfg_path = ROOT / "configs" / "dfki_pendubot.toml"
    gen = tmp_path_factory.mktemp("dfki") / "generated"
    generate(make_design(load_config(cfg_path)), gen)
    build(gen)
    return cfg_path, gen


def their_loop(ctl, x, n: int, t: float = 0.0, p: DfkiPlant = LEADERBOARD, dt: float = 0.002):
    """n calls of ctl every dt, each followed by a numpy RK4 step of their equations (the
    loop of their simulator, written here): the last state and time, the end effector's
    heights; every torque within their 6 N m on the shoulder, none on the elbow."""
    x, heights = np.asarray(x, float), []
    _, _, _, _, B = their_matrices(p, x)
    for _ in range(n):
        u = ctl.get_control_output(x, t)
        assert abs(u[0]) <= 6.0 and u[1] == 0.0

        def f(y):
            Mi, Ci, Gi, Fi, _ = their_matrices(p, y)
            return np.concatenate([y[2:], np.linalg.solve(Mi, Gi + B @ u - Ci @ y[2:] - Fi)])
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt * (k1 + 2 * (k2 + k3) + k4) / 6
        t += dt
        heights.append(ee_height(p, x[0], x[1]))
    return x, t, np.array(heights)


def test_generated_c_swings_their_plant_up(dfki_generated):
    """make_controller's C controller, called every 0.002 s by a numpy RK4 of their
    equations: up at 10 s on their test."""
    cfg, gen = dfki_generated
    ctl = make_controller(cfg, gen)
    ctl.init()
    x, t, heights = their_loop(ctl, np.zeros(4), 5000)
    assert S.final_success(x, (math.pi, 0, 0, 0), (0.35, 0.35, 1.0, 1.0))
    assert ctl.steps == 1000                      # one C step per 0.01 s
    assert np.all(np.array(heights[-2500:]) > 0.45)   # up for the last 5 s at least


def _generated(name: str, tmp_path_factory):
    """configs/<name>.toml and a folder generated from it (built on first use)."""
    from pendubot_codegen.design import make_design
    from pendubot_codegen.export import generate
    cfg_path = ROOT / "configs" / f"{name}.toml"
    gen = tmp_path_factory.mktemp(name) / "generated"
    generate(make_design(load_config(cfg_path)), gen)
    return cfg_path, gen


@pytest.fixture(scope="module")
def dfki_nmpc_generated(tmp_path_factory):
    return _generated("dfki_nmpc", tmp_path_factory)


def test_generated_nmpc_reaches_the_top_from_anywhere_and_after_a_reset(dfki_nmpc_generated):
    """controller.kind = "nmpc" behind their interface (the generated NMPC, the EKF on the
    angles): from a posture three turns on with both links moving, the top within 3 s and
    held; then their v3 reset (the calls stop for 0.2 s while the pendulum is put elsewhere)
    restarts it, and it reaches the top again from hanging. Their success test on the
    wrapped state; a reference 3 turns away would have it unwind them first."""
    cfg, gen = dfki_nmpc_generated
    ctl = make_controller(cfg, gen)
    ctl.init()
    x0 = np.array([3 * 2 * math.pi + 1.0, -0.5, 2.0, -3.0])
    x, t, h = their_loop(ctl, x0, 2500)
    assert S.final_success(x, (math.pi, 0, 0, 0), (0.35, 0.35, 1.0, 1.0))
    assert np.all(h[-500:] > 0.45)                       # up for the last second at least
    assert abs(x[0] - x0[0]) < 2 * math.pi               # not a turn unwound
    assert ctl.restarts == 0
    x, t, h = their_loop(ctl, np.zeros(4), 2500, t=t + 0.2)
    assert ctl.restarts == 1
    assert S.final_success(x, (math.pi, 0, 0, 0), (0.35, 0.35, 1.0, 1.0))
    assert np.all(h[-500:] > 0.45)
    assert ctl.steps == 1000                             # one step a 0.01 s (since init)


def test_nmpc_interface_refuses_what_it_cannot_fly(dfki_nmpc_generated, tmp_path):
    """An NMPC configuration behind their interface whose NMPC would run on the kf (its
    filter needs the linear MPC's balancing mode), in [estimator] or in [nmpc.estimator]:
    one ConfigError naming the key, from run_benchmark before any worker starts (not a pool
    restarting a failing worker for ever)."""
    from pendubot.integrations.double_pendulum import check_nmpc_interface
    cfg, gen = dfki_nmpc_generated
    text = Path(cfg).read_text()
    sc = load_dfki_scenario(SCEN / "simulation_v3.toml")
    for edits, key in (((('kind = "ekf"', 'kind = "kf"'), ("disturbance_noise = 3e-3", "disturbance_noise = 0.0")),
                        "estimator.kind"),
                       (((None, '\n[nmpc.estimator]\nkind = "kf"\ndisturbance_noise = 0.0\n'),),
                        "nmpc.estimator.kind")):
        t = text
        for old, new in edits:
            if old is None:   # a table appended after the file's last ([nmpc]'s keys)
                t += new
                continue
            assert old in t
            t = t.replace(old, new, 1)
        bad = tmp_path / f"{key}.toml"
        bad.write_text(t)
        with pytest.raises(ConfigError, match=key):
            check_nmpc_interface(load_config(bad))
        from pendubot_codegen.design import make_design
        from pendubot_codegen.export import generate
        g = tmp_path / f"gen-{key}"
        generate(make_design(load_config(bad)), g)
        with pytest.raises(ConfigError, match=key):
            run_benchmark(sc, bad, g, workers=2, runs=1, progress=False)


def test_plan_then_nmpc_needs_the_linear_mpcs_brake():
    """swing_up = "lmpc" behind their interface hands over at the linear MPC's first brake:
    refused, naming the key, where the linear MPC has none (mid without [recovery])."""
    import tomllib
    from pendubot.integrations.double_pendulum import check_nmpc_interface
    from pendubot_codegen.config import config_from_dict
    raw = tomllib.loads((ROOT / "configs" / "paper.toml").read_text())
    raw["controller"], raw["nmpc"] = {"kind": "nmpc"}, {"swing_up": "lmpc"}
    check_nmpc_interface(config_from_dict(raw))
    raw["recovery"] = dict(raw["recovery"], enabled=False)
    with pytest.raises(ConfigError, match='nmpc.swing_up = "lmpc": .* \\[recovery\\] enabled = true'):
        check_nmpc_interface(config_from_dict(raw))


@pytest.fixture(scope="module")
def dfki_plan_nmpc_generated(tmp_path_factory):
    return _generated("dfki_plan_nmpc", tmp_path_factory)


def test_plan_then_nmpc_behind_their_interface(dfki_plan_nmpc_generated):
    """[nmpc] swing_up = "lmpc" behind their interface, on their equations: from hanging at
    rest the linear MPC's plan swings up and its balancing holds (the NMPC never asked);
    after their v3 reset into a state off any plan (arm 1 rad out, both links moving) the
    linear MPC brakes at once and the NMPC, on its own EKF ([nmpc.estimator], the generated
    folder's nmpc_estimator/), brings it to the top and holds it."""
    from pendubot_codegen.config import NMPC_ESTIMATOR_DIR
    cfg, gen = dfki_plan_nmpc_generated
    assert (gen / NMPC_ESTIMATOR_DIR / "design.json").is_file()
    ctl = make_controller(cfg, gen)
    ctl.init()
    x, t, h = their_loop(ctl, np.zeros(4), 2500)
    reg = ctl.c
    assert S.final_success(x, (math.pi, 0, 0, 0), (0.35, 0.35, 1.0, 1.0))
    assert np.all(h[-250:] > 0.45)
    assert not reg.lmpc_done and reg.lmpc_samples == 500     # every sample its
    x, t, h = their_loop(ctl, np.array([1.0, 0.5, 3.0, -4.0]), 2000, t=t + 0.2)
    assert ctl.restarts == 1 and reg.lmpc_done and reg.lmpc_samples <= 1
    assert S.final_success(x, (math.pi, 0, 0, 0), (0.35, 0.35, 1.0, 1.0))
    assert np.all(h[-500:] > 0.45)


def test_benchmark_runs_and_scores(dfki_generated):
    """A few runs of each criterion through the worker pool; the table has our row and
    the published ones."""
    cfg, gen = dfki_generated
    sc = load_dfki_scenario(SCEN / "robustness_v2.toml")
    rows = run_benchmark(sc, cfg, gen, workers=2, runs=4, progress=False)
    assert len(rows) == 4 and all(r["criterion"] == "model" for r in rows)
    s = summarize(sc, rows)
    assert "overall" not in s and s["criteria"] == {}    # the model sweep is incomplete
    ctl = make_controller(cfg, gen)
    r = run_one(sc, (5, 0, 0), ctl)                      # one perturbation run
    assert r["criterion"] == "perturbation" and isinstance(r["success"], bool)
    lines = table_lines(sc, s)
    assert lines[0].startswith("| controller | model") and any("AR-EAPO" in ln for ln in lines)


def test_replica_matches_their_simulator_when_installed(dfki_generated):
    """With their package importable (not a dependency: benchmarks/dfki_crosscheck.py says
    how), their Simulator and ours give the same closed loop with our C inside."""
    pytest.importorskip("double_pendulum.simulation.simulation")
    from double_pendulum.model.plant import DoublePendulumPlant
    from double_pendulum.simulation.simulation import Simulator
    cfg, gen = dfki_generated
    ctl = make_controller(cfg, gen)
    p = LEADERBOARD.with_(cf2=0.05)
    sim = Simulator(plant=DoublePendulumPlant(
        mass=[p.m1, p.m2], length=[p.l1, p.l2], com=[p.r1, p.r2], damping=[0.0, 0.0], gravity=p.g,
        coulomb_fric=[p.cf1, p.cf2], inertia=[p.I1, p.I2], motor_inertia=0.0, torque_limit=[6.0, 0.0]))
    sim.set_motor_parameters(u_responsiveness=0.7)
    ctl.init()
    _, X, _ = sim.simulate(t0=0.0, x0=[0.0] * 4, tf=4.0, dt=0.002, controller=ctl)
    ctl.init()
    ours = simulate(p, ctl, (0.0,) * 4, 4.0, 0.002, Imperfections(u_responsiveness=0.7))
    assert np.max(np.abs(np.asarray(X) - ours.X)) < 1e-9

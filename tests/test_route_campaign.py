"""Route campaigns (python/pendubot/nmpc/route_campaign.py, route_controller.py; issue 20
item 3): the leg logic on synthetic states (independent of any controller), the scenario's
checks, the draws, the judging of a run on the truth, the C RTI against the Python along a
route whose reference changes, and the command end to end."""
import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from pendubot.cli import main
from pendubot.nmpc.problem import ocp_from_config
from pendubot.nmpc.route import RECENTRE, RouteSpec, Sequencer, run_route
from pendubot.nmpc.route_campaign import draw_route_run, route_spec
from pendubot.nmpc.route_controller import decimation
from pendubot.sim.scenario import load_scenario, scenario_from_dict
from pendubot_codegen.config import ConfigError, load_config
from pendubot_codegen.task import EQUILIBRIA

ROOT = Path(__file__).resolve().parents[1]
ROUTE_CFG = ROOT / "configs" / "route.toml"
ROUTE_SC = ROOT / "configs" / "campaigns" / "route.toml"
ROUTE_RIG_SC = ROOT / "configs" / "campaigns" / "route_rig.toml"
MID, TOP = np.array(EQUILIBRIA["mid"]), np.array(EQUILIBRIA["up-up"])


def _feed(seq, states):
    k = 0
    for x in states:
        if not seq.observe(k, x):
            break
        k += 1
    return k


def test_sequencer_reached_after_settle_and_ends_after_dwell():
    """dt 0.1 s, settle 0.3 s (3 samples), dwell 0.5 s: outside for 4 samples, then inside.
    Reached at the first of the 3 inside samples (k = 4), ended 5 samples later (k = 9)."""
    spec = RouteSpec(("mid", "up-up"), dwell=0.5, settle=0.3, tol_angle=0.05, tol_rate=0.5)
    seq = Sequencer(spec, 0.1)
    far, near = TOP + [0.2, 0, 0, 0], TOP + [0.04, 0.4, -0.04, -0.4]
    k = _feed(seq, [far] * 4 + [near] * 20)
    lg = seq.legs[0]
    assert (lg.k_start, lg.k_reached, lg.k_end) == (0, 4, 9)
    assert seq.state == "complete" and k == 9


def test_sequencer_inside_must_be_consecutive_and_angles_wrap():
    spec = RouteSpec(("mid", "up-up"), dwell=0.0, settle=0.3)
    seq = Sequencer(spec, 0.1)
    # the leg's reference set at the top's own turns by the first state, then the state a
    # turn on (the same point): inside only with the angles wrapped
    near_wrapped = TOP + [2 * math.pi, 0.0, -2 * math.pi + 0.01, 0.0]
    far = TOP + [0.0, 0.0, 0.06, 0.0]
    _feed(seq, [far, near_wrapped, near_wrapped, far, near_wrapped, near_wrapped, near_wrapped, far])
    np.testing.assert_allclose(seq.legs[0].ref.x, TOP)
    assert seq.legs[0].k_reached == 4


def test_sequencer_timeout_and_next_leg_reference_at_nearest_turn():
    spec = RouteSpec(("down-down", "mid", "up-up"), dwell=0.1, settle=0.1, leg_timeout=0.5,
                     tol_angle=0.2)
    seq = Sequencer(spec, 0.1)
    # mid reached with both links a turn on (and 0.1 rad off): the top nearest that is
    # q1 + 1 turn (4.81 - 1.57 is 0.52 turn) and q2 + 2 turns (9.52 - 0 is 1.52 turns)
    x_mid_turned = MID + [2 * math.pi + 0.1, 0, 2 * math.pi + 0.1, 0]
    _feed(seq, [np.array(EQUILIBRIA["down-down"])] + [x_mid_turned] * 12)
    assert len(seq.legs) == 2
    np.testing.assert_allclose(seq.legs[0].ref.x, MID)   # leg 1 started at rest hanging: no turn
    np.testing.assert_allclose(seq.legs[1].ref.x, TOP + [2 * math.pi, 0, 4 * math.pi, 0])
    assert seq.state == "timeout" and seq.legs[1].k_reached is None
    assert seq.legs[1].k_end - seq.legs[1].k_start == 5


def test_recentre_only_past_the_threshold():
    seq = Sequencer(RouteSpec(("mid", "up-up")), 0.01)
    seq.observe(0, MID)
    for turns in (0.5, 0.6, 0.74):   # a pendulum swinging about hanging is not a spin
        assert not seq.recentre(TOP + [0.0, 0.0, 2 * math.pi * turns, 0.0])
    spun = TOP + [2 * math.pi * (RECENTRE + 0.01), 0, 0, 0]
    assert seq.recentre(spun) and seq.recentred == 1
    assert abs(seq.ref.x[0] - TOP[0] - 2 * math.pi) < 1e-12


def test_decimation_names_the_values():
    assert decimation(0.02, 0.01) == 2 and decimation(0.01, 0.01) == 1
    with pytest.raises(ConfigError, match="nmpc.dt = 0.015"):
        decimation(0.015, 0.01)


@pytest.mark.parametrize("patch, msg", [
    ({"route": {"legs": "mid,top"}}, "route.legs"),
    ({"route": {"legs": "mid"}}, "needs a start"),
    ({"route": {"legs": "mid,up-up", "dwell": [2.0, 1.0]}}, "route.dwell"),
    ({"route": {"legs": "mid,up-up", "tol_angle": 0.0}}, "route.tol_angle"),
    ({"route": {"legs": "mid,up-up"}, "initial": {"kind": "balance"}}, "initial.kind"),
    ({"route": {"legs": "mid,up-up"}, "measurement": {"kind": "encoder", "rates": "chain"}},
     "measurement.rates"),
    ({"route": {"legs": "mid,up-up", "lag": 1}}, "lag"),
    ({"route": {"dwell": 2.0}}, "route.legs"),
    ({"route": {"legs": "mid,up-up", "settle": 3.0, "leg_timeout": 2.0}}, "route.settle"),
    # judged by [route]'s tolerances: these would be ignored silently
    ({"route": {"legs": "mid,up-up"}, "success": {"tol": 0.1}}, "success.*remove the \\[success\\]"),
    ({"route": {"legs": "mid,up-up"}, "report": {"map": ["m1", "m2"]}}, "report"),
])
def test_route_scenario_refuses(patch, msg):
    with pytest.raises(ConfigError, match=msg):
        scenario_from_dict(patch)


def test_route_draws_are_per_run_and_leave_the_rig_unchanged():
    sc = load_scenario(ROUTE_RIG_SC)
    cfg = load_config(ROUTE_CFG)
    a, b = route_spec(sc, 3), route_spec(sc, 4)
    assert a == route_spec(sc, 3) and a.dwells != b.dwells
    assert all(sc.route.dwell.lo <= d <= sc.route.dwell.hi for d in a.dwells + b.dwells)
    # the rig of run i is rig.toml's run i (same seed and truth), its touch moved to the start
    from pendubot.sim.rig import draw_run
    rig = load_scenario(ROOT / "configs" / "campaigns" / "rig.toml")
    r0, r1 = draw_run(rig, cfg, 3), draw_route_run(sc, cfg, 3).rig
    assert r0.p == r1.p and r0.offset == r1.offset and r0.noise_seed == r1.noise_seed
    np.testing.assert_allclose(np.array(r1.x0) - EQUILIBRIA["down-down"],
                               np.array(r0.x0) - EQUILIBRIA["down-down"])


def test_route_from_anywhere_starts_where_anywhere_does():
    """route_anywhere_rig_top.toml's run i is anywhere_rig.toml's run i: the same rig and the
    same start, not moved to the route's first equilibrium (a touch route's is moved)."""
    from pendubot.sim.rig import draw_run
    cfg = load_config(ROUTE_CFG)
    sc = load_scenario(ROOT / "configs" / "campaigns" / "route_anywhere_rig_top.toml")
    plain = load_scenario(ROOT / "configs" / "campaigns" / "anywhere_rig.toml")
    for i in (0, 7):
        r0, r1 = draw_run(plain, cfg, i), draw_route_run(sc, cfg, i).rig
        assert r0.p == r1.p and r0.offset == r1.offset and r0.x0 == r1.x0
        q1, dq1, q2, dq2 = r1.x0   # anywhere.toml's box, not a touch of hanging
        assert -math.pi <= q1 < math.pi and -math.pi <= q2 < math.pi
        assert abs(dq1) <= 6.0 and abs(dq2) <= 12.0
    starts = [draw_route_run(sc, cfg, i).rig.x0 for i in range(20)]
    assert max(abs(x[2]) for x in starts) > 1.0   # spread over the turn


def test_c_route_equals_python_route(tmp_path):
    """The generated C RTI and the Python RTI along mid -> up-up -> mid (the reference and
    terminal weight changing at the leg's end, the stage weights at each arrival and
    departure, route.toml's plan margin): the same torques to 1e-9."""
    cfg = load_config(ROUTE_CFG)
    ocp = ocp_from_config(cfg)
    assert ocp.u_tighten > 0 and cfg.nmpc.hold_weights is not None
    spec = RouteSpec(("mid", "up-up", "mid"), dwell=0.2, settle=0.2)
    x0 = MID + [0.0, 0.0, 0.02, 0.0]
    hold = cfg.nmpc.hold_weights
    py = run_route(ocp, spec, x0=x0, controller="python", hold=hold)
    c = run_route(ocp, spec, x0=x0, controller="c", build_dir=tmp_path / "c", hold=hold)
    assert py.complete and c.complete and len(py.u) == len(c.u)
    assert np.max(np.abs(py.u - c.u)) <= 1e-9
    assert [l.t_reached for l in py.legs] == [l.t_reached for l in c.legs]


@pytest.fixture(scope="module")
def route_generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("route_gen")
    assert main(["generate", "--config", str(ROUTE_CFG), "--out", str(out)]) == 0
    return out


def test_route_campaign_command(route_generated, tmp_path, capsys):
    """A few nominal routes end to end: the table, the files, each row's class judged again
    here from its own columns."""
    out = tmp_path / "c"
    table = tmp_path / "t.md"
    rc = main(["campaign", "--config", str(ROUTE_CFG), "--generated", str(route_generated),
               "--scenario", str(ROUTE_SC), "--runs", "3", "--workers", "1", "--out", str(out),
               "--no-progress", "--table", str(table)])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "routes complete" in text and "route.toml" in table.read_text()
    s = json.loads((out / "summary.json").read_text())
    assert s["runs"] == 3 and sum(s["classes"].values()) == 3
    rows = list(csv.DictReader(open(out / "runs.csv")))
    for r in rows:   # a complete row's own columns say so: every leg's true end inside
        if r["class"] == "complete":
            assert all(float(r[f"leg{i}_err_angle"]) < 0.05 and float(r[f"leg{i}_err_rate"]) < 0.5
                       for i in range(1, 5))
            assert float(r["max_abs_u"]) <= 1.0 + 1e-9 and r["failed_leg"] == ""
    assert (out / "routes.png").stat().st_size > 10_000


def test_route_campaign_refuses_mixing_and_dask_options(route_generated, tmp_path):
    rig = str(ROOT / "configs" / "campaigns" / "rig.toml")
    base = ["campaign", "--config", str(ROUTE_CFG), "--generated", str(route_generated),
            "--out", str(tmp_path)]
    assert main(base + ["--scenario", str(ROUTE_SC), rig]) == 2
    assert main(base + ["--scenario", str(ROUTE_SC), "--chunk", "4"]) == 2
    assert main(base + ["--scenario", str(ROUTE_SC), "--worst", "5"]) == 2   # no Fig. 6 of routes
    assert main(base + ["--scenario", str(ROUTE_SC), "--worst", "0"]) == 2   # given is given


def test_swing_up_key_is_checked():
    import tomllib
    from pendubot_codegen.config import config_from_dict
    raw = tomllib.loads(ROUTE_CFG.read_text())
    raw["nmpc"]["swing_up"] = "both"
    with pytest.raises(ConfigError, match="nmpc.swing_up"):
        config_from_dict(raw)
    assert load_config(ROUTE_CFG).nmpc.swing_up == "lmpc"


def test_the_nmpc_estimator_library_is_its_own_folder_or_the_linear_mpcs(tmp_path):
    """[nmpc.estimator]: the NMPC's estimator is the library of the generated folder's
    nmpc_estimator/ (refused, naming it, when the folder lacks it or is not given);
    without the table, the linear MPC's library itself."""
    import tomllib
    from pendubot.command_common import nmpc_estimator_lib
    from pendubot.nmpc.route_campaign import make_route_controller
    from pendubot_codegen.config import config_from_dict
    plain = load_config(ROUTE_CFG)
    assert nmpc_estimator_lib(plain, "lib.so", tmp_path) == "lib.so"
    raw = tomllib.loads(ROUTE_CFG.read_text())
    raw["nmpc"]["estimator"] = {"delay": 0}
    own = config_from_dict(raw)
    with pytest.raises(ConfigError, match="no nmpc_estimator/ there"):
        nmpc_estimator_lib(own, "lib.so", tmp_path)
    with pytest.raises(ConfigError, match="nmpc.estimator: the NMPC's own estimator needs the "
                                          "generated folder"):
        make_route_controller(own, None, "lib.so", "python", generated=None)


class _FakeRti:
    def __init__(self, u):
        self.u, self.fails, self.resets, self.u_prevs = u, 0, 0, []

    def reset(self, x, u_prev, ref):
        self.resets += 1
        self.u_prevs.append(u_prev)

    def step(self, x, ref):
        return self.u


class _FakeEst:
    def __init__(self, d):
        self.d, self.x = d, None

    def reset(self):
        pass

    def measure(self, q, u_prev):
        return self.x.copy()

    def after_step(self, u, u_prev):
        pass


def test_disturbance_fed_forward_only_near_the_equilibrium_low_passed_and_bounded():
    """A constant d = 0.5 N m estimate: near up-up the torque tends to u_nmpc - d_max (the
    low-pass of 0.5 s, the bound 0.1 N m), rate-limited; 1 rad away, u_nmpc itself."""
    from pendubot.nmpc.route_controller import RouteController
    spec = RouteSpec(("mid", "up-up"), dwell=100.0, leg_timeout=100.0)
    for offset, want in ((0.01, 0.3 - 0.1), (1.0, 0.3)):
        est = _FakeEst(0.5)
        est.x = TOP + [offset, 0.0, 0.0, 0.0]
        ctl = RouteController(_FakeRti(0.3), spec, 0.01, 0.02, est, bounds=(-1, 1, -0.05, 0.05),
                              disturbance=0.3, d_tau=0.5, d_max=0.1)
        us = [ctl.step_angles(np.zeros(2)).u for _ in range(600)]
        assert abs(us[-1] - want) < 1e-9
        assert np.all(np.abs(np.diff(us)) <= 0.05 + 1e-12)
    # the low-pass (0.5 s): after 50 samples of 0.01 s the estimate is 1 - 1/e of its value
    est = _FakeEst(0.05)
    est.x = TOP.copy()
    ctl = RouteController(_FakeRti(0.0), spec, 0.01, 0.01, est, bounds=(-1, 1, -1, 1),
                          disturbance=0.3, d_tau=0.5, d_max=0.1)
    us = [ctl.step_angles(np.zeros(2)).u for _ in range(50)]
    assert abs(-us[49] - 0.05 * (1 - math.exp(-1.0))) < 1e-12


def test_lmpc_flies_its_leg_then_the_nmpc_cold():
    from pendubot.nmpc.route_controller import RouteController

    class Lmpc:
        def __init__(self):
            self.calls, self.history = 0, []

        def reset(self):
            pass

        def set_history(self, mode, u):
            self.history.append(u)

        def step(self, x):
            self.calls += 1
            return type("R", (), {"u": 0.2, "status": 0, "iterations": 0})()

    spec = RouteSpec(("down-down", "mid", "up-up"), dwell=0.1, settle=0.1, leg_timeout=100.0)
    rti, lm = _FakeRti(-0.4), Lmpc()
    ctl = RouteController(rti, spec, 0.01, 0.01, None, bounds=(-1, 1, -1, 1), lmpc=lm,
                          lmpc_leg=("down-down", "mid"))
    us = [ctl.step(MID).u for _ in range(40)]
    # mid inside from the start: reached at sample 0 (known after the 10 of settle), ended
    # 0.1 s (10 samples) after the reached instant: 10 samples by the linear MPC
    assert lm.calls == 10 and us[:10] == [0.2] * 10 and us[10:] == [-0.4] * 30
    assert rti.resets == 1 and lm.history == [0.0]
    assert rti.u_prevs == [0.2]   # the NMPC starts from the torque the linear MPC applied last


def test_no_state_ramps_the_torque_to_zero_and_restarts_the_nmpc_cold():
    """NaN in: the torque goes to 0 at the rate bound (as the linear MPC's NONFINITE ramp),
    not held; when a state comes back the RTI is reset at it (its guess is stale)."""
    from pendubot.nmpc.route_controller import STATUS_NO_STATE, regulator
    rti = _FakeRti(0.9)
    ctl = regulator(rti, "up-up", 0.01, 0.01, None, bounds=(-1, 1, -0.25, 0.25))
    np.testing.assert_allclose([ctl.step(TOP).u for _ in range(4)], [0.25, 0.5, 0.75, 0.9])
    assert rti.resets == 1
    gone = [ctl.step(np.full(4, np.nan)) for _ in range(6)]
    assert [r.status for r in gone] == [STATUS_NO_STATE] * 6
    np.testing.assert_allclose([r.u for r in gone], [0.65, 0.4, 0.15, 0.0, 0.0, 0.0], atol=1e-12)
    assert ctl.no_state == 6
    assert ctl.step(TOP).u == 0.25 and rti.resets == 2   # cold, from the 0 N m applied last
    assert rti.u_prevs[-1] == 0.0


def test_spin_brake_takes_the_arm_above_the_rate_then_the_nmpc_cold():
    """[nmpc] spin_rate 20 rad/s, spin_kd 0.5: a pendulum at 25 rad/s gets u = -0.5 dq1 within
    the torque and rate bounds (the NMPC not asked); below the rate the NMPC again, reset."""
    from pendubot.nmpc.route_controller import STATUS_SPIN, regulator
    rti = _FakeRti(0.3)
    ctl = regulator(rti, "up-up", 0.01, 0.01, None, bounds=(-1, 1, -0.5, 0.5), spin=(20.0, 0.5))
    spinning = TOP + [0.0, 4.0, 0.0, 25.0]
    r = [ctl.step(spinning) for _ in range(3)]
    assert [x.status for x in r] == [STATUS_SPIN] * 3 and rti.resets == 0
    np.testing.assert_allclose([x.u for x in r], [-0.5, -1.0, -1.0])   # -2 N m wanted, bounded
    assert ctl.spins == 3
    assert ctl.step(TOP + [0.0, 4.0, 0.0, 19.0]).u == -0.5   # 0.3 asked, 0.5 a sample from -1
    assert rti.resets == 1 and rti.u_prevs == [-1.0]
    off = regulator(_FakeRti(0.3), "up-up", 0.01, 0.01, None, bounds=(-1, 1, -0.5, 0.5))
    assert off.step(spinning).u == 0.3   # (0, 0): no brake
    # the counters a reset zeroes are kept in totals()
    ctl.reset()
    assert ctl.spins == 0 and ctl.totals()["spins"] == 3
    ctl.step(spinning)
    assert ctl.totals() == {"restarts": 0, "qp_failures": 0, "no_state": 0, "spins": 4,
                            "lmpc_samples": 0, "lost_takeovers": 0, "diverged_guesses": 0}


class _DivergingRti(_FakeRti):
    """A fake RTI whose guess's largest rate after each step is scripted."""

    def __init__(self, u, rates):
        super().__init__(u)
        self.rates, self.asked = list(rates), 0

    def guess_rate_max(self):
        self.asked += 1
        return self.rates.pop(0)


def test_a_guess_past_guess_rate_restarts_the_rti_cold_at_the_next_sample():
    """[nmpc] guess_rate 60 rad/s: a sample whose guess has a rate above 60 keeps its solved
    torque and the RTI starts cold at the next NMPC sample (from the torque applied last);
    one at 60 or below goes on warm; 0 never asks the RTI (nor needs the method)."""
    from pendubot.nmpc.route_controller import regulator
    rti = _DivergingRti(0.3, [10.0, 61.0, 60.0, 5.0])
    ctl = regulator(rti, "up-up", 0.01, 0.01, None, bounds=(-1, 1, -0.5, 0.5), guess_rate=60.0)
    assert ctl.step(TOP).u == 0.3 and rti.resets == 1          # the first sample: cold
    assert ctl.step(TOP).u == 0.3 and rti.resets == 1          # the guess at 61 rad/s ...
    assert ctl.diverged_guesses == 1 and ctl.restarts == 1
    ctl.step(TOP)                                              # ... cold at the next sample
    assert rti.resets == 2 and rti.u_prevs[-1] == 0.3
    ctl.step(TOP)
    assert rti.resets == 2 and ctl.diverged_guesses == 1 and rti.asked == 4   # 60: not above
    assert ctl.totals()["diverged_guesses"] == 1
    off = regulator(_FakeRti(0.3), "up-up", 0.01, 0.01, None, bounds=(-1, 1, -0.5, 0.5))
    assert [off.step(TOP).u for _ in range(3)] == [0.3] * 3 and off.diverged_guesses == 0


def test_the_guess_rate_the_check_reads_is_the_guesss():
    """PythonRti.guess_rate_max after a cold reset is the state's largest rate (every node
    of a cold guess is the state), and after steps the largest |rate| over the plan's nodes."""
    from pendubot.nmpc.problem import equilibrium_reference
    from pendubot.nmpc.route import PythonRti
    ocp = ocp_from_config(load_config(ROUTE_CFG), N=10)
    rti = PythonRti(ocp, equilibrium_reference("up-up"))
    x = TOP + [0.2, -3.0, 0.1, 7.5]
    rti.reset(x, 0.0, equilibrium_reference("up-up"))
    assert rti.guess_rate_max() == 7.5
    rti.step(x, equilibrium_reference("up-up"))
    assert rti.guess_rate_max() == np.abs(rti.rti.Zb[:, [1, 3]]).max() > 0


class _LoggingEst(_FakeEst):
    """A fixed estimate; the torques it is told were applied, as (u, u_prev)."""

    def __init__(self, x):
        super().__init__(0.0)
        self.x, self.applied = np.asarray(x, float), []

    def after_step(self, u, u_prev):
        self.applied.append((u, u_prev))


class _BrakingLmpc:
    """A linear MPC's controller whose angle step is in the given modes in turn (2: brake)."""

    def __init__(self, modes):
        self.modes, self.calls, self.resets = list(modes), 0, 0

    def reset(self):
        self.resets += 1

    def set_history(self, mode, u):
        pass

    def step_angles(self, q):
        self.calls += 1
        mode = self.modes.pop(0)
        return type("R", (), {"u": -5.0 if mode == 2 else 0.2, "mode": mode, "status": 0,
                              "iterations": 3})()

    def step(self, x):
        raise AssertionError("the regulator's linear MPC runs its own angle step")


def test_regulator_flies_the_linear_mpc_until_its_first_brake_then_the_nmpc():
    """[nmpc] swing_up = "lmpc" behind DFKI's interface: the linear MPC's own angle step
    from the start (plan, balancing) until the first sample it brakes, whose torque is not
    applied; the NMPC from that sample, cold from the torque applied last, for good (the
    linear MPC not asked again) until reset(), which gives the start back to the linear MPC.
    The NMPC's estimator is told every torque applied."""
    from pendubot.nmpc.route_controller import regulator
    lm, rti, est = _BrakingLmpc([0] * 5 + [1] * 3 + [2] + [0] * 3), _FakeRti(-0.4), _LoggingEst(TOP)
    ctl = regulator(rti, "up-up", 0.01, 0.01, est, bounds=(-1, 1, -1, 1), lmpc=lm)
    us = [ctl.step_angles(np.zeros(2)).u for _ in range(12)]
    assert us == [0.2] * 8 + [-0.4] * 4            # never the brake's -5 N m
    assert lm.calls == 9                           # 8 flown, the 9th braked, then never again
    assert rti.resets == 1 and rti.u_prevs == [0.2]
    assert [a for a, _ in est.applied] == us
    assert [b for _, b in est.applied] == [0.0] + us[:-1]
    assert ctl.lmpc_samples == 8 and ctl.totals()["lmpc_samples"] == 8
    ctl.reset()
    assert ctl.step_angles(np.zeros(2)).u == 0.2 and lm.calls == 10   # the start is its again
    assert ctl.totals()["lmpc_samples"] == 9


class _WeightedRti(_FakeRti):
    """A fake RTI with the ocp's weights and a log of set_weights calls."""

    def __init__(self, u):
        super().__init__(u)
        self.ocp = type("Ocp", (), {"Q": np.diag([300.0, 1, 300, 1]), "R": 1.0})()
        self.weights = []

    def set_weights(self, Q, R, ref):
        self.weights.append((float(np.asarray(Q)[0, 0]), R))


def test_lost_weights_after_a_flown_linear_mpc_only_until_reset():
    """[nmpc] lost_Q: the NMPC takes the lost weights at its take-over when the linear MPC
    flew first (here 3 samples, then its brake), keeps them through the run, and reset()
    puts the ocp's back; a start the linear MPC braked at once keeps the ocp's."""
    from pendubot.nmpc.route_controller import regulator
    lost = (np.diag([5.0, 1, 5, 1]), 1.0)
    rti = _WeightedRti(-0.4)
    ctl = regulator(rti, "up-up", 0.01, 0.01, _LoggingEst(TOP), bounds=(-1, 1, -1, 1),
                    lmpc=_BrakingLmpc([0, 0, 0, 2] + [2] * 5), lost=lost)
    us = [ctl.step_angles(np.zeros(2)).u for _ in range(6)]
    assert us == [0.2] * 3 + [-0.4] * 3
    assert rti.weights == [(5.0, 1.0)] and rti.resets == 1 and ctl.lost_takeovers == 1
    ctl.reset()
    assert rti.weights == [(5.0, 1.0), (300.0, 1.0)]     # the ocp's again for the next start
    us = [ctl.step_angles(np.zeros(2)).u for _ in range(3)]   # braked at once: no flight
    assert us == [-0.4] * 3 and rti.weights == [(5.0, 1.0), (300.0, 1.0)]
    assert ctl.totals()["lost_takeovers"] == 1
    ctl.reset()
    assert len(rti.weights) == 2                           # nothing to restore


def test_the_regulators_linear_mpc_holds_past_the_legs_dwell():
    """lmpc_until = "brake": only a brake ends the linear MPC's flight, not the end of the
    one leg's dwell (a rig balanced for longer than it stays the linear MPC's)."""
    from pendubot.nmpc.route_controller import RouteController
    lm = _BrakingLmpc([1] * 100)
    ctl = RouteController(_FakeRti(-0.4), RouteSpec(("up-up", "up-up"), dwell=0.05, settle=0.01,
                                                    leg_timeout=1.0),
                          0.01, 0.01, _LoggingEst(TOP), bounds=(-1, 1, -1, 1), lmpc=lm,
                          lmpc_leg=("up-up", "up-up"), lmpc_until="brake")
    us = [ctl.step_angles(np.zeros(2)).u for _ in range(100)]
    assert ctl.done() and us == [0.2] * 100 and lm.calls == 100


def test_lmpc_until_is_checked():
    from pendubot.nmpc.route_controller import RouteController
    with pytest.raises(ConfigError, match="lmpc_until = 'never'"):
        RouteController(_FakeRti(0.0), RouteSpec(("mid", "up-up")), 0.01, 0.01, None,
                        lmpc_until="never")


class _FailingRti(_FakeRti):
    """Its QPs fail with the given statuses in turn (0: solved)."""

    def __init__(self, u, statuses):
        super().__init__(u)
        self.statuses, self.status = list(statuses), 0

    def step(self, x, ref):
        self.status = self.statuses.pop(0) if self.statuses else 0
        self.fails = 0 if self.status in (0, 1) else self.fails + 1
        return self.u


def test_regulator_restarts_at_once_on_a_diverged_guess_the_route_after_five():
    """Non-finite QP data (status 6, the guess diverged): the regulator resets the RTI at the
    next sample; another failure (status 3) waits for RESTART_AFTER in a row, as a route's
    controller does for both."""
    from pendubot.nmpc.route import RESTART_AFTER
    from pendubot.nmpc.route_controller import RouteController, regulator
    for statuses, reg_resets, route_resets in (([6, 0, 0, 0, 0, 0, 0, 0], 2, 1),
                                               ([3, 3, 3, 3, 3, 0, 0, 0], 2, 2)):
        rti = _FailingRti(0.0, statuses)
        ctl = regulator(rti, "up-up", 0.01, 0.01, None, bounds=(-1, 1, -1, 1))
        for _ in range(RESTART_AFTER + 3):
            ctl.step(TOP)
        assert rti.resets == reg_resets, statuses
        rti = _FailingRti(0.0, statuses)
        ctl = RouteController(rti, RouteSpec(("mid", "up-up"), dwell=100.0, leg_timeout=100.0),
                              0.01, 0.01, None, bounds=(-1, 1, -1, 1))
        for _ in range(RESTART_AFTER + 3):
            ctl.step(TOP)
        assert rti.resets == route_resets, statuses


def _judged(truth, u, est, spec):
    """judge() on a hand-made run: the sequencer fed `est` (what the controller saw), the
    trajectory's truth `truth` and torques `u`."""
    from types import SimpleNamespace
    from pendubot.nmpc.route_campaign import RouteRunSpec, judge
    from pendubot.sim.rig import RigTrajectory
    seq = Sequencer(spec, 0.1)
    for k, x in enumerate(est):
        if not seq.observe(k, x):
            break
    n = k + 1   # simulate_rig records the sample at which the route stopped, then ends
    tr = RigTrajectory(t=np.arange(n) * 0.1, x=np.array(truth[:n]), y=np.array(est[:n]),
                       u=np.array(u[:n]), u_applied=np.array(u[:n]), mode=np.zeros(n, int),
                       status=np.zeros(n, int), iterations=np.zeros(n, int), nonfinite=False)
    ocp = SimpleNamespace(u_min=-1.0, u_max=1.0, du_min=-0.5, du_max=0.5)
    ctl = SimpleNamespace(seq=seq, T=0.1)
    return judge(RouteRunSpec(SimpleNamespace(index=7), spec), ctl, tr, ocp)


@pytest.mark.parametrize("case, cls", [("good", "complete"), ("truth_off_end", "off_target"),
                                       ("truth_off_settle", "off_target"),
                                       ("rate_bound", "out_of_bounds"), ("never", "timeout")])
def test_judge_on_the_truth(case, cls):
    """The estimate always says 'at the top' (so the sequencer reaches and ends the leg); the
    class comes from the truth and the torques: a truth 0.06 rad off at the leg's end or in the
    settle window is off target, a torque step of 0.6 N m is out of bounds."""
    spec = RouteSpec(("mid", "up-up"), dwell=0.5, settle=0.3, leg_timeout=2.0)
    n = 12
    est = [TOP.copy() for _ in range(n)]
    truth = [TOP + [0.01, 0.0, 0.0, 0.0] for _ in range(n)]
    u = [0.0] * n
    if case == "truth_off_end":
        truth[5] = TOP + [0.06, 0.0, 0.0, 0.0]      # the leg ends at sample 5 (0 + 0.5 s)
    elif case == "truth_off_settle":
        truth[1] = TOP + [0.0, 0.0, -0.06, 0.0]     # inside the settle window 0..2
    elif case == "rate_bound":
        u[3] = 0.6
    elif case == "never":
        est = [TOP + [0.2, 0, 0, 0] for _ in range(30)]
        truth, u = est, [0.0] * 30
    row = _judged(truth, u, est, spec)
    assert row["class"] == cls
    assert row["success"] == (cls == "complete")
    assert row["failed_leg"] == ("" if cls == "complete" else "up-up")


def test_a_bad_configuration_is_refused_before_the_workers(tmp_path):
    """nmpc.dt not a whole number of mpc.T: a ConfigError from run_route_campaign itself (a
    pool's initializer raising would restart its workers forever)."""
    import tomllib
    from pendubot.nmpc.route_campaign import run_route_campaign
    from pendubot_codegen.config import config_from_dict
    raw = tomllib.loads(ROUTE_CFG.read_text())
    raw["nmpc"]["dt"] = 0.015
    raw["nmpc"]["swing_up"] = "nmpc"
    cfg = config_from_dict(raw)
    with pytest.raises(ConfigError, match="nmpc.dt = 0.015"):
        run_route_campaign(load_scenario(ROUTE_SC), cfg, None, None, workers=2, runs=2,
                           progress=False, controller="python")
    raw["nmpc"]["dt"] = 0.02
    raw["estimator"]["kind"] = "kf"
    raw["estimator"]["disturbance_noise"] = 0.0
    with pytest.raises(ConfigError, match="estimator.kind"):
        run_route_campaign(load_scenario(ROUTE_SC), config_from_dict(raw), None, None, workers=2,
                           runs=2, progress=False, controller="python")

"""The plan ladder (swingup.plan.alternates, issue 18 item 3): plans for more pendulum
friction, tracked after a swing-up that fell short. Against independent truths: a finer
numpy RK4 of eqs. (4)-(5) with each alternate's friction, its own torque and rate
bounds, the pendulum's energy in closed form, the configuration's error messages, and
the C library (C vs Python through a climb)."""
import dataclasses
import math

import numpy as np
import pytest

from pendubot.reference import catch, supervisor
from pendubot.reference.controller import Controller
from pendubot.reference.plan import PlanTracker
from pendubot.sim.simulate import initial_state, simulate
from pendubot_codegen import contract
from pendubot_codegen.config import ConfigError, PlanLadder, config_from_dict
from pendubot_codegen.design import make_design
from pendubot_codegen.model import EQUILIBRIA, thetas

from conftest import replace_section


def _raw_with(alternates):
    import tomllib
    from pendubot_codegen.config import default_config_path
    raw = tomllib.loads(default_config_path().read_text())
    raw["swingup"]["plan"]["alternates"] = alternates
    return raw


@pytest.mark.parametrize("alternates, named", [
    ("1e-2", "swingup.plan.alternates = '1e-2'"),
    ([1e-2], "swingup.plan.alternates[0] = 0.01"),
    ([{"pendulum_friction": 1e-2, "torque": 1.0}], "swingup.plan.alternates[0].rate: missing"),
    ([{"pendulum_friction": 1e-2, "torque": 1.0, "rate": 1.0, "r": 1.0}],
     "swingup.plan.alternates[0].r: unknown key"),
    ([{"pendulum_friction": "x", "torque": 1.0, "rate": 1.0}],
     "swingup.plan.alternates[0].pendulum_friction = 'x'"),
    ([{"pendulum_friction": 2.5e-3, "torque": 1.0, "rate": 1.0}],
     "swingup.plan.alternates[0].pendulum_friction = 0.0025: must differ from "
     "swingup.plan.pendulum_friction"),
    ([{"pendulum_friction": 1e-2, "torque": 1.0, "rate": 1.0},
      {"pendulum_friction": 5e-3, "torque": 1.0, "rate": 1.0}],
     "swingup.plan.alternates[1].pendulum_friction = 0.005: must be > 0.01"),
    ([{"pendulum_friction": -2e3, "torque": 1.0, "rate": 1.0}],
     "swingup.plan.alternates[0].pendulum_friction = -2000.0: must be from -1000"),
    ([{"pendulum_friction": 1e-2, "torque": 1.5, "rate": 1.0}],
     "swingup.plan.alternates[0].torque = 1.5: must be in (0, 1]"),
    ([{"pendulum_friction": 1e-2, "torque": 1.0, "rate": 0.0}],
     "swingup.plan.alternates[0].rate = 0.0: must be in (0, 1]"),
    ([{"pendulum_friction": 1e-2 * (i + 1), "torque": 1.0, "rate": 1.0} for i in range(8)],
     "swingup.plan.alternates = 8: at most 7"),
])
def test_bad_alternates_are_refused_naming_the_value(alternates, named):
    with pytest.raises(ConfigError) as e:
        config_from_dict(_raw_with(alternates))
    assert named in str(e.value)


def test_each_alternate_follows_the_model_within_its_own_bounds(cfg, design):
    """Every sample of every alternate plan is where 40 RK4 steps of the numpy model
    (catch.model_f, not CasADi) with that plan's pendulum friction take the last one;
    it starts hanging, ends at x_ref, and keeps its own fractions of the bounds."""
    m, rungs = cfg.mpc, cfg.swingup.plan.alternates.rungs
    assert len(rungs) >= 1 and len(design.plan_rungs) == 1 + len(rungs)
    assert np.array_equal(design.plan_rungs[0][0], design.plan_x)
    tol = 1e-7      # IPOPT's bounds hold to its bound_relax_factor (1e-8, relative)
    for rung, (X, U, K) in zip(rungs, design.plan_rungs[1:]):
        L = U.shape[0]
        assert X.shape == (L + 1, 4) and K.shape == (L, 4)
        np.testing.assert_allclose(X[0], EQUILIBRIA["down-down"], atol=1e-10)
        np.testing.assert_allclose(X[-1], design.x_ref, atol=1e-10)
        p = dataclasses.replace(cfg.plant, b2=rung.pendulum_friction)
        for k in range(L):
            z = catch.rk4(X[k], float(U[k]), p, m.T, 40)
            assert np.max(np.abs(np.array(z) - X[k + 1])) < 1e-5, k
        assert np.all(np.abs(U) <= rung.torque * m.u_max + tol)
        du = np.diff(np.concatenate([[0.0], U, [0.0]]))
        assert np.all(np.abs(du) <= rung.rate * m.du_max + tol)
        # this rung is a harder swing-up than the main plan's: it uses more of the torque
        assert np.max(np.abs(U)) > cfg.swingup.plan.torque * m.u_max + 0.05


def test_a_design_without_alternates_writes_none(cfg):
    """No ladder in design.json without alternates (a design of before keeps its hash);
    with them, the plans' lengths and the keys as the TOML has them."""
    plain = replace_section(cfg, "swingup.plan", alternates=PlanLadder(), climb_margin=0.0)
    d = make_design(plain)
    out = contract.design_dict(d)
    assert d.ladder_len.size == 0 and len(d.plan_rungs) == 1
    assert not set(contract.LADDER_FIELDS) & set(out)
    assert "alternates" not in out["config"]["swingup"]["plan"]
    assert "climb_margin" not in out["config"]["swingup"]["plan"]
    from pendubot_codegen.export import ladder_scalars
    assert ladder_scalars(d) == []                # no PDB_PLAN_CLIMB_MARGIN: the C's 0
    full = contract.design_dict(make_design(cfg))
    assert full["config"]["swingup"]["plan"]["alternates"] == [
        dataclasses.asdict(r) for r in cfg.swingup.plan.alternates.rungs]
    assert full["ladder_len"] == [len(u) for _, u, _ in make_design(cfg).plan_rungs[1:]]


def _pendulum_energy(x, p):
    """The pendulum's energy about the elbow, zero upright (swingup.energy = "physical"),
    written out: theta2 = I2 + m2 lc2^2."""
    th2 = p.I2 + p.m2 * p.lc2 ** 2
    return 0.5 * th2 * (x[1] + x[3]) ** 2 + p.m2 * p.lc2 * p.g * (math.sin(x[0] + x[2]) - 1.0)


def test_the_ladder_climbs_when_short_and_steps_back_when_over(cfg, design):
    """Leaving the plan (state beyond `abort`) with the pendulum's energy below the
    upright's: the rung above, past the top the main plan's; above it: the rung below,
    at the bottom it stays. A reset returns to the main plan's rung."""
    assert cfg.swingup.energy == "physical"
    assert math.isclose(thetas(cfg.plant)[1], cfg.plant.I2 + cfg.plant.m2 * cfg.plant.lc2 ** 2)
    n, start = len(design.plan_rungs), design.plan_start
    assert n >= 2 and start == 0      # the default's alternates are all above its main plan
    t = PlanTracker()
    t.forget(design)
    assert t.rung == start
    # both angles beyond abort, the pendulum itself still hanging (q1 + q2 as at rest)
    off = cfg.swingup.plan.abort + 0.2
    low = EQUILIBRIA["down-down"] + np.array([off, 0.0, -off, 0.0])
    high = design.x_ref + np.array([0.0, 0.0, 0.0, 8.0])             # upright and spinning
    assert _pendulum_energy(low, cfg.plant) < 0 < _pendulum_energy(high, cfg.plant)
    seen = []
    for _ in range(n + 1):
        t.k = 5                                   # on the plan, near its start
        assert t.torque(low, 0.0, design) is None and t.k == -1
        seen.append(t.rung)
    assert seen == [r % n for r in range(1, n + 2)]     # start = 0: up, past the top to it
    t.rung = n - 1
    down = []
    for _ in range(n + 1):
        t.k = 5
        assert t.torque(high, 0.0, design) is None
        down.append(t.rung)
    assert down == list(range(n - 2, -1, -1)) + [0, 0]
    # the end of a plan without a catch, short: a climb too
    t.k = design.plan_length
    assert t.torque(low, 0.0, design) is None and t.rung == 1
    t.reset()
    assert t.rung == 1
    t.forget(design)
    assert t.rung == start


def test_the_climb_margin_counts_a_pass_near_the_upright_as_short(cfg, design):
    """Leaving the plan at the upright with the pendulum's energy above the upright's by
    half the margin: short (climb); by twice the margin: over (step down). Energies in
    closed form: at q1 + q2 = pi/2 only the kinetic term, theta2 w^2 / 2, is left."""
    margin = cfg.swingup.plan.climb_margin
    assert margin > 0 and design.plan_start == 0 and len(design.plan_rungs) >= 2
    th2 = cfg.plant.I2 + cfg.plant.m2 * cfg.plant.lc2 ** 2
    for excess, rung in ((0.5 * margin, 1), (2.0 * margin, 0)):
        w = math.sqrt(2.0 * excess / th2)
        x = design.x_ref + np.array([0.0, 0.0, 0.0, w])
        assert math.isclose(_pendulum_energy(x, cfg.plant), excess, rel_tol=1e-12)
        t = PlanTracker()
        t.forget(design)
        t.rung = 1
        t.k = 5                                   # near the plan's start: far off it
        assert t.torque(x, 0.0, design) is None and t.k == -1
        assert t.rung == (2 if excess < margin else 0), excess
    # with no margin the same half-margin pass steps down
    plain = dataclasses.replace(design, config=replace_section(cfg, "swingup.plan", climb_margin=0.0))
    t = PlanTracker()
    t.rung, t.k = 1, 5
    x = design.x_ref + np.array([0.0, 0.0, 0.0, math.sqrt(margin / th2)])
    assert t.torque(x, 0.0, plain) is None and t.rung == 0


def test_a_negative_climb_margin_is_refused_naming_it(cfg):
    from pendubot_codegen.config import _validate
    with pytest.raises(ConfigError, match=r"swingup.plan.climb_margin = -0.1: out of range"):
        _validate(replace_section(cfg, "swingup.plan", climb_margin=-0.1))


def test_alternates_below_the_main_plan_put_it_in_its_place(cfg):
    """Alternates with less friction than the main plan's: the ladder in ascending order
    of friction, the main plan at plan_start, where a reset of C and Python starts."""
    from pendubot_codegen.config import PlanRung
    low = replace_section(cfg, "swingup.plan", alternates=PlanLadder((
        PlanRung(-1e-3, 0.7, 0.5), PlanRung(1e-2, 1.0, 1.0))))
    d = make_design(low)
    assert d.plan_start == 1 and len(d.plan_rungs) == 3
    assert np.array_equal(d.plan_rungs[1][1], d.plan_u)
    # each rung's plan is the one for its friction: the pendulum's friction torque
    # b2 dq2 it was planned against shows in how much torque it needs (more, more)
    peak = [float(np.sum(np.abs(u))) for _, u, _ in d.plan_rungs]
    assert peak[0] < peak[1] < peak[2]
    t = PlanTracker()
    t.forget(d)
    assert t.rung == 1
    assert Controller(d).plan.rung == 1


def _c_and_python_rungs(c, design, lib, h, plant, seconds: float = 8.0):
    """The closed loop of the Python reference and of the C library from the default
    touch on `plant`: each (trajectory, the rung after every step)."""
    from pendubot.cside.cbinding import CController
    runs = {}
    for name, ctl in (("python", Controller(design)), ("c", CController(lib, h))):
        rungs = []
        step = ctl.step

        def logged(x, step=step, ctl=ctl, rungs=rungs, name=name):
            r = step(x)
            rungs.append(ctl.plan.rung if name == "python" else ctl.plan_rung)
            return r
        ctl.step = logged
        runs[name] = (simulate(c, ctl, initial_state(c), seconds, plant=plant), np.array(rungs))
    return runs["python"], runs["c"]


def test_a_pendulum_with_more_friction_is_caught_on_the_next_rung(cfg, design, lib_default):
    """On a pendulum with 8e-3 N m s (the main plan assumes 2.5e-3): the main plan falls
    short, the ladder climbs, and the alternate's swing-up is caught and held. C and
    Python alike: the same trajectory (1e-9), the same rung at every step."""
    lib, h = lib_default
    heavy = dataclasses.replace(cfg.plant, b2=8e-3)
    (tp, rp), (tc, rc) = _c_and_python_rungs(cfg, design, lib, h, heavy)
    assert np.max(np.abs(tc.x - tp.x)) <= 1e-9
    assert np.array_equal(rc, rp)
    first = int(np.argmax(rp == 1))
    assert rp[0] == 0 and first > 0, "the main plan was caught: not the case this test is for"
    assert not np.any(tp.mode[:first] == supervisor.BALANCING)
    assert np.all(tp.mode[-100:] == supervisor.BALANCING)
    caught = int(np.argmax(tp.mode == supervisor.BALANCING))
    assert rp[caught] == 1, "caught on another rung than the next one"


@pytest.fixture(scope="module")
def lib_default(tmp_path_factory):
    """The committed generated/ (the default design, with its alternate), built."""
    import json
    from pathlib import Path
    from pendubot.cside.build import build
    gen = Path(__file__).resolve().parents[1] / "generated"
    return (build(gen, tmp_path_factory.mktemp("build-ladder")),
            json.loads((gen / "design.json").read_text())["hash"])


def test_an_alternate_without_a_plan_is_a_one_line_error_naming_it(cfg):
    """An alternate with too little torque for any swing-up within duration_max: the
    design stage's error names that alternate and its keys, not the main plan's."""
    from pendubot_codegen.config import PlanRung
    from pendubot_codegen.design import DesignError
    weak = replace_section(cfg, "swingup.plan",
                           alternates=PlanLadder((PlanRung(1e-2, 0.05, 1.0),)))
    with pytest.raises(DesignError) as e:
        make_design(weak)
    msg = str(e.value)
    assert "swing-up plan (alternates)" in msg and "swingup.plan.alternates[0]" in msg
    assert "torque = 0.05" in msg and "\n" not in msg


def test_alternates_need_a_pendulum_that_stands_up(cfg):
    """alternates where the pendulum hangs at x* (up-down: the energy the ladder compares
    with is the lowest there is, so it could never climb): refused, naming the key. With
    the plan off they go unused, as the plan's other keys."""
    from pendubot_codegen.config import _validate
    down = replace_section(cfg, "task", equilibrium="up-down")
    n = len(cfg.swingup.plan.alternates.rungs)
    assert n >= 1
    with pytest.raises(ConfigError, match=rf"swingup.plan.alternates = {n}: not for "
                                          r"task.equilibrium = 'up-down'"):
        _validate(down)
    off = replace_section(cfg, "swingup.plan", enabled=False)   # (mid: up-down needs a plan)
    _validate(off)
    assert make_design(off).plan_rungs == []


@pytest.fixture(scope="module")
def both_sides(cfg, tmp_path_factory):
    """A ladder with an alternate below the main plan and one above, generated and built."""
    from conftest import built_library
    from pendubot_codegen.config import PlanRung
    c = replace_section(cfg, "swingup.plan", alternates=PlanLadder((
        PlanRung(-2e-3, 0.7, 0.5), PlanRung(1e-2, 1.0, 1.0))))
    return (c,) + built_library(c, tmp_path_factory, "ladder-both")


def test_c_matches_python_up_and_down_a_ladder_around_its_main_plan(both_sides):
    """Main plan in the middle (rung 1): C starts there after a reset as Python does, and
    on a pendulum with more friction (it climbs) and one that gains energy at its joint
    (it steps down) C and Python take the same rungs at every step, the same trajectory."""
    c, d, lib, h = both_sides
    assert d.plan_start == 1
    for b2, way in ((8e-3, 1), (-8e-3, -1)):     # more friction climbs, less descends
        (tp, rp), (tc, rc) = _c_and_python_rungs(c, d, lib, h, dataclasses.replace(c.plant, b2=b2))
        assert np.max(np.abs(tc.x - tp.x)) <= 1e-9, b2
        assert np.array_equal(rc, rp), b2
        assert rp[0] == 1
        moves = [int(v) for v in np.diff(rp) if v]
        assert moves and moves[0] == way, (b2, moves)

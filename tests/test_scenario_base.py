"""[truth.base]: a campaign's truth centred on given parameters instead of the design's
(issue 12, the mismatched-rig recipe). Its checks, and what it does to the draws."""
import dataclasses
import math

import pytest

from pendubot.sim.rig import draw_run
from pendubot.sim.scenario import SPREAD_PARAMS, scenario_from_dict
from pendubot_codegen.config import ConfigError
from pendubot_codegen.model import TRUTH_PARAMS

TOUCH = {"campaign": {"runs": 10, "seed": 5}}


def _p(spec):
    return dict(zip(TRUTH_PARAMS, spec.p))


def test_without_spread_every_run_is_the_base_plant(cfg):
    base = {"m1": 0.3, "l1": 0.21, "lc1": 0.09, "I1": 0.002, "b1": 0.07, "m2": 0.2, "l2": 0.3,
            "lc2": 0.14, "I2": 0.0012, "b2": 2e-5}
    sc = scenario_from_dict({**TOUCH, "truth": {"base": base}})
    for i in range(3):
        p = _p(draw_run(sc, cfg, i))
        assert {k: p[k] for k in SPREAD_PARAMS} == base
        assert p["g"] == cfg.plant.g and p["coulomb1"] == 0.0


def test_a_spread_acts_about_the_base_with_the_same_draws(cfg):
    """The stream is the same with or without a base: each run's factor is the same."""
    raw = {**TOUCH, "truth": {"spread": 0.2, "spreads": {"b1": 0.2, "b2": 0.2}}}
    plain = scenario_from_dict(raw)
    based = scenario_from_dict({**raw, "truth": {**raw["truth"], "base": {"m2": 0.25, "b1": 0.1}}})
    for i in range(5):
        a, b, sa, sb = _p(draw_run(plain, cfg, i)), _p(draw_run(based, cfg, i)), draw_run(plain, cfg, i), draw_run(based, cfg, i)
        assert b["m2"] == pytest.approx(a["m2"] / cfg.plant.m2 * 0.25, rel=1e-15)
        assert b["b1"] == pytest.approx(a["b1"] / cfg.plant.b1 * 0.1, rel=1e-15)
        for k in SPREAD_PARAMS:
            if k not in ("m2", "b1"):
                assert a[k] == b[k]
        assert dataclasses.replace(sa, p=sb.p) == sb      # nothing else moves


def test_no_base_draws_as_before(cfg):
    """A base naming the design's own values draws the same rigs as no base."""
    raw = {**TOUCH, "truth": {"spread": 0.1}}
    own = {k: getattr(cfg.plant, k) for k in SPREAD_PARAMS}
    a = scenario_from_dict(raw)
    b = scenario_from_dict({**raw, "truth": {**raw["truth"], "base": own}})
    assert all(draw_run(a, cfg, i) == draw_run(b, cfg, i) for i in range(5))


@pytest.mark.parametrize("base, message", [
    ({"m3": 1.0}, "truth.base.m3: unknown key"),
    ({"m1": -0.2}, "truth.base.m1 = -0.2: must be finite, > 0"),
    ({"b2": -1e-3}, "truth.base.b2 = -0.001: must be finite, >= 0"),
    ({"I2": math.inf}, "truth.base.I2 = inf: must be finite"),
    ({"m1": "heavy"}, "truth.base.m1 = 'heavy'"),
    ({"lc1": 0.3, "l1": 0.2}, "truth.base.lc1 = 0.3: must not exceed truth.base.l1 = 0.2"),
])
def test_bad_bases_are_named(base, message):
    with pytest.raises(ConfigError, match=None) as e:
        scenario_from_dict({**TOUCH, "truth": {"base": base}})
    assert message in str(e.value), str(e.value)

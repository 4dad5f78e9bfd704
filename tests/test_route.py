"""Routes between the equilibria with the NMPC (python/pendubot/nmpc/route.py; issue 20
item 3): the route's parsing and checks, the whole-turn choice of the reference, and a leg
on the nominal plant judged from its own trajectory (the tolerances, the bounds)."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from pendubot.cli import main
from pendubot.nmpc.problem import ocp_from_config
from pendubot.nmpc.route import RouteSpec, nearest_turn, parse_route, route_metrics, run_route
from pendubot_codegen.config import ConfigError, load_config
from pendubot_codegen.task import EQUILIBRIA

ROOT = Path(__file__).resolve().parents[1]
ROUTE_CFG = ROOT / "configs" / "route.toml"


@pytest.mark.parametrize("text, msg", [("mid,top", "'top' is not an equilibrium"),
                                       ("mid", "needs a start"), ("mid,mid,up-up", "twice in a row")])
def test_parse_route_refuses(text, msg):
    with pytest.raises(ConfigError, match=msg):
        parse_route(text)


def test_parse_route():
    assert parse_route("down-down, mid,up-up") == ("down-down", "mid", "up-up")


def test_nearest_turn_keeps_the_turns_made():
    x = np.array([EQUILIBRIA["up-up"][0] + 2 * math.pi + 0.1, 0.0, -2 * math.pi - 0.2, 0.0])
    r = nearest_turn(x, EQUILIBRIA["up-up"])
    np.testing.assert_allclose(r, [EQUILIBRIA["up-up"][0] + 2 * math.pi, 0.0, -2 * math.pi, 0.0])
    np.testing.assert_allclose(nearest_turn(EQUILIBRIA["mid"], EQUILIBRIA["mid"]), EQUILIBRIA["mid"])


def test_spec_errors_name_the_value():
    ocp = ocp_from_config(load_config(ROUTE_CFG))
    with pytest.raises(ConfigError, match="dwell = -1"):
        run_route(ocp, RouteSpec(("mid", "up-up"), dwell=-1.0))


def test_a_leg_mid_to_top_within_the_bounds():
    """From mid (touched) to the top: reached, judged again here from the trajectory."""
    cfg = load_config(ROUTE_CFG)
    ocp = ocp_from_config(cfg)
    x0 = np.array(EQUILIBRIA["mid"]) + [0.0, 0.0, 0.02, 0.0]
    spec = RouteSpec(("mid", "up-up"), dwell=0.5)
    run = run_route(ocp, spec, x0=x0)
    assert run.complete and len(run.legs) == 1
    leg = run.legs[0]
    assert leg.reached and leg.within_bounds and leg.max_abs_u <= 1.0 + 1e-12
    assert np.all(np.abs(np.diff(np.concatenate([[0.0], run.u]))) <= 0.5 + 1e-9)
    # the samples from the reached time on are within the tolerances of the reference
    k = int(round(leg.t_reached / run.dt)) + 1
    e = run.x[k:] - np.array(EQUILIBRIA["up-up"])
    e[:, [0, 2]] = (e[:, [0, 2]] + math.pi) % (2 * math.pi) - math.pi
    assert np.all(np.abs(e[:, [0, 2]]) < spec.tol_angle) and np.all(np.abs(e[:, [1, 3]]) < spec.tol_rate)
    assert 0.5 < leg.t_reached < 5.0   # acados reaches it in about 2.7 s on this problem
    m = route_metrics(run)
    assert m["complete"] and m["legs"][0]["time_to_reach_s"] == pytest.approx(leg.t_reached)


def test_a_leg_not_reached_is_reported():
    """With a 0.1 s leg timeout nothing is reached: the route stops, incomplete."""
    ocp = ocp_from_config(load_config(ROUTE_CFG))
    run = run_route(ocp, RouteSpec(("mid", "up-up", "mid"), leg_timeout=0.1),
                    x0=np.array(EQUILIBRIA["mid"]) + [0, 0, 0.02, 0])
    assert not run.complete and len(run.legs) == 1 and not run.legs[0].reached


def test_simulate_route_command(tmp_path, capsys):
    rc = main(["simulate", "--config", str(ROUTE_CFG), "--route", "mid,up-up", "--dwell", "0.3",
               "--out", str(tmp_path)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "-> up-up" in out and "route complete" in out
    m = json.loads((tmp_path / "route.json").read_text())
    assert m["route"] == ["mid", "up-up"] and m["legs"][0]["reached"]
    assert (tmp_path / "route.png").stat().st_size > 10_000 and (tmp_path / "route.csv").is_file()
    assert main(["simulate", "--config", str(ROUTE_CFG), "--route", "mid,top"]) == 2
    assert main(["simulate", "--dwell", "1"]) == 2

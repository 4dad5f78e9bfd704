"""The mismatched-rig recipe's pieces connect (issue 12, item 3; the full recipe with
1000-run campaigns is benchmarks/recipe_mismatch.py): the true plant drawn from
mismatch20.toml, a short experiment on pendubot_target's sim driver on that plant,
identify recovers it, the identified configuration designs and generates, and its
controller runs on the truth-centred scenario through pdb_campaign. Seeded, short."""
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from pendubot.cli import main
from pendubot.ident.command import run_identify
from pendubot.ident.estimator import Options
from pendubot.ident.mapping import identifiable
from pendubot.ident.recipe import mismatched_plant, plant_config, truth_scenario
from pendubot.sim.rig import draw_run
from pendubot.sim.scenario import SPREAD_PARAMS, load_scenario
from pendubot_codegen.config import ConfigError, load_config
from pendubot_codegen.design import make_design

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from recipe_mismatch import DRAW, MISMATCH, NOMINAL  # noqa: E402


def test_the_recipe_pieces_connect(cfg, tmp_path, capsys):
    plant = mismatched_plant(cfg, MISMATCH, DRAW)
    factors = [plant[k] / getattr(cfg.plant, k) for k in SPREAD_PARAMS]
    assert all(0.8 <= f <= 1.2 for f in factors) and max(abs(f - 1) for f in factors) > 0.1
    truth = tmp_path / "truth.toml"
    truth.write_text(truth_scenario(NOMINAL.read_text(), plant))
    sc = load_scenario(truth)
    assert dict(zip(SPREAD_PARAMS, draw_run(sc, cfg, 7).p)) == plant     # every run: that plant

    # the experiment on the target, the sim driver on the true plant, 8000 counts/rev
    exc, exp = tmp_path / "exc", tmp_path / "exp"
    assert main(["excite", "--emit-c", str(exc), "--duration", "10"]) == 0
    assert main(["target", "run", "--excite", str(exc), "--scenario", str(truth), "--out", str(exp),
                 "--target-arg=--counts-per-rev", "--target-arg=8000"]) == 0
    text = capsys.readouterr().out
    assert "law check   excitation.Player on the logged angles: max |u_C - u_Py| 0.0e+00" in text
    want = identifiable(dataclasses.replace(cfg.plant, **plant))
    got = json.loads((exp / "experiment.json").read_text())["identifiable"]
    assert all(got[k] == pytest.approx(want[k], rel=1e-12) for k in ("theta1", "theta5", "b1"))

    # identify recovers the mismatched plant: what the design uses within 1 %
    rc, lines, res = run_identify(cfg, [exp / "experiment.csv"], Options(), tmp_path / "id", None, got)
    assert rc == 0, lines
    for n in ("theta1", "theta2", "theta3", "theta4", "theta5", "b1"):
        assert res.estimate[n] == pytest.approx(want[n], rel=0.01), (n, res.estimate[n], want[n])
        assert abs(res.estimate[n] - want[n]) <= 3 * res.se[n] + 1e-3 * abs(want[n]), n
    assert abs(res.estimate["offset"]) < 2e-3             # there is none

    # the identified configuration designs, generates, and runs on the truth's scenario
    cfg_id = load_config(tmp_path / "id" / "identified.toml")
    assert np.all(np.abs(np.linalg.eigvals(make_design(cfg_id).Phi)) < 1)
    gen = tmp_path / "gen"
    assert main(["generate", "--config", str(tmp_path / "id" / "identified.toml"), "--out", str(gen)]) == 0
    out = tmp_path / "camp"
    assert main(["campaign", "--config", str(tmp_path / "id" / "identified.toml"), "--generated", str(gen),
                 "--scenario", str(truth), "--runs", "8", "--workers", "1", "--out", str(out),
                 "--no-progress", "--worst", "0"]) in (0, 1)
    s = json.loads((out / "summary.json").read_text())
    assert s["runs"] == 8 and s["success_rate"] >= 7 / 8, s["classes"]


def test_the_recipe_texts_are_checked(cfg, tmp_path):
    plant = mismatched_plant(cfg, MISMATCH, DRAW)
    once = truth_scenario(NOMINAL.read_text(), plant)
    with pytest.raises(ConfigError, match="already has a \\[truth.base\\]"):
        truth_scenario(once, plant)
    (tmp_path / "true.toml").write_text(plant_config((ROOT / "configs" / "paper.toml").read_text(), plant))
    c = load_config(tmp_path / "true.toml")
    assert {k: getattr(c.plant, k) for k in SPREAD_PARAMS} == plant and c.mpc == cfg.mpc
    with pytest.raises(ConfigError, match="no m9 line"):
        plant_config((ROOT / "configs" / "paper.toml").read_text(), {**plant, "m9": 1.0})

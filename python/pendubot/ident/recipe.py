"""The mismatched-rig recipe's pieces (benchmarks/recipe_mismatch.py runs them in order).

    mismatched_plant(cfg, scenario, index)   the true plant: run `index` of a spread scenario
                                             (configs/campaigns/mismatch20.toml: +-20 %)
    truth_scenario(text, plant)              a scenario file centred on that plant ([truth.base])
    plant_config(text, plant)                a configuration file with that plant (the oracle)

Pure text in, text out (each checked by loading it); the files are written by the caller.
"""
from __future__ import annotations

import re
import sys

from pendubot_codegen.config import ConfigError, config_from_dict
from pendubot_codegen.config_text import set_keys

from pendubot.sim.scenario import SPREAD_PARAMS, scenario_from_dict

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def mismatched_plant(cfg, scenario_path, index: int) -> dict:
    """The ten physical parameters of run `index` of the scenario (its drawn truth plant)."""
    from pendubot.sim.rig import draw_run
    from pendubot.sim.scenario import load_scenario
    from pendubot_codegen.model import TRUTH_PARAMS
    p = dict(zip(TRUTH_PARAMS, draw_run(load_scenario(scenario_path), cfg, index).p))
    return {k: float(p[k]) for k in SPREAD_PARAMS}


def truth_scenario(text: str, plant: dict, note: str = "") -> str:
    """The scenario `text` with its truth centred on `plant` (a [truth.base] table)."""
    if re.search(r"(?m)^\s*\[truth\.base\]", text):
        raise ConfigError("the scenario already has a [truth.base] table")
    lines = ["", f"# {note}" if note else "# the truth centred on another plant than the design's",
             "[truth.base]"] + [f"{k} = {float(plant[k])!r}" for k in SPREAD_PARAMS]
    new = text.rstrip("\n") + "\n" + "\n".join(lines) + "\n"
    scenario_from_dict(tomllib.loads(new))     # checked: it loads
    return new


def plant_config(text: str, plant: dict, note: str = "the true plant") -> str:
    """The configuration `text` with the [plant] values of `plant` (comments kept)."""
    new = set_keys(text, "plant", {k: float(v) for k, v in plant.items()}, note)
    config_from_dict(tomllib.loads(new), source="<recipe>")
    return new

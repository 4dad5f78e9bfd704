"""Configuration variants run on campaign scenarios: the shared part of the benchmarks that
put controllers side by side (controller_candidates.py, recovery_tuning.py)."""
from __future__ import annotations

import json
from pathlib import Path

from pendubot.cli import main
from pendubot_codegen.config import default_config_path
from pendubot_codegen.config_text import set_keys


def variant(out: Path, name: str, sections: dict[str, dict]) -> Path:
    """The default configuration with some keys set, written to out/<name>.toml."""
    text = default_config_path().read_text()
    for section, keys in sections.items():
        text = set_keys(text, section, keys)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.toml").write_text(text)
    return out / f"{name}.toml"


def campaign_summaries(name: str, cfg: Path, scenarios, runs: int, base: Path) -> dict[str, dict]:
    """Generate, build and run configuration `cfg` on each scenario (runs each) under
    base/name/; the summary.json of each, by scenario name. A tool error raises."""
    gen = base / name / "generated"
    if main(["generate", "--config", str(cfg), "--out", str(gen)]) != 0:
        raise SystemExit(f"{name}: generate failed")
    out = {}
    for sc in scenarios:
        sname = Path(sc).stem
        rc = main(["campaign", "--config", str(cfg), "--generated", str(gen), "--scenario", sc,
                   "--runs", str(runs), "--out", str(base / name / sname), "--no-progress",
                   "--worst", "1"])
        if rc not in (0, 1):
            raise SystemExit(f"{name}: campaign {sname} failed ({rc})")
        out[sname] = json.loads((base / name / sname / "summary.json").read_text())
    return out


def rate_cell(s: dict) -> str:
    """A summary's success rate and its 95 % interval, as the tables print it."""
    lo, hi = s["success_rate_95"]
    return f"{100 * s['success_rate']:.1f} % ({100 * lo:.1f}-{100 * hi:.1f})"

"""The recovery's settings side by side ([recovery], docs/controller.md), on campaigns.

    python benchmarks/recovery_tuning.py [--runs 1000] [--scenario configs/campaigns/*.toml ...]

Variants of the default configuration, each generated, built and run on every scenario:
  off            recovery.enabled = false: the energy law alone after a fall (the default before)
  default        configs/paper.toml
  energy_3       the energy law's time raised to 3 s (1.5 s in the default)
  energy_6       and to 6 s
  spin_0.15      the brake at a spin of 0.15 J above the law's aim (0.3 J in the default)
  spin_0.6       and at 0.6 J
  brake_stiff    the brake's arm PD 1.0 / 0.2 (0.2 / 0.05 in the default)
Prints one markdown table: success rate, median time to the first catch (anywhere) and
median kick recovery (kicks_hard) per scenario and variant. Folders: out/recovery/<name>/.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

from variants import campaign_summaries, rate_cell, variant   # benchmarks/

SCENARIOS = ("anywhere", "anywhere_rig", "kicks_hard", "rig")
VARIANTS = {
    "off": {"enabled": False},
    "default": {},
    "energy_3": {"energy_time": 3.0},
    "energy_6": {"energy_time": 6.0},
    "spin_0.15": {"brake_energy": 0.15},
    "spin_0.6": {"brake_energy": 0.6},
    "brake_stiff": {"brake_kp": 1.0, "brake_kd": 0.2},
}


def _median(stats: dict, key: str) -> str:
    v = (stats.get(key) or {}).get("median")
    return f"{v:.2f}" if v is not None and math.isfinite(v) else "-"


def main_() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--scenario", nargs="+",
                    default=[f"configs/campaigns/{s}.toml" for s in SCENARIOS])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--out", default="out/recovery")
    a = ap.parse_args()
    base = Path(a.out)
    cells: dict[str, dict[str, str]] = {}
    for name in a.variants:
        cfg = variant(base / name, name, {"recovery": VARIANTS[name]} if VARIANTS[name] else {})
        for sname, s in campaign_summaries(name, cfg, a.scenario, a.runs, base).items():
            timing = (_median(s, "kick_recovery_s") if "kick" in sname
                      else _median(s, "switch_time_s"))
            cells.setdefault(sname, {})[name] = f"{rate_cell(s)}, {timing} s"
    print(f"\n| scenario ({a.runs} runs each): success (95 % interval), median first catch "
          "or kick recovery | " + " | ".join(a.variants) + " |")
    print("|---|" + "---|" * len(a.variants))
    for sname, by in cells.items():
        print(f"| `{sname}` | " + " | ".join(by[n] for n in a.variants) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main_())

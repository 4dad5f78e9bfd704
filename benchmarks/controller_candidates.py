"""The controller candidates of issue 11 side by side, on the campaign library.

    python benchmarks/controller_candidates.py [--runs 1000] [--scenario configs/campaigns/*.toml ...]

Candidates (each generated, built and run on every scenario, >= 1000 runs):
  paper        configs/paper_original.toml: the paper's weights and energy law (eqs. 9-11)
  regulated    configs/energy_regulated.toml: the paper's weights, the regulated energy
               law with its learnt surplus and the predictive catch check
  plan         the default's robust weights and planned swing-up, without the
               compensation and the EKF's disturbance state
  observer     plan + the disturbance observer (0.05 s) + the EKF's disturbance state,
               without the Coulomb estimate: the default before it
  default      configs/paper.toml: observer (0.1 s) + the Coulomb estimate and its
               feedforward on the balancing law's direction
Prints one markdown table (success rate per scenario and candidate, the rows of
docs/controller.md); each candidate's folders go under out/candidates/<name>/.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from pendubot_codegen.config import default_config_path
from variants import campaign_summaries, rate_cell, variant   # benchmarks/

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = ("nominal", "mismatch10", "mismatch20", "encoder", "friction", "delay", "delay2",
             "kicks", "rig")


def candidates(base: Path) -> list[tuple[str, Path]]:
    return [("paper", REPO / "configs" / "paper_original.toml"),
            ("regulated", REPO / "configs" / "energy_regulated.toml"),
            ("plan", variant(base / "plan", "plan", {
                "compensation": {"observer_tau": 0.0, "coulomb_gain": 0.0},
                "estimator": {"disturbance_noise": 0.0, "process_noise": [1e-6, 3e-2, 1e-6, 3e-2]}})),
            ("observer", variant(base / "observer", "observer", {
                "compensation": {"observer_tau": 0.05, "coulomb_gain": 0.0}})),
            ("default", default_config_path())]


def main_() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--scenario", nargs="+",
                    default=[f"configs/campaigns/{s}.toml" for s in SCENARIOS])
    ap.add_argument("--out", default="out/candidates")
    a = ap.parse_args()
    base = Path(a.out)
    rates: dict[str, dict[str, dict]] = {}
    for name, cfg in candidates(base):
        for sname, s in campaign_summaries(name, cfg, a.scenario, a.runs, base).items():
            rates.setdefault(sname, {})[name] = s
    names = [n for n, _ in candidates(base)]
    print(f"\n| scenario ({a.runs} runs each) | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for sname, by in rates.items():
        cells = [rate_cell(by[n]) for n in names]
        print(f"| `{sname}` | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main_())

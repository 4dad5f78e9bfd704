"""Campaign throughput: the rig scenario with 1 and with 2 local Dask workers.

    python benchmarks/campaign_throughput.py [--runs 10000] [--scenario configs/campaigns/rig.toml]

Prints a table (wall time, runs per second, the ratio of 2 workers to 1) and
checks that both give identical result files. A benchmark, not a test: the
figures depend on the machine and on what else it is doing.
"""
from __future__ import annotations

import argparse
import json
import platform
import os
import tempfile
from pathlib import Path

from pendubot.cli import main


def run(scenario: str, runs: int, workers: int, out: Path) -> dict:
    rc = main(["campaign", "--scenario", scenario, "--runs", str(runs), "--workers", str(workers),
               "--out", str(out), "--worst", "0", "--no-progress"])
    if rc not in (0, 1):
        raise SystemExit(rc)
    return json.loads((out / "timing.json").read_text())


def main_() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=10000)
    ap.add_argument("--scenario", default="configs/campaigns/rig.toml")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        res = {w: run(a.scenario, a.runs, w, Path(tmp) / f"w{w}") for w in (2, 1)}
        same = all((Path(tmp) / "w1" / f).read_bytes() == (Path(tmp) / "w2" / f).read_bytes()
                   for f in ("runs.parquet", "summary.json"))
    dur = 15.0
    print(f"\ncampaign throughput: {a.scenario}, {a.runs} runs of {dur:g} s, "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    print("| workers | wall s | runs/s | simulated s per wall s |")
    print("|---|---|---|---|")
    for w in (1, 2):
        t = res[w]
        print(f"| {w} | {t['wall_s']:.1f} | {t['runs_per_s']:.1f} | {t['runs_per_s'] * dur:.0f} |")
    print(f"ratio 2 workers / 1: {res[2]['runs_per_s'] / res[1]['runs_per_s']:.2f}; "
          f"result files identical: {'yes' if same else 'NO'}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main_())

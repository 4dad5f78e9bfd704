"""The angle step's estimators side by side, on campaigns: the default configuration
with [estimator] kind = difference, kf and ekf (without and with its torque-disturbance
state, the default), and the default told of a one-sample delay (nothing else
changed; difference and kf have no disturbance state), each generated, built and run
on the encoder scenarios.

    python benchmarks/estimator_campaign.py [--runs 1000] [--scenario configs/campaigns/encoder.toml ...]

Prints one markdown table (the rows of docs/estimator.md). Each variant's folders go
under out/estimators/<kind>/.
"""
from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

from pendubot.cli import main
from pendubot_codegen.config import default_config_path
from pendubot_codegen.config_text import set_keys


#: (name, [estimator] kind, delay, disturbance state): the variants compared
VARIANTS = (("difference", "difference", 0, False), ("kf", "kf", 0, False),
            ("ekf, no disturbance state", "ekf", 0, False), ("ekf (default)", "ekf", 0, True),
            ("ekf, delay 1", "ekf", 1, True))


def variant_config(name: str, kind: str, delay: int, disturbance: bool, out: Path) -> Path:
    values = {"kind": kind, "delay": delay}
    if not disturbance:
        values["disturbance_noise"] = 0.0
    text = set_keys(default_config_path().read_text(), "estimator", values)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "paper.toml"
    path.write_text(text)
    return path


def main_() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--scenario", nargs="+",
                    default=["configs/campaigns/encoder.toml", "configs/campaigns/rig.toml"])
    a = ap.parse_args()
    rows = []
    for kind, est_kind, delay, dist in VARIANTS:
        base = Path("out/estimators") / re.sub(r"[^\w-]+", "-", kind).strip("-")
        cfg = variant_config(kind, est_kind, delay, dist, base)
        if main(["generate", "--config", str(cfg), "--out", str(base / "generated")]) != 0:
            return 1
        for sc in a.scenario:
            name = Path(sc).stem
            rc = main(["campaign", "--config", str(cfg), "--generated", str(base / "generated"),
                       "--scenario", sc, "--runs", str(a.runs), "--out", str(base / name),
                       "--no-progress", "--worst", "1"])
            if rc not in (0, 1):
                return rc
            s = json.loads((base / name / "summary.json").read_text())
            rows.append((kind, name, s))
    print("\n| estimator | scenario | runs | success (95 % interval) | steady RMS q2, counts (median) "
          "| chatter N m (median) | fell | never switched |")
    print("|---|---|---|---|---|---|---|---|")
    for kind, name, s in rows:
        lo, hi = s["success_rate_95"]
        count = s.get("encoder_count_rad") or 1.0
        rms = s["steady_rms_q2_rad"]["median"] / count if s["steady_rms_q2_rad"] else float("nan")
        ch = s["chatter_Nm"]["median"] if s["chatter_Nm"] else float("nan")
        print(f"| {kind} | `{name}` | {s['runs']} | **{100 * s['success_rate']:.1f} %** "
              f"({100 * lo:.1f}-{100 * hi:.1f}) | {rms:.2f} | {ch:.1e} | {s['classes']['fell']} "
              f"| {s['classes']['never_switched']} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main_())

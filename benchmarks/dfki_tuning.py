"""Tune configs/dfki_pendubot.toml against the RealAIGym pendubot benchmarks.

Each variant is the base configuration with a few values replaced (section, key ->
TOML value text); it is written to --work/<name>.toml, generated and built into
--work/gen-<name>, then run on robustness v2 (all six criteria, or --criteria), the
simulation v2 score (one run) and v3 random resets (--v3-runs runs of 60 s). One table
row per variant; rows also go to --work/results.jsonl.

    python benchmarks/dfki_tuning.py --list
    python benchmarks/dfki_tuning.py baseline brake fast_mpc --workers 2
    python benchmarks/dfki_tuning.py brake --criteria perturbation,model --no-sim
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "configs" / "dfki_pendubot.toml"
SCEN = ROOT / "configs" / "campaigns" / "dfki"

# name -> {"section.key": "TOML value"}; later variants may extend earlier ones with "+"
VARIANTS: dict[str, dict[str, str]] = {
    "baseline": {},
    # the brake: a softer arm PD drains a frictionless pendulum faster (/tmp brake screen)
    "brake_soft": {"recovery.brake_kp": "0.5", "recovery.brake_kd": "0.3"},
    # balancing: a cheaper torque and a faster rate bound against the pulses
    "r1": {"mpc.r": "1.0"},
    "r03": {"mpc.r": "0.3"},
    "du2": {"mpc.du_min": "-2.0", "mpc.du_max": "2.0"},
    "du6": {"mpc.du_min": "-6.0", "mpc.du_max": "6.0"},
    "exit_wide": {"switching.exit_q1": "2.0", "switching.exit_pendulum": "0.9",
                  "switching.exit_dpendulum": "15.0"},
    "brake_02": {"recovery.brake_kp": "0.2", "recovery.brake_kd": "0.3"},
    "rest_wide": {"recovery.rest_angle": "0.5", "recovery.rest_rate": "3.0",
                  "swingup.plan.start_angle": "0.5", "swingup.plan.start_rate": "3.0"},
    "B": {"recovery.brake_kp": "0.2", "recovery.brake_kd": "0.3", "mpc.du_min": "-2.0",
          "mpc.du_max": "2.0", "mpc.r": "1.0", "estimator.delay": "1"},
    "abort15": {"swingup.plan.abort": "1.5"},
    "abort25": {"swingup.plan.abort": "2.5"},
    "pq50": {"swingup.plan.q": "[50.0, 1.0, 50.0, 1.0]"},
    "pr01": {"swingup.plan.r": "0.1"},
    "pt05": {"swingup.plan.torque": "0.5"},
    "ekf_q1": {"estimator.process_noise": "[1e-5, 3e-2, 1e-5, 3e-2]"},
    "ekf_q2": {"estimator.process_noise": "[1e-4, 0.1, 1e-4, 0.1]"},
    "ekf_q3": {"estimator.process_noise": "[1e-4, 0.3, 1e-4, 0.3]", "estimator.angle_noise": "[1e-5, 1e-5]"},
    "ekf_d": {"estimator.disturbance_noise": "3e-2"},
    "C": {"estimator.process_noise": "[1e-4, 0.1, 1e-4, 0.1]", "estimator.disturbance_noise": "3e-2"},
    "plan15": {"swingup.plan.duration": "1.5", "swingup.plan.duration_max": "1.5", "swingup.plan.arm_range": "1.0"},
    "plan20": {"swingup.plan.duration": "2.0", "swingup.plan.duration_max": "2.0"},
    "plan12": {"swingup.plan.duration": "1.2", "swingup.plan.duration_max": "1.2", "swingup.plan.arm_range": "1.5", "swingup.plan.torque": "0.9"},
    "plan30": {"swingup.plan.duration": "3.0", "swingup.plan.duration_max": "3.0", "swingup.plan.arm_range": "1.0"},
    "enter_w": {"switching.enter_pendulum": "0.4", "switching.enter_dpendulum": "8.0", "switching.enter_cost": "400.0"},
    "enter_w2": {"switching.enter_pendulum": "0.5", "switching.enter_dpendulum": "10.0", "switching.enter_cost": "0.0", "switching.enter_q1": "0.8"},
    "nocatch": {"switching.catch_steps": "0"},
    "noint": {"mpc.integral.enabled": "false"},
    "Qa": {"mpc.Q": "[[10.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 10.0, 0.0], [0.0, 0.0, 0.0, 0.1]]"},
    "Qv": {"mpc.Q": "[[1.0, 0.0, 0.0, 0.0], [0.0, 3.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]"},
    "r3": {"mpc.r": "3.0"},
    "T15": {"mpc.T": "0.015", "mpc.N": "67"},
    "T20": {"mpc.T": "0.02", "mpc.N": "50"},
    "T5": {"mpc.T": "0.005", "mpc.N": "200"},
    "D": {"recovery.brake_kp": "0.2", "recovery.brake_kd": "0.3", "mpc.du_min": "-2.0",
          "mpc.du_max": "2.0", "mpc.r": "1.0", "estimator.delay": "1",
          "estimator.process_noise": "[1e-4, 0.1, 1e-4, 0.1]", "estimator.disturbance_noise": "3e-2",
          "swingup.plan.duration": "2.0", "swingup.plan.duration_max": "2.0"},
    "r2": {"mpc.r": "2.0"},
    "dist1": {"estimator.disturbance_noise": "0.1"},
    "rest1": {"recovery.rest_angle": "0.1", "recovery.rest_rate": "0.5"},
    "rest2": {"recovery.rest_angle": "0.15", "recovery.rest_rate": "1.0"},
    "rest3": {"recovery.rest_angle": "0.2", "recovery.rest_rate": "1.0"},
    "pq_pend": {"swingup.plan.q": "[1.0, 0.1, 30.0, 1.0]"},
    "pr10": {"swingup.plan.r": "10.0"},
    "brake_k0": {"recovery.brake_kp": "0.05", "recovery.brake_kd": "0.3"},
    "brake_k1": {"recovery.brake_kp": "0.1", "recovery.brake_kd": "0.4"},
    "arm10": {"swingup.plan.arm_range": "1.0"},
    "arm20": {"swingup.plan.arm_range": "2.0"},
    "prate1": {"swingup.plan.rate": "0.25"},
    "plan18": {"swingup.plan.duration": "1.8", "swingup.plan.duration_max": "1.8"},
    "plan22": {"swingup.plan.duration": "2.2", "swingup.plan.duration_max": "2.2"},
    "arm12": {"swingup.plan.arm_range": "1.2"},
    "arm18": {"swingup.plan.arm_range": "1.8"},
    "r15": {"mpc.r": "1.5"},
    "du1": {"mpc.du_min": "-1.0", "mpc.du_max": "1.0"},
    "du3": {"mpc.du_min": "-3.0", "mpc.du_max": "3.0"},
    "du4": {"mpc.du_min": "-4.0", "mpc.du_max": "4.0"},
    "brake_orig": {"recovery.brake_kp": "2.0", "recovery.brake_kd": "1.0"},
    "brake_13": {"recovery.brake_kp": "1.0", "recovery.brake_kd": "0.3"},
    "est_d0": {"estimator.delay": "0"},
    "du05": {"mpc.du_min": "-0.5", "mpc.du_max": "0.5"},
    "r10": {"mpc.r": "10.0"},
    "dist0": {"estimator.disturbance_noise": "3e-3"},
    "plan25": {"swingup.plan.duration": "2.5", "swingup.plan.duration_max": "2.5"},
    "brake_15": {"recovery.brake_kp": "1.0", "recovery.brake_kd": "0.5"},
    # F+abort15 is the committed configuration (configs/dfki_pendubot.toml on branch tune)
    "F": {"recovery.brake_kp": "1.0", "recovery.brake_kd": "0.5", "mpc.du_min": "-2.0",
          "mpc.du_max": "2.0", "mpc.r": "1.0", "estimator.delay": "1",
          "estimator.process_noise": "[1e-4, 0.1, 1e-4, 0.1]", "estimator.disturbance_noise": "3e-2"},
    "ekf0": {"estimator.process_noise": "[1e-6, 3e-3, 1e-6, 3e-3]"},
    "comp_fast": {"compensation.observer_limit": "4.0", "compensation.observer_tau": "0.02"},
    "comp_mid": {"compensation.observer_limit": "3.0", "compensation.observer_tau": "0.05"},
    "est_d1": {"estimator.delay": "1"},
    "est_d2": {"estimator.delay": "2"},
}


def _variant(name: str) -> dict[str, str]:
    """name, or a "+"-joined list of names, each one's overrides applied in order."""
    out: dict[str, str] = {}
    for part in name.split("+"):
        if part not in VARIANTS:
            raise SystemExit(f"unknown variant {part!r}: --list names them")
        out.update(VARIANTS[part])
    return out


def apply_overrides(text: str, over: dict[str, str]) -> str:
    """Replace `key = value` in [section] (the line's comment kept; a multi-line array is
    replaced whole). A key not found is an error."""
    lines = text.splitlines()
    for dotted, value in over.items():
        section, key = dotted.rsplit(".", 1)
        cur, done = None, False
        for i, line in enumerate(lines):
            m = re.match(r"^\s*\[([^\[\]]+)\]\s*(#.*)?$", line)
            if m:
                cur = m.group(1).strip()
                continue
            if cur != section:
                continue
            m = re.match(rf"^(\s*{re.escape(key)}\s*=\s*)(.*)$", line)
            if not m:
                continue
            rest = m.group(2)
            if rest.lstrip().startswith("[") and rest.count("[") > rest.count("]"):
                j, depth = i, rest.count("[") - rest.count("]")
                while depth > 0:
                    j += 1
                    depth += lines[j].split("#")[0].count("[") - lines[j].split("#")[0].count("]")
                comment = lines[j].split("#", 1)[1] if "#" in lines[j] else ""
                del lines[i + 1:j + 1]
            else:
                comment = rest.split("#", 1)[1] if "#" in rest else ""
            lines[i] = m.group(1) + value + (f"  # {comment.strip()}" if comment else "")
            done = True
            break
        if not done:
            raise SystemExit(f"{dotted}: not in the base configuration")
    return "\n".join(lines) + "\n"


def _sh(cmd: list[str]) -> None:
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{r.stdout}\n{r.stderr}")


def prepare(name: str, work: Path, base: Path) -> tuple[Path, Path]:
    cfg, gen = work / f"{name}.toml", work / f"gen-{name}"
    cfg.write_text(apply_overrides(base.read_text(), _variant(name)))
    _sh(["pendubot", "generate", "--config", str(cfg), "--out", str(gen)])
    _sh(["pendubot", "build", "--generated", str(gen)])
    return cfg, gen


def run_variant(name: str, args) -> dict:
    from pendubot.integrations import dfki_benchmark as B
    from pendubot.integrations import dfki_scores as S

    t0 = time.perf_counter()
    cfg, gen = prepare(name, args.work, args.base)
    row: dict = {"variant": name, "overrides": _variant(name)}
    sc = B.load_dfki_scenario(SCEN / "robustness_v2.toml")
    want = None if args.criteria == "all" else set(args.criteria.split(","))
    if want != set():
        crit_idx = {i for i, c in enumerate(sc.criteria) if want is None or c.name in want}
        specs = [s for s in sc.specs() if s[0] in crit_idx]
        rows = _run_specs(B, sc, specs, cfg, gen, args.workers)
        scores = {}
        for ci in sorted(crit_idx):
            c = sc.criteria[ci]
            per = [[r["success"] for r in rows if r["criterion"] == c.name and r["level"] == li]
                   for li in range(len(c.levels(sc.plant)))]
            scores[c.name] = S.criterion_score(per, c.rule)
        row["robustness"] = scores
        if len(scores) == len(sc.criteria):
            row["overall"] = float(np.mean(list(scores.values())))
        row["failed"] = [f"{r['criterion']}:{r['label']}={r['value']:.4g}" for r in rows
                         if not r["success"] and r["criterion"] != "perturbation"]
    if not args.no_sim:
        sc2 = B.load_dfki_scenario(SCEN / "simulation_v2.toml")
        r2 = _run_specs(B, sc2, sc2.specs(), cfg, gen, 1)[0]
        row["sim_v2"] = r2["score"]
        row["swingup_time"] = r2["swingup_time"]
    if args.v3_runs > 0:
        sc3 = B.load_dfki_scenario(SCEN / "simulation_v3.toml")
        r3 = _run_specs(B, sc3, sc3.specs()[:args.v3_runs], cfg, gen, args.workers)
        row["v3_run0"] = r3[0]["score"]
        row["v3_mean"] = float(np.mean([r["score"] for r in r3]))
    row["wall_s"] = time.perf_counter() - t0
    return row


def _run_specs(B, sc, specs, cfg, gen, workers):
    import multiprocessing as mp
    ctx = mp.get_context("fork")
    with ctx.Pool(max(1, min(workers, len(specs))), B._worker_init, (sc, str(cfg), str(gen))) as pool:
        return list(pool.imap(B._worker_run, specs, chunksize=1))


NAMES = ("model", "measurement_noise", "u_noise", "u_responsiveness", "delay", "perturbation")
SHORT = ("model", "noise", "u_noise", "u_resp", "delay", "pert")


def table(rows: list[dict]) -> str:
    head = ["variant", *SHORT, "overall", "sim v2", "v3 (mean)"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        rob = r.get("robustness", {})
        cells = [r["variant"]] + [f"{rob[n]:.3f}" if n in rob else "-" for n in NAMES]
        cells.append(f"{r['overall']:.3f}" if "overall" in r else "-")
        cells.append(f"{r['sim_v2']:.3f}" if "sim_v2" in r else "-")
        cells.append(f"{r['v3_mean']:.3f}" if "v3_mean" in r else "-")
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("variants", nargs="*", default=["baseline"])
    ap.add_argument("--base", type=Path, default=BASE)
    ap.add_argument("--work", type=Path, default=Path("/tmp/dfki-tuning"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--criteria", default="all", help="comma-separated robustness criteria, all, or ''")
    ap.add_argument("--no-sim", action="store_true", help="skip the simulation v2 run")
    ap.add_argument("--v3-runs", type=int, default=0, help="v3 random-reset runs (60 s each)")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--show-failed", action="store_true")
    args = ap.parse_args(argv)
    if args.list:
        for k, v in VARIANTS.items():
            print(f"{k}: {v}")
        return 0
    args.work.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in args.variants:
        try:
            r = run_variant(name, args)
        except SystemExit as e:
            print(f"{name}: {e}", flush=True)
            continue
        rows.append(r)
        with open(args.work / "results.jsonl", "a") as f:
            f.write(json.dumps(r) + "\n")
        print(table([r]).splitlines()[-1], f"({r['wall_s']:.0f} s)", flush=True)
        if args.show_failed:
            print("   failed:", " ".join(r.get("failed", [])), flush=True)
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())

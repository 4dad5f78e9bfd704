"""The EKF against the MHE ([estimator] kind = "mhe") on campaign scenarios, the loop
closed on each estimate, in the Python reference (rig.simulate_rig: the campaign's
truth plant, measurement chain and run draws, the Python controller; what
`pendubot campaign --replay` runs beside the C): the same run indices for every
variant, so the comparison is paired. The default configuration with only [estimator]
changed as named.

    python benchmarks/mhe_campaign.py [--runs 200] [--workers 2] [--controller python|c] \
        [--scenario configs/campaigns/kicks_hard.toml configs/campaigns/rig.toml] \
        [--variant ekf mhe mhe-ls] [--out out/mhe_campaign]

--controller c: each variant generated and built (pendubot generate, build), each run
pdb_campaign --trace (the C controller and estimator on the C truth plant: the
campaign's own run, its class that of `pendubot campaign`), the trace's estimate for
the rate error.

Prints one markdown table (docs/estimator.md's): success, and for scenarios with a
kick the rate errors |dq1_hat - dq1|, |dq2_hat - dq2| 0.1 s (10 samples) after it,
median and 95th percentile over the runs, and the paired ratio to the EKF's of the
larger of the two per run (median, 95th percentile, the runs where it is at most 0.5);
the steady RMS of q2 in encoder counts and the chatter. Per-run rows go to
OUT/<variant>-<scenario>.json (--report: the table from them, no runs).
"""
from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import time
import tomllib
from pathlib import Path

import numpy as np

from pendubot_codegen.config import config_from_dict, default_config_path
from pendubot_codegen.design import make_design

#: name -> [estimator] keys changed from the default configuration's
VARIANTS = {
    "ekf": {},
    "mhe": {"kind": "mhe"},
    "mhe-ls": {"kind": "mhe", "mhe_huber": 0.0},          # plain least squares, no Huber weights
    "mhe-h3": {"kind": "mhe", "mhe_huber": 3.0},          # the first threshold tried (rig: a limit cycle)
    "mhe-h5": {"kind": "mhe", "mhe_huber": 5.0},
    "mhe-h30": {"kind": "mhe", "mhe_huber": 30.0},
    "mhe-10": {"kind": "mhe", "mhe_window": 10},
    "mhe-30": {"kind": "mhe", "mhe_window": 30},
    "mhe-i2": {"kind": "mhe", "mhe_iterations": 2},       # two Gauss-Newton iterations a sample
    "mhe-h5-i2": {"kind": "mhe", "mhe_huber": 5.0, "mhe_iterations": 2},
}
AFTER_KICK = 10      # samples: 0.1 s at T = 0.01 s


def variant_config(name: str):
    raw = tomllib.loads(default_config_path().read_text())
    raw["estimator"].update(VARIANTS[name])
    return config_from_dict(raw, source=f"{default_config_path()} [estimator] {VARIANTS[name]}")


_W = {}


def _init(name: str, scenario: str, exe: str | None = None) -> None:
    from pendubot.sim.scenario import load_scenario
    _W["design"] = make_design(variant_config(name))
    _W["sc"] = load_scenario(scenario)
    _W["exe"] = exe


def _run(i: int) -> dict:
    from pendubot.sim.replay import reference_run, trace_run
    from pendubot.sim.rig import draw_run
    d, sc = _W["design"], _W["sc"]
    spec = draw_run(sc, d.config, i)
    t0 = time.perf_counter()
    if _W["exe"]:
        m, tr = trace_run(_W["exe"], spec)
    else:
        m, tr = reference_run(spec, d)
    row = {"index": i, "class": m["class"], "falls": m["falls"], "chatter": m["chatter"],
           "rms_err": m["rms_err"] if "rms_err" in m else [m["rms_err_q1"], m["rms_err_q2"]],
           "kick_recovery": m["kick_recovery"],
           "wall_s": time.perf_counter() - t0, "rate_err_after_kick": None}
    k = spec.kick_k + AFTER_KICK
    if spec.kick_k >= 0 and k < len(tr.u):
        e = tr.y[k] - tr.x[k]          # the angle step's estimate (tr.y) against the truth
        row["rate_err_after_kick"] = [abs(float(e[1])), abs(float(e[3]))]
    return row


def build_variant(name: str, out: Path) -> str:
    """pdb_campaign of the variant, generated and built under OUT/gen-<variant>."""
    from pendubot.cside.build import build
    from pendubot.sim.campaign import campaign_exe
    from pendubot_codegen.export import generate
    gen = out / f"gen-{name}"
    generate(make_design(variant_config(name)), gen)
    return str(campaign_exe(build(gen)))


def run_variant(name: str, scenario: str, runs: int, workers: int, exe: str | None = None) -> list[dict]:
    with mp.get_context("spawn").Pool(workers, _init, (name, scenario, exe)) as pool:
        return pool.map(_run, range(runs), chunksize=1 if exe is None else 8)


def _pct(v, p):
    return float(np.percentile(v, p)) if len(v) else math.nan


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scenario", nargs="+",
                    default=["configs/campaigns/kicks_hard.toml", "configs/campaigns/rig.toml"])
    ap.add_argument("--variant", nargs="+", default=["ekf", "mhe"], choices=list(VARIANTS))
    ap.add_argument("--out", default="out/mhe_campaign")
    ap.add_argument("--controller", choices=("python", "c"), default="python")
    ap.add_argument("--report", action="store_true",
                    help="no runs: the table from OUT's per-run rows of an earlier call")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    exes = ({v: build_variant(v, out) for v in a.variant}
            if a.controller == "c" and not a.report else {})
    from pendubot.sim.campaign_report import wilson   # the campaigns' 95 % interval
    res = {}
    for sc in a.scenario:
        for v in a.variant:
            if a.report:   # the pairs an earlier call ran (a run is a function of its index)
                f = out / f"{v}-{Path(sc).stem}.json"
                if f.is_file():
                    res[(v, sc)] = json.loads(f.read_text())[:a.runs]
                continue
            t0 = time.perf_counter()
            rows = run_variant(v, sc, a.runs, a.workers, exes.get(v))
            (out / f"{v}-{Path(sc).stem}.json").write_text(json.dumps(rows, indent=1))
            res[(v, sc)] = rows
            ok = sum(r["class"] == "success" for r in rows)
            print(f"{v} {Path(sc).stem}: {ok}/{len(rows)} success, {time.perf_counter() - t0:.0f} s",
                  flush=True)
    print(f"\n{a.controller} controller, {a.runs} runs each")
    print("\n| estimator | scenario | runs | success (95 % interval) | failures | |dq1 err| 0.1 s after "
          "the kick, median / 95 % (rad/s) | |dq2 err| median / 95 % | larger rate error / the "
          "EKF's, paired: median, 95 %, runs <= 0.5 | steady RMS q2, counts (median) | chatter N m (median) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for (v, sc), rows in res.items():
        n = len(rows)
        ok = sum(r["class"] == "success" for r in rows)
        lo, hi = wilson(ok, n)
        fails = {}
        for r in rows:
            if r["class"] != "success":
                fails[r["class"]] = fails.get(r["class"], 0) + 1
        ftxt = ", ".join(f"{k} {c}" for k, c in sorted(fails.items())) or "none"
        kick = [r["rate_err_after_kick"] for r in rows if r["rate_err_after_kick"] is not None]
        e1, e2 = [k[0] for k in kick], [k[1] for k in kick]
        ref = res.get(("ekf", sc))
        rtxt = "-"
        if kick and ref is not None:
            rr = [max(r["rate_err_after_kick"]) / max(q["rate_err_after_kick"])
                  for r, q in zip(rows, ref)
                  if r["rate_err_after_kick"] and q["rate_err_after_kick"] and max(q["rate_err_after_kick"]) > 0]
            if rr:
                rtxt = (f"{np.median(rr):.2f}, {_pct(rr, 95):.2f}, "
                        f"{sum(x <= 0.5 for x in rr)}/{len(rr)}")
        count = 2 * math.pi / 8000
        rms = [r["rms_err"][1] / count for r in rows
               if r["rms_err"] is not None and math.isfinite(r["rms_err"][1])]
        ch = [r["chatter"] for r in rows if r["chatter"] is not None and math.isfinite(r["chatter"])]
        kt = (f"{np.median(e1):.4f} / {_pct(e1, 95):.4f} | {np.median(e2):.4f} / {_pct(e2, 95):.4f} | "
              f"{rtxt}" if kick else "- | - | -")
        print(f"| {v} | `{Path(sc).stem}` | {n} | **{100 * ok / n:.1f} %** ({100 * lo:.1f}-{100 * hi:.1f}) "
              f"| {ftxt} | {kt} | {np.median(rms) if rms else math.nan:.2f} "
              f"| {np.median(ch) if ch else math.nan:.1e} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

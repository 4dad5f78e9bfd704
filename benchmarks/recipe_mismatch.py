"""The loop closed on a mismatched rig (issue 12), in one command:

    python benchmarks/recipe_mismatch.py [--runs 1000] [--workers 1] [--draw I] [--duration 60]
                                         [--config F] [--out out/recipe] [--figure docs/recipe_mismatch.png]
    python benchmarks/recipe_mismatch.py --screen 20 [--screen-runs 200]    how the draw was chosen

The true plant is run --draw of configs/campaigns/mismatch20.toml (every one of the ten
physical parameters off by a uniform factor in [0.8, 1.2], seed 3): a fixed, seeded draw.
Then the recipe a user follows on a rig, each step a pendubot command (printed as run):

  1. pendubot excite --emit-c E --duration 60          the experiment as C data
  2. pendubot target run --excite E --scenario T ...   played by pendubot_target, sim driver, on
                                                       the true plant, 8000 counts/rev encoders
  3. pendubot identify --data experiment.csv           the model from the rig's data
  4. pendubot generate --config identified.toml        the redesign (design, generate, build)
  5. pendubot campaign                                 the designs on the true plant

T (truth.toml) is configs/campaigns/nominal.toml (exact state, no imperfection, gentle
touches from hanging) with its truth centred on the true plant ([truth.base]). Campaigns:
the nominal design on nominal.toml (the reference rate), the nominal design and the
identified design on T, and, for scale, a design on the true parameters themselves.
Prints the parameters and the rates with their 95 % Wilson intervals, writes the figure
(rates, and the held-out fit of the identified model); exit 0 when the identified
design's rate comes back to the nominal scenario's: the 95 % interval of their
difference (Newcombe's, from the two Wilson intervals) contains 0 or lies above it.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MISMATCH = ROOT / "configs" / "campaigns" / "mismatch20.toml"
NOMINAL = ROOT / "configs" / "campaigns" / "nominal.toml"
#: The draw of mismatch20.toml used. `--screen 20` gives, for each of the first 20
#: draws' plants, the nominal design's rate and that of a design on the true parameters:
#: on most of them the true parameters do not help (the swing-up's gains, not the model,
#: fail: runs that never switch); draw 15 is the one where the nominal design is clearly
#: below the nominal scenario and the model is what it lacks.
DRAW = 15


def pendubot(*argv) -> int:
    from pendubot.cli import main
    print("$ pendubot " + " ".join(str(a) for a in argv), flush=True)
    rc = main([str(a) for a in argv])
    if rc == 2:
        raise SystemExit(f"pendubot {argv[0]}: bad input (exit 2)")
    return rc


def campaign(cfg: Path, generated: Path, scenario: Path, runs: int, workers: int, out: Path) -> dict:
    rc = pendubot("campaign", "--config", cfg, "--generated", generated, "--scenario", scenario,
                  "--runs", runs, "--workers", workers, "--out", out, "--no-progress", "--worst", 0)
    if rc not in (0, 1):
        raise SystemExit(f"campaign failed (exit {rc})")
    return json.loads((out / "summary.json").read_text())


def write_truth(cfg, draw: int, out: Path) -> tuple[dict, Path]:
    from pendubot.ident.recipe import mismatched_plant, truth_scenario
    plant = mismatched_plant(cfg, MISMATCH, draw)
    path = out / "truth.toml"
    path.write_text(truth_scenario(NOMINAL.read_text(), plant,
                                   f"the true plant: run {draw} of configs/campaigns/mismatch20.toml"))
    return plant, path


def true_design(cfg, plant: dict, draw: int, out: Path) -> tuple[Path, Path]:
    """(configuration, generated folder) of a design on the true parameters."""
    from pendubot.ident.recipe import plant_config
    path = out / "true.toml"
    path.write_text(plant_config(Path(cfg.source).read_text(), plant,
                                 f"run {draw} of mismatch20.toml: the true plant"))
    pendubot("generate", "--config", path, "--out", out / "generated-true")
    return path, out / "generated-true"


def screen(a) -> int:
    """The nominal design's rate, and a design's on the true parameters, on the plants
    of the first --screen draws."""
    cfg, gen_nom = nominal(a)
    base = Path(a.out) / "screen"
    base.mkdir(parents=True, exist_ok=True)
    rows = []
    for i in range(a.screen):
        d = base / f"draw{i}"
        d.mkdir(exist_ok=True)
        plant, truth = write_truth(cfg, i, d)
        s = campaign(Path(cfg.source), gen_nom, truth, a.screen_runs, a.workers, d / "campaign")
        c, g = true_design(cfg, plant, i, d)
        st = campaign(c, g, truth, a.screen_runs, a.workers, d / "campaign-true")
        rows.append((i, s, st))
    print(f"\nsuccess on the plant of each draw of {MISMATCH.name} ({a.screen_runs} runs each): "
          "the nominal design | a design on the true parameters (never switched)")
    for i, s, st in rows:
        print(f"  draw {i:>2}: {100 * s['success_rate']:5.1f} % | {100 * st['success_rate']:5.1f} % "
              f"({st['classes']['never_switched']})")
    return 0


def nominal(a):
    """(configuration, its generated folder): the default's, or --config's generated
    into the output folder."""
    from pendubot_codegen.config import load_config
    cfg = load_config(a.config)
    if a.config is None:
        return cfg, ROOT / "generated"
    gen = Path(a.out) / "generated-nominal"
    pendubot("generate", "--config", a.config, "--out", gen)
    return cfg, gen


def main_() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=1000, help="runs per campaign (default 1000)")
    ap.add_argument("--workers", type=int, default=1, help="campaign workers (default 1: a shared machine)")
    ap.add_argument("--draw", type=int, default=DRAW, help=f"the draw of mismatch20.toml (default {DRAW})")
    ap.add_argument("--duration", type=float, default=60.0, help="the experiment, s (default 60)")
    ap.add_argument("--config", default=None,
                    help="the nominal configuration (default: configs/paper.toml); e.g. "
                         "configs/energy_regulated.toml, the controller before issue 11")
    ap.add_argument("--out", default="out/recipe")
    ap.add_argument("--figure", default=None, help="also write the figure here (e.g. docs/recipe_mismatch.png)")
    ap.add_argument("--screen", type=int, default=0, help="only screen the first N draws (how --draw was chosen)")
    ap.add_argument("--screen-runs", type=int, default=200)
    a = ap.parse_args()
    if a.screen:
        return screen(a)
    t0 = time.perf_counter()
    from pendubot.ident import command as I
    from pendubot.ident.data import load as load_data
    from pendubot.ident.estimator import Options, holdout_simulation
    from pendubot.ident.mapping import IDENT_PARAMS, UNITS, identifiable
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg, gen_nom = nominal(a)
    cfg_args = ["--config", a.config] if a.config else []
    gen_args = ["--generated", gen_nom] if a.config else []
    plant, truth = write_truth(cfg, a.draw, out)
    print(f"true plant  run {a.draw} of {MISMATCH.relative_to(ROOT)}: "
          + ", ".join(f"{k} x{plant[k] / getattr(cfg.plant, k):.3f}" for k in plant))
    print(f"wrote       {truth} (configs/campaigns/nominal.toml centred on it: [truth.base])")

    # 1-2: the experiment, on pendubot_target with the sim driver on the true plant
    exc, exp = out / "excite", out / "experiment"
    pendubot("excite", *cfg_args, "--emit-c", exc, "--duration", a.duration)
    rc = pendubot("target", "run", *cfg_args, *gen_args, "--excite", exc, "--scenario", truth, "--run", 0,
                  "--target-arg=--counts-per-rev", "--target-arg=8000", "--out", exp)
    if rc != 0:
        raise SystemExit("the experiment did not complete (the box, or the law check)")

    # 3: identify (the function `pendubot identify` runs; its held-out fit goes in the figure)
    ident = out / "identify"
    print(f"$ pendubot identify --data {exp / 'experiment.csv'} --truth {exp / 'experiment.json'} --out {ident}")
    truth_vals = json.loads((exp / "experiment.json").read_text())["identifiable"]
    opts = Options()
    rc, lines, res = I.run_identify(cfg, [exp / "experiment.csv"], opts, ident, None, truth_vals)
    print("\n".join(lines))
    exps = load_data([exp / "experiment.csv"], cfg, opts.counts)
    hold_id, hold_cfg = holdout_simulation(res, exps, cfg)[0], holdout_simulation(res, exps, cfg, res.initial)[0]

    # 4: the designs: identified, and on the true parameters (for scale)
    gen_id, cfg_id = out / "generated-identified", ident / "identified.toml"
    pendubot("design", "--config", cfg_id, "--out", ident / "design")
    pendubot("generate", "--config", cfg_id, "--out", gen_id)
    cfg_true, gen_true = true_design(cfg, plant, a.draw, out)

    # 5: the campaigns
    nominal_cfg = Path(cfg.source)
    rows = [("nominal scenario: the nominal design on its own plant", nominal_cfg, gen_nom, NOMINAL, "nominal"),
            ("the nominal design on the mismatched rig", nominal_cfg, gen_nom, truth, "mismatched-nominal"),
            ("the identified design on the mismatched rig", cfg_id, gen_id, truth, "mismatched-identified"),
            ("a design on the true parameters, on the rig", cfg_true, gen_true, truth, "mismatched-true")]
    sums = []
    for label, c, g, sc, name in rows:
        sums.append(campaign(c, g, sc, a.runs, a.workers, out / f"campaign-{name}"))

    # the table
    nominal_vals = identifiable(cfg.plant)
    print(f"\nrecipe: the mismatched rig (run {a.draw} of mismatch20.toml), a {a.duration:g} s experiment on "
          "pendubot_target (sim driver, 8000 counts/rev), identify, redesign, campaigns")
    print(f"{'parameter':<9} {'true':>11} {'nominal':>11} {'identified':>11} {'std error':>9} {'error':>9}  unit")
    for n in IDENT_PARAMS:
        t, e = truth_vals[n], res.estimate[n]
        err = f"{100 * (e / t - 1):+.2f} %" if t else f"{e - t:+.1e}"
        print(f"{n:<9} {t:>11.5g} {nominal_vals[n]:>11.5g} {e:>11.5g} {res.se.get(n, float('nan')):>9.2g} "
              f"{err:>9}  {UNITS[n]}")
    print(f"\n| campaign ({a.runs} runs each, exact state, touches from hanging) | success (95 % interval) |")
    print("|---|---|")
    for (label, *_), s in zip(rows, sums):
        lo, hi = s["success_rate_95"]
        print(f"| {label} | **{100 * s['success_rate']:.1f} %** ({100 * lo:.1f}-{100 * hi:.1f}) |")
    nom, ident_s, true_s = sums[0], sums[2], sums[3]
    d, dlo, dhi = difference(ident_s, nom)
    ok = dhi >= 0.0
    print(f"\nrecovered   {'yes' if ok else 'NO'}: the identified design minus the nominal scenario "
          f"{100 * d:+.1f} points (95 % interval {100 * dlo:+.1f} to {100 * dhi:+.1f}, Newcombe: "
          f"{'contains 0 or above it' if ok else 'below 0'}); the nominal design on this rig "
          f"{100 * sums[1]['success_rate']:.1f} %")
    d2, lo2, hi2 = difference(ident_s, true_s)
    print(f"model       the identified design minus a design on the true parameters {100 * d2:+.1f} points "
          f"({100 * lo2:+.1f} to {100 * hi2:+.1f})")
    paths = [out / "recipe_mismatch.png"] + ([Path(a.figure)] if a.figure else [])
    for p in paths:
        figure(rows, sums, hold_id, hold_cfg, p, a)
    summary = {"draw": a.draw, "plant": plant, "runs": a.runs, "duration": a.duration,
               "identified": res.estimate, "std_error": res.se, "truth": truth_vals,
               "campaigns": {name: {"label": label, "success_rate": s["success_rate"],
                                    "success_rate_95": s["success_rate_95"], "successes": s["successes"],
                                    "runs": s["runs"], "classes": s["classes"]}
                             for (label, _, _, _, name), s in zip(rows, sums)},
               "identified_minus_nominal": [d, dlo, dhi], "identified_minus_true": [d2, lo2, hi2],
               "recovered": ok, "wall_s": time.perf_counter() - t0}
    (out / "recipe.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"wrote       {', '.join(str(p) for p in paths)}, {out / 'recipe.json'} "
          f"({time.perf_counter() - t0:.0f} s in all)")
    return 0 if ok else 1


def difference(s1: dict, s2: dict) -> tuple[float, float, float]:
    """Rate 1 minus rate 2 and its 95 % interval (Newcombe's hybrid score interval, from
    the two Wilson intervals): 0 inside it, the two are not told apart by these runs."""
    import math

    from pendubot.sim.campaign_report import wilson
    p1, p2 = s1["successes"] / s1["runs"], s2["successes"] / s2["runs"]
    (l1, u1), (l2, u2) = wilson(s1["successes"], s1["runs"]), wilson(s2["successes"], s2["runs"])
    d = p1 - p2
    return d, d - math.hypot(p1 - l1, u2 - p2), d + math.hypot(u1 - p1, p2 - l2)


def figure(rows, sums, hold_id, hold_cfg, path: Path, a) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    fig = plt.figure(figsize=(12, 4.8))
    gs = fig.add_gridspec(2, 2, width_ratios=[1.0, 1.25])
    ax = fig.add_subplot(gs[:, 0])
    labels = ["nominal scenario:\nnominal design, its own plant", "nominal design\non the mismatched rig",
              "identified design\non the mismatched rig", "design on the true\nparameters, on the rig"]
    rate = np.array([100 * s["success_rate"] for s in sums])
    lo = np.array([100 * s["success_rate_95"][0] for s in sums])
    hi = np.array([100 * s["success_rate_95"][1] for s in sums])
    y = np.arange(len(rows))[::-1]
    colors = ["0.55", "tab:blue", "tab:red", "tab:green"]
    ax.barh(y, rate, color=colors, alpha=0.8)
    ax.errorbar(rate, y, xerr=[rate - lo, hi - rate], fmt="none", ecolor="k", capsize=4)
    for yi, r, l, h in zip(y, rate, lo, hi):
        ax.text(2.0, yi, f"{r:.1f} % ({l:.1f}-{h:.1f})", va="center", fontsize=9, color="w")
    ax.set_yticks(y)
    ax.set_yticklabels(labels, fontsize=8)
    ax.set_xlim(0, 100)
    ax.set_xlabel(f"success, % of {a.runs} runs (95 % Wilson interval)")
    ax.set_title(f"run {a.draw} of mismatch20.toml: the loop closed", fontsize=10)
    ax.grid(axis="x", alpha=0.3)
    t, qm, qs = hold_id
    qc = hold_cfg[2]
    sel = t <= t[0] + 6.0
    for r, lab in enumerate(("$q_1$ [rad]", "$q_2$ [rad]")):
        axr = fig.add_subplot(gs[r, 1])
        axr.plot(t[sel], qm[sel, r], color="k", lw=1.6, label="measured (target telemetry)")
        axr.plot(t[sel], qs[sel, r], color="tab:red", lw=1.0, ls="--", label="identified model")
        axr.plot(t[sel], qc[sel, r], color="tab:blue", lw=0.8, alpha=0.7, label="nominal model")
        axr.set_ylabel(lab)
        axr.grid(alpha=0.3)
        if r == 0:
            axr.set_title("held-out part of the experiment, simulated from its first sample", fontsize=10)
            axr.legend(loc="lower left", fontsize=7, ncol=3)
        else:
            axr.set_xlabel("t [s]")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main_())

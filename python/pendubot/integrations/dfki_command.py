"""`pendubot campaign --scenario configs/campaigns/dfki/*.toml`: a RealAIGym leaderboard
benchmark (dfki_benchmark) with our controller, its table beside the published scores.

Writes to --out (default out/campaign/<scenario>): runs.csv (one row per run),
summary.json (the scores), scores.png (robustness: the success rate per level of each
criterion), and with --table the markdown table.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from pendubot_codegen.config import ConfigError

from .dfki_benchmark import load_dfki_scenario, run_benchmark, summarize, table_lines

#: campaign options that mean nothing here (Dask's, the C rig's)
_UNUSED = ("scheduler", "chunk", "inject", "replay", "run")


def cmd_dfki_campaign(args, paths) -> int:
    for opt in _UNUSED:
        if getattr(args, opt, None):
            raise ConfigError(f"--{opt}: not for a DFKI benchmark scenario ({paths[0]})")
    scenarios = [load_dfki_scenario(p) for p in paths]
    if args.workers is not None and not 1 <= args.workers <= 256:
        raise ConfigError(f"--workers = {args.workers!r}: must be in [1, 256]")
    if args.runs is not None and not 1 <= args.runs <= 10_000_000:
        raise ConfigError(f"--runs = {args.runs!r}: must be in [1, 10000000]")
    if args.table and not Path(args.table).resolve().parent.is_dir():
        raise ConfigError(f"--table = {args.table!r}: its folder does not exist")
    from pendubot.command_common import generated_lib, load_design
    from .double_pendulum import choose_regulator
    cfg, d = load_design(args)
    supervisor = choose_regulator(cfg, getattr(args, "supervisor", None))   # before any build
    generated_lib(d, Path(args.generated))   # refused here, once, if it is another design's
    worst, tables = math.inf, []
    for sc in scenarios:
        base = Path(args.out or "out/campaign")
        out = base if (args.out and len(scenarios) == 1) else base / sc.name
        out.mkdir(parents=True, exist_ok=True)
        rows = run_benchmark(sc, args.config, args.generated, args.workers, args.runs,
                             not args.no_progress, supervisor)
        s = summarize(sc, rows)
        lines = table_lines(sc, s)
        if supervisor is not None:
            s["supervisor"] = supervisor
        flown = f"; the NMPC's supervisor: {supervisor}" if supervisor is not None else ""
        print(f"{sc.name}: {sc.description} ({s['runs']} runs, {s['successes']} ended at the goal{flown})")
        print("\n".join(lines))
        _write(out, sc, rows, s)
        print(f"wrote {out}/runs.csv, summary.json" + (", scores.png" if sc.kind == "robustness" else ""))
        tables += [f"**{sc.name}** ({sc.description}; `{sc.source}`, {s['runs']} runs)", ""] + lines + [""]
        score = s.get("overall", s.get("score"))
        if score is not None:
            worst = min(worst, score)
    if args.table:
        Path(args.table).write_text("\n".join(tables), encoding="utf-8")
        print(f"wrote {args.table}")
    return 0 if (worst == math.inf or worst >= args.require) else 1


def _write(out: Path, sc, rows, s) -> None:
    cols = sorted({k for r in rows for k in r}, key=lambda k: (k not in _FIRST, _FIRST.index(k)
                                                              if k in _FIRST else 0, k))
    with open(out / "runs.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
    (out / "summary.json").write_text(json.dumps(s, indent=1, default=float) + "\n", encoding="utf-8")
    if sc.kind == "robustness" and s.get("criteria"):
        _figure(sc, s, out / "scores.png")


_FIRST = ["criterion", "label", "level", "value", "rep", "success"]
_UNITS = {"meas_noise": "velocity noise std (rad/s)", "u_noise": "torque noise std (N m)",
          "u_responsiveness": "k of u_last + k (u - u_last)", "delay": "measurement delay (s)"}


def _figure(sc, s, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    crit = s["criteria"]
    n = len(crit)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 3.0), squeeze=False)
    kinds = {c.name: c.kind for c in sc.criteria}
    for ax, (name, c) in zip(axes[0], crit.items()):
        lv = c["levels"]
        if kinds.get(name) == "perturbation":
            ax.bar([0], [lv[0]["rate"]], color="tab:blue")
            ax.set_xticks([0], ["Gaussian pulses"])
            ax.set_ylabel("fraction of the runs that succeeded")
        elif kinds.get(name) == "model" or len({x["label"] for x in lv}) > 1:
            labels = []
            for lab in dict.fromkeys(x["label"] for x in lv):
                rates = [x["rate"] for x in lv if x["label"] == lab]
                labels.append(lab)
                ax.bar(len(labels) - 1, sum(rates) / len(rates), color="tab:blue")
            ax.set_xticks(range(len(labels)), labels, rotation=90, fontsize=7)
            ax.set_ylabel("fraction of the sweep that succeeded")
        else:
            ax.plot([x["value"] for x in lv], [x["rate"] for x in lv], "o-", ms=3,
                    label="success rate per level")
            if c["rule"] == "majority":
                ax.axhline(0.5, color="grey", lw=0.8, ls="--", label="a level passes above 0.5")
            ax.set_xlabel(_UNITS.get(kinds.get(name), "level"))
            ax.legend(fontsize=6, loc="lower left")
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(f"{name}: {c['score']:.3f}", fontsize=9)
    fig.suptitle(f"{sc.name}: overall {s.get('overall', float('nan')):.3f} "
                 f"({s['runs']} runs; our controller behind their interface)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def split_scenarios(paths) -> tuple[list, list]:
    """(DFKI benchmark files, campaign scenario files) of --scenario."""
    from .dfki_benchmark import is_dfki_scenario
    dfki = [p for p in paths if is_dfki_scenario(p)]
    return dfki, [p for p in paths if p not in dfki]


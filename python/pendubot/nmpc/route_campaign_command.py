"""`pendubot campaign --scenario configs/campaigns/route*.toml`: the route campaigns of
nmpc/route_campaign.py. Writes to --out (default out/campaign/<scenario>): runs.csv (a row
per run), summary.json, routes.png (per leg the time to reach it; the classes), and with
--table the markdown table."""
from __future__ import annotations

import csv
import json
from pathlib import Path

from pendubot_codegen.config import ConfigError

from .route_campaign import (CLASSES, build_nmpc, choose_supervisor, route_library,
                             run_route_campaign, summarize, table_lines)

#: the campaign options a route scenario has no use for, and why
_UNUSED = {"scheduler": "its runs go to local processes, not a Dask cluster",
           "chunk": "its runs go one by one to local processes",
           "inject": "it has no fault injection", "replay": "its runs are not replayed",
           "run": "its runs are not replayed", "csv": "it writes runs.csv always",
           "worst": "it draws routes.png, not Fig. 6 of the worst runs"}


def cmd_route_campaign(args, scenarios) -> int:
    for opt, why in _UNUSED.items():
        v = getattr(args, opt, None)
        if not (v is None or v is False or v == []):   # 0 is a value given (0 == False)
            raise ConfigError(f"--{opt}: not for a route scenario ({scenarios[0].source}: {why})")
    if args.workers is not None and not 1 <= args.workers <= 256:
        raise ConfigError(f"--workers = {args.workers!r}: must be in [1, 256]")
    if args.runs is not None and not 1 <= args.runs <= 10_000_000:
        raise ConfigError(f"--runs = {args.runs!r}: must be in [1, 10000000]")
    from pendubot.command_common import generated_lib, load_design
    cfg, d = load_design(args)
    if cfg.controller.kind != "nmpc":   # a route is the NMPC's: the linear MPC balances one equilibrium
        raise ConfigError(f"--scenario {scenarios[0].source}: a route scenario needs a configuration "
                          f'whose controller.kind is "nmpc" ({cfg.source} has {cfg.controller.kind!r}); '
                          "e.g. --config configs/route.toml")
    est_lib, _ = generated_lib(d, Path(args.generated))   # the estimator the rig's angles go through
    supervisor = choose_supervisor(cfg, getattr(args, "supervisor", None))
    if supervisor == "c" and not route_library(est_lib).is_file():
        raise ConfigError(f"--supervisor c: no {route_library(est_lib)} (the folder "
                          f"{args.generated} was not generated from this configuration?)")
    print(f"supervisor  {supervisor} ({'runtime_c/pdb_route.c' if supervisor == 'c' else 'nmpc/route_controller.py'})")
    base = Path(args.out or "out/campaign")
    nmpc_lib = build_nmpc(cfg, base / "nmpc_c")
    summaries = []
    for sc in scenarios:
        out = base if (args.out and len(scenarios) == 1) else base / sc.name
        out.mkdir(parents=True, exist_ok=True)
        rows = run_route_campaign(sc, cfg, nmpc_lib, est_lib, args.workers, args.runs,
                                  not args.no_progress, generated=Path(args.generated),
                                  supervisor=supervisor)
        s = summarize(sc, rows)
        summaries.append(s)
        print(f"{sc.name}: route {' -> '.join(s['route'])}, {s['runs']} runs")
        print("\n".join(table_lines(s)))
        for e in s["errors"]:
            print(f"  a run raised: {e}")
        _write(out, rows, s)
        print(f"wrote {out}/runs.csv, summary.json, routes.png")
    if args.table:
        lines = table_lines(summaries[0])[:2] + [table_lines(s)[2] for s in summaries]
        Path(args.table).write_text("\n".join(lines) + "\n", encoding="utf-8")
        print(f"wrote {args.table}")
    worst = min(s["success_rate"] for s in summaries)
    return 0 if worst >= args.require else 1


def _write(out: Path, rows, s) -> None:
    first = ["index", "class", "success", "failed_leg", "legs_reached", "duration_s"]
    cols = first + sorted({k for r in rows for k in r} - set(first))
    with open(out / "runs.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
    (out / "summary.json").write_text(json.dumps(s, indent=1, default=float) + "\n", encoding="utf-8")
    _figure(rows, s, out / "routes.png")


def _figure(rows, s, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    legs = s["legs"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.4), gridspec_kw={"width_ratios": [3, 1.2]})
    ax = axes[0]
    for i, leg in enumerate(legs):
        t = [r[f"leg{i + 1}_reach_s"] for r in rows if r.get(f"leg{i + 1}_reach_s") is not None]
        if t:   # a range of its own when the times are all one (a few deterministic runs)
            lo, hi = min(t), max(t)
            span = (lo - 0.05, hi + 0.05) if hi - lo < 0.1 else (lo, hi)
            ax.hist(t, bins=30, range=span, histtype="step", lw=1.3,
                    label=f"-> {leg['target']} (leg {i + 1}): {len(t)} reached")
    ax.set_xlabel("time from the leg's start to reached (s)")
    ax.set_ylabel("runs")
    ax.legend(fontsize=7)
    ax = axes[1]
    counts = [s["classes"][c] for c in CLASSES]
    ax.bar(range(len(CLASSES)), counts, color=["tab:green"] + ["tab:red"] * (len(CLASSES) - 1))
    ax.set_xticks(range(len(CLASSES)), CLASSES, rotation=30, fontsize=7)
    ax.set_ylabel("runs")
    ax.set_title("how each run ended", fontsize=9)
    fig.suptitle(f"{s['scenario']}: {100 * s['success_rate']:.1f} % of {s['runs']} routes "
                 f"{' -> '.join(s['route'])} complete", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

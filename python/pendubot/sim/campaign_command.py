"""`pendubot campaign`: a scenario's runs on Dask, then its outputs; and `--replay`.

cmd_campaign checks the options, then calls one of the two pipelines, I/O at this edge only:
    run_scenario(...)   scenario + configuration + built pdb_campaign -> DIR (campaign_report)
    replay(...)         DIR + run index -> that run's C trace, its Python twin, the gap, figures
"""
from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

from pendubot_codegen.config import ConfigError

from pendubot.command_common import generated_lib, load_design

from . import campaign_report as R
from .campaign import CampaignToolError, campaign_exe, check_specs
from .campaign_report import markdown_table, table_lines
from .campaign_dask import run_campaign
from .replay import compare, fig_run, reference_run, trace_run
from .rig import draw_run, reference_angles
from .simulate import json_safe
from .scenario import Scenario, load_scenario

INJECT_KINDS = ("crash", "hang", "nonfinite")


def parse_inject(items, runs: int) -> dict:
    """--inject I:KIND (repeatable) -> {I: KIND}: faults to check the tool records them."""
    out = {}
    for it in items or []:
        idx, _, kind = it.partition(":")
        if not idx.isdigit() or kind not in INJECT_KINDS or int(idx) >= runs:
            raise ConfigError(f"--inject = {it!r}: must be I:KIND with 0 <= I < {runs} and "
                              f"KIND one of {', '.join(INJECT_KINDS)}")
        out[int(idx)] = kind
    return out


def check_exe(exe: Path, design_hash: str) -> None:
    if not exe.is_file():
        raise ConfigError(f"{exe}: no pdb_campaign there (run `pendubot build`)")
    try:
        got = subprocess.run([str(exe), "--hash"], capture_output=True, text=True,
                             timeout=30).stdout.strip()
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise ConfigError(f"{exe}: does not answer --hash ({exc}): rebuild (pendubot build)") from None
    if got != design_hash:
        raise ConfigError(f"{exe} was built for design {got[:12]}..., not {design_hash[:12]}...: "
                          "rebuild (pendubot build)")


def check_out_dir(out: Path) -> None:
    """--out must be (or become) a writable folder: said before any run starts."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out = {str(out)!r}: is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out = {str(out)!r}: cannot make the folder ({exc.strerror})") from None
    if not os.access(out, os.W_OK):
        raise ConfigError(f"--out = {str(out)!r}: not writable")


def run_scenario(sc: Scenario, design, exe: Path, design_hash: str, out: Path, runs=None,
                 workers=None, scheduler=None, chunk=None, inject=None, csv=False,
                 progress=True, worst=3, generated: Path | None = None) -> dict:
    cfg = design.config
    check_exe(exe, design_hash)
    check_out_dir(out)
    runs = runs or sc.campaign.runs
    try:   # the first runs through the C's own check: a value it refuses is bad input
        check_specs(exe, [draw_run(sc, cfg, i) for i in range(min(runs, 20))])
    except CampaignToolError as exc:
        raise ConfigError(f"scenario {sc.source}: the C rig refuses it: {exc}") from None
    res = run_campaign(sc, cfg, exe, runs, workers, scheduler, chunk, inject, progress)
    # Ctrl-C waits while the results are written (it is taken right after)
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        return _write_outputs(sc, design, exe, design_hash, out, runs, res, csv, worst, generated)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)


def _write_outputs(sc, design, exe, design_hash, out, runs, res, csv, worst, generated) -> dict:
    cfg = design.config
    for stale in ("runs.csv", "replay", "worst_runs"):   # of an earlier campaign in this folder
        path = out / stale
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()
    enc = sc.measurement.counts.v if sc.measurement.kind == "encoder" else None
    summary = R.summarize(res.rows, sc, runs, res.interrupted, enc)
    R.write_table(res.rows, out, csv)
    R.write_json(json_safe(summary), out / "summary.json")
    R.write_json({"config": str(Path(cfg.source).resolve()), "design_hash": design_hash,
                  "generated": str(generated.resolve()) if generated else None,
                  "scenario": sc.source, "runs": runs,
                  # a run is bit-identical where these are the same (numpy's Generator
                  # streams and libm's functions may change between versions)
                  "versions": _versions()}, out / "campaign.json")
    if Path(sc.source).is_file():
        shutil.copyfile(sc.source, out / "scenario.toml")
    R.write_json({"wall_s": res.wall_s, "workers": res.workers, "where": res.where,
                  "runs_per_s": len(res.rows) / res.wall_s if res.wall_s > 0 else None,
                  "failed_tasks": res.failed_tasks}, out / "timing.json")
    figures = []
    if res.rows:
        title = f"{sc.name}: {summary['successes']}/{summary['runs']} succeeded"
        R.success_map(res.rows, sc.report.map.v, cfg.plant, out / "success_map.png", title)
        R.histograms(res.rows, out / "switch_settling.png", title)
        figures = ["success_map.png", "switch_settling.png"]
        wdir = out / "worst_runs"
        for i in R.worst_runs(res.rows, worst):
            wdir.mkdir(exist_ok=True)
            spec = draw_run(sc, cfg, i)
            row, tr = trace_run(exe, spec)
            fig_run(tr, wdir / f"run_{i}.png", f"{sc.name} run {i}: {row['class']}",
                    reference_angles(cfg))
            figures.append(f"worst_runs/run_{i}.png")
    summary["timing"] = {"wall_s": res.wall_s, "workers": res.workers,
                         "runs_per_s": len(res.rows) / res.wall_s if res.wall_s > 0 else None}
    summary["figures"] = figures
    return summary


def replay(out: Path, index: int, design, exe: Path, design_hash: str, dest: Path | None = None) -> dict:
    """Run `index` of the campaign in `out` again, in C and in Python; figures and gaps."""
    meta_path = out / "campaign.json"
    if not meta_path.is_file() or not (out / "scenario.toml").is_file():
        raise ConfigError(f"--replay = {str(out)!r}: not a campaign folder (no campaign.json "
                          "and scenario.toml)")
    meta = json.loads(meta_path.read_text())
    if meta["design_hash"] != design_hash:
        raise ConfigError(f"--replay = {str(out)!r}: that campaign ran design "
                          f"{meta['design_hash'][:12]}..., this configuration gives "
                          f"{design_hash[:12]}...: pass --config {meta['config']}")
    if not 0 <= index < meta["runs"]:
        raise ConfigError(f"--run = {index!r}: that campaign has runs 0..{meta['runs'] - 1}")
    sc = load_scenario(out / "scenario.toml")
    check_exe(exe, design_hash)
    dest = dest or out / "replay"
    dest.mkdir(parents=True, exist_ok=True)
    spec = draw_run(sc, design.config, index)
    row, ctr = trace_run(exe, spec, dest / f"run_{index}_c.csv")
    pym, pytr = reference_run(spec, design)
    gap = compare(ctr, pytr, design.config.mpc.T)
    q_ref = reference_angles(design.config)
    fig_run(ctr, dest / f"run_{index}_c.png", f"{sc.name} run {index} (C): {row['class']}", q_ref)
    fig_run(pytr, dest / f"run_{index}_python.png", f"{sc.name} run {index} (Python): {pym['class']}",
            q_ref)
    res = {"index": index, "c": row, "python": {k: pym[k] for k in ("class", "switch_time", "catches", "falls")},
           "gap": gap, "spec": spec.line()}
    R.write_json(json_safe(res), dest / f"run_{index}.json")
    return res


def _versions() -> dict:
    import platform

    import numpy as np
    return {"numpy": np.__version__, "python": platform.python_version(),
            "libc": " ".join(platform.libc_ver()), "machine": platform.machine()}


def written_lines(s: dict, out: Path, csv: bool) -> list[str]:
    t = s["timing"]
    return [f"  wall {t['wall_s']:.1f} s on {t['workers']} workers: {t['runs_per_s']:.1f} runs/s",
            f"wrote {out}/runs.parquet{', runs.csv' if csv else ''}, summary.json, timing.json, "
            + ", ".join(s["figures"])]


def replay_lines(r: dict, dest: Path) -> list[str]:
    g, i = r["gap"], r["index"]

    def t(v):
        return "never" if v is None or not math.isfinite(v) else f"{v:.2f} s"
    return [f"run {i}: C {r['c']['class']}, Python {r['python']['class']}; first switch "
            f"{t(r['c']['switch_time'])} (C), {t(r['python']['switch_time'])} (Python)",
            f"first {g['seconds']:.2f} s: max gap state {g['state_gap']:.1e}, measurement "
            f"{g['measurement_gap']:.1e}, torque {g['torque_gap']:.1e} "
            f"({'within' if g['ok'] else 'ABOVE'} 1e-9)"
            + (f"; the two part by more than 1e-9 at {g['parted_at_s']:.2f} s" if g["parted_at_s"] else
               "; they agree to the end"),
            f"spec   {r['spec']}",
            f"wrote  {dest}/run_{i}_c.png, run_{i}_python.png, run_{i}_c.csv, run_{i}.json"]


def cmd_campaign(args) -> int:
    if args.replay and args.run is None:
        raise ConfigError("--replay needs --run I (the run's index)")
    if args.run is not None and not args.replay:
        raise ConfigError(f"--run = {args.run!r}: only with --replay DIR")
    if args.replay and args.scenario:
        raise ConfigError("--replay takes the scenario from its folder: drop --scenario")
    if not 0.0 <= args.require <= 1.0:
        raise ConfigError(f"--require = {args.require!r}: must be a rate in [0, 1]")
    if args.table and not Path(args.table).resolve().parent.is_dir():
        raise ConfigError(f"--table = {args.table!r}: its folder does not exist")
    if not args.replay and not args.scenario:
        raise ConfigError("--scenario FILE is needed (the library: configs/campaigns/*.toml)")
    if args.scenario:   # a RealAIGym benchmark file runs their plant and loop instead
        from pendubot.integrations.dfki_command import cmd_dfki_campaign, split_scenarios
        dfki, ours = split_scenarios(args.scenario)
        if dfki and ours:
            raise ConfigError(f"--scenario: {dfki[0]} is a DFKI benchmark, {ours[0]} a campaign "
                              "scenario: run them apart")
        if dfki:
            return cmd_dfki_campaign(args, dfki)
    # every scenario and number checked before anything is built or run
    scenarios = [load_scenario(f) for f in (args.scenario or [])]
    routes = [sc for sc in scenarios if sc.is_route]
    if routes:   # the NMPC moving the rig between equilibria (nmpc/route_campaign.py)
        if len(routes) != len(scenarios):
            other = next(sc for sc in scenarios if not sc.is_route)
            raise ConfigError(f"--scenario: {routes[0].source} is a route scenario, {other.source} "
                              "not: run them apart")
        from pendubot.nmpc.route_campaign_command import cmd_route_campaign
        return cmd_route_campaign(args, routes)
    if getattr(args, "supervisor", None):
        raise ConfigError(f"--supervisor {args.supervisor}: for route scenarios (a [route] "
                          "table; configs/campaigns/route*.toml) and DFKI boards only")
    if args.workers is not None and not 1 <= args.workers <= 256:
        raise ConfigError(f"--workers = {args.workers!r}: must be in [1, 256]")
    if args.chunk is not None and not 1 <= args.chunk <= 100_000:
        raise ConfigError(f"--chunk = {args.chunk!r}: must be in [1, 100000]")
    if args.runs is not None and not 1 <= args.runs <= 10_000_000:
        raise ConfigError(f"--runs = {args.runs!r}: must be in [1, 10000000]")
    worst = 3 if args.worst is None else args.worst
    if worst < 0:
        raise ConfigError(f"--worst = {worst!r}: must be >= 0")
    if len(scenarios) > 1 and args.inject:
        raise ConfigError("--inject works with one --scenario")
    injects = [parse_inject(args.inject, args.runs or sc.campaign.runs) for sc in scenarios]
    cfg, d = load_design(args)
    generated = Path(args.generated)
    lib, have = generated_lib(d, generated)
    exe = campaign_exe(lib)
    if args.replay:
        dest = Path(args.out) if args.out else Path(args.replay) / "replay"
        r = replay(Path(args.replay), args.run, d, exe, have, dest)
        for line in replay_lines(r, dest):
            print(line)
        g = r["gap"]
        return 0 if g["ok"] else 1
    summaries, worst_rate = [], 1.0
    for sc, inject in zip(scenarios, injects):
        runs = args.runs if args.runs is not None else sc.campaign.runs
        base = Path(args.out or "out/campaign")
        out = base if (args.out and len(scenarios) == 1) else base / sc.name
        s = run_scenario(sc, d, exe, have, out, runs, args.workers, args.scheduler, args.chunk,
                         inject, args.csv, not args.no_progress, worst, generated)
        for line in table_lines(s) + written_lines(s, out, args.csv):
            print(line)
        summaries.append(s)
        worst_rate = min(worst_rate, s["success_rate"])
        if s["interrupted"]:
            print("interrupted: the runs that finished are kept", file=sys.stderr)
            return 130
    if len(summaries) > 1 or args.table:
        table = markdown_table(summaries)
        print()
        print("\n".join(table))
        if args.table:
            Path(args.table).write_text("\n".join(table) + "\n", encoding="utf-8")
            print(f"wrote {args.table}")
    return 0 if worst_rate >= args.require else 1

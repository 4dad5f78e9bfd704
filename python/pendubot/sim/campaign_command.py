"""`pendubot campaign`: a scenario's runs on Dask, then its outputs; and `--replay`.

The two pipelines the CLI calls, I/O at this edge only:
    run_scenario(...)   scenario + configuration + built pdb_campaign -> DIR (campaign_report)
    replay(...)         DIR + run index -> that run's C trace, its Python twin, the gap, figures
"""
from __future__ import annotations

import json
import math
import shutil
import subprocess
from pathlib import Path

from pendubot_codegen.config import ConfigError

from . import campaign_report as R
from .campaign_dask import run_campaign
from .replay import compare, fig_run, reference_run, trace_run
from .rig import draw_run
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
    got = subprocess.run([str(exe), "--hash"], capture_output=True, text=True, timeout=30).stdout.strip()
    if got != design_hash:
        raise ConfigError(f"{exe} was built for design {got[:12]}..., not {design_hash[:12]}...: "
                          "rebuild (pendubot build)")


def run_scenario(sc: Scenario, design, exe: Path, design_hash: str, out: Path, runs=None,
                 workers=None, scheduler=None, chunk=None, inject=None, csv=False,
                 progress=True, worst=3, generated: Path | None = None) -> dict:
    cfg = design.config
    check_exe(exe, design_hash)
    out.mkdir(parents=True, exist_ok=True)
    runs = runs or sc.campaign.runs
    res = run_campaign(sc, cfg, exe, runs, workers, scheduler, chunk, inject, progress)
    enc = sc.measurement.counts.v if sc.measurement.kind == "encoder" else None
    summary = R.summarize(res.rows, sc, runs, res.interrupted, enc)
    R.write_table(res.rows, out, csv)
    R.write_json(_finite(summary), out / "summary.json")
    R.write_json({"config": str(Path(cfg.source).resolve()), "design_hash": design_hash,
                  "generated": str(generated.resolve()) if generated else None,
                  "scenario": sc.source, "runs": runs}, out / "campaign.json")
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
        if wdir.is_dir():
            shutil.rmtree(wdir)
        for i in R.worst_runs(res.rows, worst):
            wdir.mkdir(exist_ok=True)
            spec = draw_run(sc, cfg, i)
            row, tr = trace_run(exe, spec)
            fig_run(tr, wdir / f"run_{i}.png", f"{sc.name} run {i}: {row['class']}")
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
    fig_run(ctr, dest / f"run_{index}_c.png", f"{sc.name} run {index} (C): {row['class']}")
    fig_run(pytr, dest / f"run_{index}_python.png", f"{sc.name} run {index} (Python): {pym['class']}")
    res = {"index": index, "c": row, "python": {k: pym[k] for k in ("class", "switch_time", "catches", "falls")},
           "gap": gap, "spec": spec.line()}
    R.write_json(_finite(res), dest / f"run_{index}.json")
    return res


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


def _finite(obj):
    """JSON has no NaN: unknown figures are null."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj

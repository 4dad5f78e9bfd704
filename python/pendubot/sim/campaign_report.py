"""A campaign's outputs: the runs table, the summary, the printed table, the figures.

    runs.parquet   one row per run (runs.csv too with --csv): index, class, success,
                   every drawn parameter, the figures of the run (campaign.METRIC_COLUMNS)
    summary.json   counts per class, the success rate with its 95 % interval, medians
    timing.json    wall time, workers, throughput (apart: it differs from run to run)
    scenario.toml  the scenario file as it was read
    success_map.png, switch_settling.png, worst_runs/run_<i>.png

Everything but timing.json is a pure function of (scenario, configuration, runs):
the same for any number of workers or any scheduler.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .campaign import METRIC_COLUMNS
from .rig import CLASSES
from .scenario import DRAWN_COLUMNS, SPREAD_PARAMS, Scenario
from .simulate import write_json  # noqa: F401  (the outputs' one JSON writer, R.write_json)

COLUMNS = ("index", "class", "success") + DRAWN_COLUMNS + METRIC_COLUMNS + ("message",)


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The 95 % Wilson score interval of a rate k/n (honest at 0 % and 100 %)."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


COUNT_8000 = 2 * math.pi / 8000   # rad: one count of the paper rig's encoders


def _stats(values) -> dict | None:
    v = np.array([x for x in values if isinstance(x, (int, float)) and math.isfinite(x)], float)
    if v.size == 0:
        return None
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "max": float(v.max()), "min": float(v.min())}


def summarize(rows: list[dict], sc: Scenario, requested: int, interrupted: bool,
              encoder_counts=None) -> dict:
    n = len(rows)
    ok = [r for r in rows if r["success"]]
    counts = {c: sum(r["class"] == c for r in rows) for c in CLASSES}
    lo, hi = wilson(len(ok), n)
    s = {
        "scenario": sc.name, "runs": n, "requested": requested, "complete": n == requested,
        "interrupted": interrupted, "successes": len(ok),
        "success_rate": len(ok) / n if n else 0.0, "success_rate_95": [lo, hi],
        "classes": counts,
        "switch_time_s": _stats(r["switch_time"] for r in rows),   # every run that switched
        "settling_time_s": _stats(r["settling_time"] for r in ok),
        "steady_rms_q1_rad": _stats(r["rms_err_q1"] for r in ok),
        "steady_rms_q2_rad": _stats(r["rms_err_q2"] for r in ok),
        "steady_p2p_q1_rad": _stats(r["p2p_err_q1"] for r in ok),
        "steady_p2p_q2_rad": _stats(r["p2p_err_q2"] for r in ok),
        # successes whose steady window swings by more than +-2 counts (8000/rev) in
        # either angle: the issue's "limit cycle above 2 counts", which the class
        # limit_cycle (beyond the success tolerance) does not count
        "cycling_over_2_counts": sum(max(r["p2p_err_q1"], r["p2p_err_q2"]) / 2 > 2 * COUNT_8000
                                     for r in ok),
        "chatter_Nm": _stats(r["chatter"] for r in ok),
        "kick_recovery_s": _stats(r["kick_recovery"] for r in rows),
        "max_abs_u_Nm": max((r["max_abs_u"] for r in rows if math.isfinite(r["max_abs_u"])), default=None),
        "qp_iter_max": max((r["qp_iter_max"] for r in rows), default=None),
        # glitches of the encoder angles injected, and falls within 0.5 s after a
        # single-sample one (a jump or a non-finite sample): "no fall caused by a bad sample"
        "glitches": sum(max(r.get("glitches", 0), 0) for r in rows),
        "glitch_falls": sum(max(r.get("glitch_falls", 0), 0) for r in rows),
        "failed_runs": {c: [r["index"] for r in rows if r["class"] == c][:20]
                        for c in CLASSES if c != "success" and counts[c]},
    }
    if encoder_counts:
        res = 2 * math.pi / max(encoder_counts)
        s["encoder_count_rad"] = res
    return s


def table_lines(s: dict) -> list[str]:
    lo, hi = s["success_rate_95"]
    out = [f"scenario {s['scenario']}: {s['successes']}/{s['runs']} runs succeeded "
           f"({100 * s['success_rate']:.1f} %, 95 % interval {100 * lo:.1f}-{100 * hi:.1f} %)"
           + ("" if s["complete"] else f"  [{s['runs']} of {s['requested']} requested: interrupted]")]
    out.append("  class            runs")
    for c, k in s["classes"].items():
        if k:
            out.append(f"  {c:<16} {k:>5}")

    def st(key, unit, scale=1.0, fmt=".3g"):
        v = s.get(key)
        if v:
            out.append(f"  {key:<18} median {v['median'] * scale:{fmt}} {unit}, "
                       f"95 % {v['p95'] * scale:{fmt}}, max {v['max'] * scale:{fmt}}")
    st("switch_time_s", "s", fmt=".2f")   # over the runs that switched; the rest: successes
    st("settling_time_s", "s", fmt=".2f")
    st("steady_rms_q1_rad", "rad")
    st("steady_rms_q2_rad", "rad")
    st("chatter_Nm", "N m")
    st("kick_recovery_s", "s", fmt=".2f")
    if s["max_abs_u_Nm"] is not None:
        out.append(f"  max |u|            {s['max_abs_u_Nm']:.3f} N m;  QP iterations max {s['qp_iter_max']}")
    if s.get("glitches"):
        out.append(f"  glitches           {s['glitches']} injected ({s['glitches'] / max(s['runs'], 1):.1f} "
                   f"a run); falls within 0.5 s after a single-sample glitch: {s['glitch_falls']}")
    for c, idx in s["failed_runs"].items():
        out.append(f"  {c} runs: {', '.join(map(str, idx))}{' ...' if s['classes'][c] > len(idx) else ''}")
    return out


def write_table(rows: list[dict], out: Path, csv: bool = False) -> list[Path]:
    import pyarrow as pa
    import pyarrow.parquet as pq
    cols = {c: [r.get(c) for r in rows] for c in COLUMNS}
    table = pa.table(cols)
    paths = [out / "runs.parquet"]
    # no statistics, a fixed writer: the file is a function of the rows alone
    pq.write_table(table, paths[0], compression="zstd", write_statistics=False)
    if csv:
        import pyarrow.csv as pcsv
        paths.append(out / "runs.csv")
        pcsv.write_csv(table, paths[1])
    return paths


def read_table(path: Path) -> list[dict]:
    import pyarrow.parquet as pq
    return pq.read_table(path).to_pylist()





# --- figures -------------------------------------------------------------------

def _axis(name: str, rows: list[dict], design_plant) -> tuple[np.ndarray, str]:
    v = np.array([r[name] for r in rows], float)
    if name in SPREAD_PARAMS and getattr(design_plant, name) > 0:
        return v / getattr(design_plant, name) - 1.0, f"{name} / design - 1"
    return v, name


def success_map(rows: list[dict], names: tuple, design_plant, path: Path, title: str) -> None:
    """The success rate over two drawn parameters: binned rate (colour), every failed
    run marked."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    x, xl = _axis(names[0], rows, design_plant)
    y, yl = _axis(names[1], rows, design_plant)
    ok = np.array([r["success"] for r in rows], bool)
    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    nb = 8
    if np.ptp(x) > 0 and np.ptp(y) > 0:
        xe = np.linspace(x.min(), x.max(), nb + 1)
        ye = np.linspace(y.min(), y.max(), nb + 1)
        tot, _, _ = np.histogram2d(x, y, [xe, ye])
        good, _, _ = np.histogram2d(x[ok], y[ok], [xe, ye])
        rate = np.where(tot > 0, good / np.maximum(tot, 1), np.nan)
        im = ax.pcolormesh(xe, ye, 100 * rate.T, cmap="RdYlGn", vmin=0, vmax=100, shading="flat")
        fig.colorbar(im, ax=ax, label="success rate in the cell [%]")
    ax.scatter(x[~ok], y[~ok], s=10, c="k", marker="x", lw=0.8,
               label=f"failed run ({int((~ok).sum())} of {len(ok)})")
    ax.set_xlabel(xl)
    ax.set_ylabel(yl)
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def histograms(rows: list[dict], path: Path, title: str) -> None:
    """First switch time of every run that switched, and settling time of the successes."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    sw = np.array([r["switch_time"] for r in rows if math.isfinite(r["switch_time"])], float)
    se = np.array([r["settling_time"] for r in rows if r["success"]], float)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for ax, v, lab, col in ((axes[0], sw, "first switch to balancing [s]", "tab:blue"),
                            (axes[1], se, "settling time (success runs) [s]", "tab:green")):
        if v.size:
            ax.hist(v, bins=40, color=col, alpha=0.8, label=f"{v.size} runs")
            ax.axvline(np.median(v), color="k", lw=1, ls="--", label=f"median {np.median(v):.2f} s")
            ax.legend(fontsize=8)
        ax.set_xlabel(lab)
        ax.set_ylabel("runs")
        ax.grid(alpha=0.3)
    axes[0].set_title(title, fontsize=10, loc="left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def worst_runs(rows: list[dict], k: int = 3) -> list[int]:
    """The runs worth a look: one of each failure class first, then the worst steady error."""
    picked = []
    for c in CLASSES[1:]:
        for r in rows:
            if r["class"] == c and r["class"] not in ("crashed", "hung"):
                picked.append(r["index"])
                break
    rest = sorted((r for r in rows if r["index"] not in picked and r["class"] not in ("crashed", "hung")),
                  key=lambda r: (r["success"], -(r["max_err_q2"] if math.isfinite(r["max_err_q2"]) else 0)))
    picked += [r["index"] for r in rest]
    return picked[:k]


def markdown_table(summaries: list[dict]) -> list[str]:
    """The README's campaign table: one row per scenario summary."""
    def med(s, key, fmt):
        v = s.get(key)
        return format(v["median"], fmt) if v else "-"

    def p95c(s, key):
        v = s.get(key)
        return format(v["p95"] / COUNT_8000, ".1f") if v else "-"
    out = ["| scenario | runs | success (95 % interval) | never switched | fell | caught late "
           "| limit cycle | not settled | other | first switch s (median, runs that switched) "
           "| settling s (median, successes) | steady RMS q2 rad (median, successes) "
           "| chatter N m (median, successes) | steady peak-to-peak q1 / q2, counts (95th "
           "percentile, successes) | successes cycling over +-2 counts | runs/s |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in summaries:
        c = s["classes"]
        lo, hi = s["success_rate_95"]
        other = c["nonfinite"] + c["crashed"] + c["hung"]
        rate = s.get("timing", {}).get("runs_per_s")
        out.append(
            f"| `{s['scenario']}` | {s['runs']} | **{100 * s['success_rate']:.1f} %** "
            f"({100 * lo:.1f}-{100 * hi:.1f}) | {c['never_switched']} | {c['fell']} "
            f"| {c['caught_late']} | {c['limit_cycle']} | {c['not_settled']} | {other} "
            f"| {med(s, 'switch_time_s', '.2f')} | {med(s, 'settling_time_s', '.2f')} "
            f"| {med(s, 'steady_rms_q2_rad', '.1e')} | {med(s, 'chatter_Nm', '.1e')} "
            f"| {p95c(s, 'steady_p2p_q1_rad')} / {p95c(s, 'steady_p2p_q2_rad')} "
            f"| {s.get('cycling_over_2_counts', '-')} "
            f"| {f'{rate:.0f}' if rate else '-'} |")
    return out

"""`pendubot bench`: how long the generated C controller takes, and how much memory.

The C step is timed inside C (pdb_replay, CLOCK_MONOTONIC around each pdb_step),
over the measured states of the configured closed-loop scenario, repeated until
at least `min_steps` steps; no ctypes overhead is in the figures. The Python
reference is timed over the same states for comparison. Figures only; nothing
here asserts a time (the machines are shared and noisy).
"""
from __future__ import annotations

import math
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

from pendubot_codegen.design import Design

from . import supervisor
from .controller import Controller
from .verify import replay_run, state_lines


def stats_us(ns) -> dict:
    """median, p99, max (and count) of step times given in ns, in µs."""
    a = np.asarray(ns, float) / 1e3
    if a.size == 0:
        return dict(n=0, median=None, p99=None, max=None)
    return dict(n=int(a.size), median=float(np.median(a)), p99=float(np.percentile(a, 99)),
                max=float(a.max()))


def c_step_figures(replay_exe: Path, traj, min_steps: int = 10_000) -> dict:
    K = len(traj.u)
    repeat = max(1, math.ceil(min_steps / K))
    rows, _ = replay_run(replay_exe, state_lines(traj.x[:K]), extra_args=("--repeat", str(repeat)))
    bal = rows[:, 1] == supervisor.BALANCING
    qp = bal & (rows[:, 4] == 0)          # balancing steps that ran the solver
    it = rows[qp, 3]
    return dict(
        repeat=repeat, steps=int(rows.shape[0]),
        c_step_us=dict(balancing=stats_us(rows[bal, 6]), swingup=stats_us(rows[~bal, 6]),
                       balancing_qp_only=stats_us(rows[qp, 6])),
        qp_iterations=dict(median=float(np.median(it)) if it.size else 0.0,
                           max=int(it.max()) if it.size else 0, solves=int(it.size)),
        shortcut_fraction=float(np.count_nonzero(bal & (rows[:, 4] == 1)) / max(1, np.count_nonzero(bal))),
        torque_gap_vs_python=float(np.abs(rows[:K, 0] - traj.u).max()),
    )


def python_step_figures(design: Design, traj, repeat: int = 3) -> dict:
    ctrl = Controller(design)
    K = len(traj.u)
    ns = {supervisor.SWINGUP: [], supervisor.BALANCING: []}
    for _ in range(repeat):
        ctrl.reset()
        for k in range(K):
            t0 = time.perf_counter_ns()
            r = ctrl.step(traj.x[k])
            ns[r.mode].append(time.perf_counter_ns() - t0)
    allns = ns[supervisor.SWINGUP] + ns[supervisor.BALANCING]
    return dict(median=stats_us(allns)["median"], balancing=stats_us(ns[supervisor.BALANCING]),
                swingup=stats_us(ns[supervisor.SWINGUP]))


def model_figures(replay_exe: Path, n: int = 100_000) -> dict:
    p = subprocess.run([str(replay_exe), "--model-bench", str(n)], stdin=subprocess.DEVNULL,
                       capture_output=True, text=True, check=True)
    out = {}
    for line in p.stdout.splitlines():
        if line.startswith("model "):
            _, name, med, p99, mx = line.split()
            out[name] = dict(median=int(med) / 1e3, p99=int(p99) / 1e3, max=int(mx) / 1e3)
    return out


def _group(obj: Path) -> str:
    name = obj.name
    if name.startswith("pdb_workspace"):
        return "solver_workspace"
    if "pdb_osqp" in str(obj):
        return "solver_code"
    if name.startswith("pdb_data"):
        return "controller_data"
    if name.startswith("pdb_model"):
        return "model"
    return "runtime"


def memory_figures(build_dir: Path, ws_size: int) -> dict:
    """Static bytes by part and kind (const / mutable) from the symbol table, and
    the per-instance workspace (sizeof pdb_ws_t)."""
    objs = sorted(p for p in build_dir.rglob("*.o")
                  if any(t in str(p) for t in ("pdb_osqp", "pdb_model", "pdb_runtime")))
    p = subprocess.run(["nm", "-S", "--defined-only", *map(str, objs)], capture_output=True,
                       text=True, check=True)
    parts: dict[str, dict[str, int]] = {}
    current = None
    for line in p.stdout.splitlines():
        if line.endswith(":"):
            current = _group(Path(line[:-1]))
            parts.setdefault(current, {"const": 0, "mutable": 0})
            continue
        f = line.split()
        if len(f) != 4 or current is None:
            continue
        size, kind = int(f[1], 16), f[2].lower()
        if kind == "r":
            parts[current]["const"] += size
        elif kind in ("d", "b"):
            parts[current]["mutable"] += size
    mutable = sum(v["mutable"] for v in parts.values())
    const = sum(v["const"] for v in parts.values())
    return dict(per_instance=ws_size, static_mutable=mutable, static_const=const,
                by_part=parts, workspace_bytes=ws_size + mutable)


def machine() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def run_bench(design: Design, lib: Path, traj, min_steps: int = 10_000) -> dict:
    from .cbinding import load_library
    exe = lib.parent / "pdb_replay"
    res = c_step_figures(exe, traj, min_steps)
    res["python_step_us"] = python_step_figures(design, traj)
    res["model_function_us"] = model_figures(exe)
    mem = memory_figures(lib.parent, int(load_library(lib).pdb_ws_size()))
    res["workspace_bytes"] = mem.pop("workspace_bytes")
    res["memory_bytes"] = mem
    res["machine"] = machine()
    res["scenario"] = dict(steps=len(traj.u), duration_s=len(traj.u) * design.config.mpc.T)
    return res


def table_lines(b: dict) -> list[str]:
    def row(name, s):
        if not s or s.get("n", 1) == 0 or s.get("median") is None:
            return f"{name:<34} {'-':>9} {'-':>9} {'-':>9}"
        n = f"  ({s['n']} steps)" if "n" in s else ""
        return f"{name:<34} {s['median']:9.2f} {s['p99']:9.2f} {s['max']:9.2f}{n}"
    c = b["c_step_us"]
    lines = [f"machine: {b['machine']}; scenario {b['scenario']['steps']} steps x {b['repeat']}",
             f"{'step time, µs':<34} {'median':>9} {'p99':>9} {'max':>9}",
             row("C step, balancing", c["balancing"]),
             row("C step, balancing, QP solved", c["balancing_qp_only"]),
             row("C step, swing-up", c["swingup"]),
             row("Python step, balancing", b["python_step_us"]["balancing"]),
             row("Python step, swing-up", b["python_step_us"]["swingup"])]
    for name, s in b["model_function_us"].items():
        lines.append(row(f"C {name}", s))
    q = b["qp_iterations"]
    m = b["memory_bytes"]
    lines += [f"QP iterations: median {q['median']:g}, max {q['max']} over {q['solves']} solves; "
              f"f = 0 shortcut on {100 * b['shortcut_fraction']:.2f} % of balancing steps",
              f"memory: per instance {m['per_instance']} B (pdb_ws_t), static mutable "
              f"{m['static_mutable']} B, static const {m['static_const']} B; "
              f"workspace_bytes = {b['workspace_bytes']}"]
    return lines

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

from pendubot.reference import supervisor
from pendubot.reference.controller import Controller
from pendubot.cside.verify import replay_run, state_lines


def stats(values) -> dict:
    """median, p99, max (and count) of some values; None for none."""
    a = np.asarray(values, float)
    if a.size == 0:
        return dict(n=0, median=None, p99=None, max=None)
    return dict(n=int(a.size), median=float(np.median(a)), p99=float(np.percentile(a, 99)),
                max=float(a.max()))


def stats_us(ns) -> dict:
    """stats of step times given in ns, in µs."""
    return stats(np.asarray(ns, float) / 1e3)


TIMING_ARGS = ("--warmup", "1", "--lock")   # one untimed pass, memory locked: as on a target


def c_step_figures(replay_exe: Path, traj, min_steps: int = 10_000) -> dict:
    K = len(traj.u)
    repeat = max(1, math.ceil(min_steps / K))
    rows, _ = replay_run(replay_exe, state_lines(traj.x[:K]),
                         extra_args=("--repeat", str(repeat), *TIMING_ARGS))
    bal = rows[:, 1] == supervisor.BALANCING
    qp = bal & (rows[:, 4] == 0)          # balancing steps that ran the solver
    it = rows[qp, 3]
    # each step's best of the repeats: the step's own cost without what the machine
    # added (the repeats see the same states, so the same work)
    best = rows[:, 6].reshape(repeat, K).min(axis=0)
    bal1 = bal[:K]
    return dict(
        repeat=repeat, steps=int(rows.shape[0]),
        c_step_us=dict(balancing=stats_us(rows[bal, 6]), swingup=stats_us(rows[~bal, 6]),
                       balancing_qp_only=stats_us(rows[qp, 6]),
                       balancing_best_of_repeats=stats_us(best[bal1]),
                       swingup_best_of_repeats=stats_us(best[~bal1])),
        qp_iterations=dict(median=float(np.median(it)) if it.size else 0.0,
                           max=int(it.max()) if it.size else 0, solves=int(it.size)),
        shortcut_fraction=float(np.count_nonzero(bal & (rows[:, 4] == 1)) / max(1, np.count_nonzero(bal))),
        torque_gap_vs_python=float(np.abs(rows[:K, 0] - traj.u).max()),
        step_us_first_run=(rows[:K, 6] / 1e3).tolist(),
    )


#: A hard knock for timing the supervisor: the pendulum spinning at 12 rad/s near upright,
#: so that one 8 s run of the default goes through the brake, the plan and the catch.
RECOVERY_START = (-math.pi / 2 + 0.5, 2.0, math.pi + 0.3, 12.0)


def c_recovery_figures(replay_exe: Path, design: Design, min_steps: int = 10_000) -> dict:
    """The C step per supervisor mode (each step's best of the repeats) on a recovery
    from RECOVERY_START: the brake, the swing-up (plan or energy law) and balancing."""
    from pendubot.sim.simulate import simulate
    traj = simulate(design.config, Controller(design), np.array(RECOVERY_START), 8.0)
    K = len(traj.u)
    repeat = max(1, math.ceil(min_steps / K))
    rows, _ = replay_run(replay_exe, state_lines(traj.x[:K]),
                         extra_args=("--repeat", str(repeat), *TIMING_ARGS))
    best = rows[:, 6].reshape(repeat, K).min(axis=0)
    mode = rows[:K, 1].astype(int)
    return dict(steps=K, repeat=repeat, start=list(RECOVERY_START),
                modes_equal_python=bool(np.array_equal(mode, traj.mode)),
                best_of_repeats_us={name: stats_us(best[mode == m])
                                    for m, name in supervisor.MODE_NAMES.items()})


def c_angle_step_figures(replay_exe: Path, angle_run, estimator: str,
                         min_steps: int = 10_000) -> dict:
    """The angle step (estimator, then controller) on the quantized angles of the
    closed loop (verify.reference_angle_run), timed inside C as the state step is."""
    qs, us, _ = angle_run
    K = len(us)
    repeat = max(1, math.ceil(min_steps / K))
    rows, _ = replay_run(replay_exe, [f"angles {float(a)!r} {float(b)!r}" for a, b in qs],
                         extra_args=("--repeat", str(repeat), *TIMING_ARGS))
    bal = rows[:, 1] == supervisor.BALANCING
    best = rows[:, 6].reshape(repeat, K).min(axis=0)
    return dict(estimator=estimator, repeat=repeat,
                balancing=stats_us(rows[bal, 6]), swingup=stats_us(rows[~bal, 6]),
                balancing_best_of_repeats=stats_us(best[bal[:K]]),
                torque_gap_vs_python=float(np.abs(rows[:K, 0] - us).max()))


def case_lines(xs, ups, eps) -> list[str]:
    """pdb_replay input: each case from a cold start in balancing with its history."""
    lines = []
    for x, up, ep in zip(xs, ups, eps):
        lines += ["reset", f"history {supervisor.BALANCING} {float(up)!r} {float(ep)!r}",
                  " ".join(repr(float(v)) for v in x)]
    return lines


def c_random_figures(replay_exe: Path, cases, repeat: int = 3) -> dict:
    """The C step on random cases, each from a cold start (like the hand-over),
    timed `repeat` times; each case's best of them is reported beside the raw times."""
    n = len(cases[0])
    allrows, _ = replay_run(replay_exe, case_lines(*cases),
                            extra_args=("--repeat", str(repeat), *TIMING_ARGS))
    best = allrows[:, 6].reshape(repeat, n).min(axis=0)
    rows = allrows[:n]
    qp = rows[:, 4] == 0
    st = rows[:, 2].astype(int)
    it = rows[qp, 3]
    band = np.arange(rows.shape[0]) % 3     # random_cases cycles through its three bands
    by_band = {name: dict(step_us=stats_us(rows[band == b, 6]),
                          iterations_max=int(rows[(band == b) & qp, 3].max(initial=0)))
               for b, name in enumerate(("near", "far", "edge"))}
    for b, name in enumerate(("near", "far", "edge")):
        by_band[name]["best_of_repeats"] = stats_us(best[band == b])
    return dict(states=int(rows.shape[0]), step_us=stats_us(allrows[:, 6]), by_band=by_band,
                best_of_repeats=stats_us(best), repeat=repeat,
                qp_step_us=stats_us(rows[qp, 6]),
                iterations=dict(median=float(np.median(it)) if it.size else 0.0,
                                max=int(it.max()) if it.size else 0),
                outcomes={name: int(np.count_nonzero(st == code)) for code, name in
                          ((0, "ok"), (2, "qp_max_iter"), (3, "qp_infeasible"),
                           (4, "qp_nonfinite"), (5, "qp_failed"))},
                torques=rows[:, 0])


def random_qps(design: Design, cases, exact) -> list[tuple]:
    """(lo, hi, f*) of the random cases whose QP f = 0 does not solve; f* the exact
    answer (None where the exact solver finds it infeasible)."""
    ref = Controller(design)
    qps = []
    for x, up, ep in zip(*cases):
        ref.set_history(supervisor.BALANCING, up, ep)
        lo, hi = design.qp_bounds(ref.mpc_state(x), up)
        if not (np.all(lo <= 0) and np.all(hi >= 0)):
            qps.append((lo, hi, exact.solve(lo, hi)))
    return qps


def python_qp_figures(design: Design, qps) -> dict:
    """The Python interfaces of OSQP and DAQP on the same QPs (those f = 0 does not solve)."""
    from pendubot.reference.qpsolvers import make_qp
    out = {}
    for backend in ("daqp", "osqp"):
        qp = make_qp(design, backend)
        ns, worst = [], 0.0
        for lo, hi, f_star in qps:
            qp.reset()
            t0 = time.perf_counter_ns()
            res = qp.solve(lo, hi)
            ns.append(time.perf_counter_ns() - t0)
            if res.status == 0 and f_star is not None:
                worst = max(worst, float(np.abs(res.f - f_star).max()))
        out[backend] = dict(solve_us=stats_us(ns), max_error_vs_exact=worst, qps=len(qps))
    return out


def warm_start_floor(design: Design, qps, repeat: int = 3) -> dict:
    """What the best guess of the working set would give DAQP on the feasible
    random-state QPs.

    Each feasible QP is solved cold, then again with DAQP handed its own optimal
    working set (sense flags from the duals): no guess handed to a solve that must
    factor it does better, since DAQP still factors every active row. (Only factors
    kept from an earlier solve with the same working set avoid that, as
    warm_start = "keep" does along a trajectory; a cold start has none.) Infeasible
    QPs are left out: this says nothing about proving infeasibility. Timed through
    the `daqp` package (the vendored version's C core) as update + solve, each the
    best of `repeat`; `call_us` is the same call on a QP with no active row, the
    Python overhead inside both figures."""
    from pendubot.reference.qpsolvers import DaqpQp
    m = design.n_rows
    zeros = np.zeros(m, dtype=np.intc)
    model = DaqpQp(design).new_model(design.lo, design.hi)

    def timed(lo, hi, sense):
        """update + solve, best of `repeat`; sense None keeps the last working set and
        its factors (DAQP's own warm start)"""
        best, out = math.inf, None
        for _ in range(repeat):
            args = dict(bupper=hi.copy(), blower=lo.copy())
            if sense is not None:
                args["sense"] = sense.copy()
            t0 = time.perf_counter_ns()
            model.update(**args)
            out = model.solve()
            best = min(best, time.perf_counter_ns() - t0)
        return best, out

    call_ns, _ = timed(design.lo, design.hi, zeros)
    cold, oracle, kept, active, iters, gap = [], [], [], [], [], 0.0
    for lo, hi, _f in qps:
        t_cold, (x, _fv, flag, info) = timed(lo, hi, zeros)
        if flag != 1:
            continue
        lam = np.asarray(info["lam"], float)
        on = lam != 0.0
        sense = np.where(on, 1, 0).astype(np.intc) | np.where(on & (lam < 0), 2, 0).astype(np.intc)
        t_or, (x2, _fv2, flag2, info2) = timed(lo, hi, sense)
        t_kept, _ = timed(lo, hi, None)      # again: the same working set, its factors kept
        cold.append(t_cold)
        oracle.append(t_or)
        kept.append(t_kept)
        active.append(int(on.sum()))
        iters.append(int(info2["iterations"]))
        gap = max(gap, float(np.abs(np.asarray(x2) - np.asarray(x)).max()) if flag2 == 1 else math.inf)
    active = np.asarray(active)
    hardest = int(np.argmax(active)) if active.size else None
    return dict(qps=int(active.size), rows=m, call_us=call_ns / 1e3, cold_us=stats_us(cold),
                oracle_us=stats_us(oracle), kept_factors_us=stats_us(kept),
                active_rows=dict(median=float(np.median(active)) if active.size else 0.0,
                                 max=int(active.max(initial=0))),
                hardest=None if hardest is None else dict(active_rows=int(active[hardest]),
                                                          cold_us=cold[hardest] / 1e3,
                                                          oracle_us=oracle[hardest] / 1e3,
                                                          kept_factors_us=kept[hardest] / 1e3),
                oracle_iterations_max=max(iters, default=0), oracle_vs_cold_max_gap=gap)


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
    p = subprocess.run([str(replay_exe), "--lock", "--model-bench", str(n)], stdin=subprocess.DEVNULL,
                       capture_output=True, text=True, check=True)
    out = {}
    for line in p.stdout.splitlines():
        if line.startswith("model "):
            _, name, med, p99, mx = line.split()
            out[name] = dict(median=int(med) / 1e3, p99=int(p99) / 1e3, max=int(mx) / 1e3)
    return out


def _group(member: str) -> str:
    """The part of the controller an object of libpdb.a belongs to."""
    if member.startswith(("pdb_workspace", "pdb_qp_")):
        return "solver_workspace"
    if member.startswith("pdb_data"):
        return "controller_data"
    if member.startswith("pdb_model"):
        return "model"
    if member.startswith("pdb_controller"):
        return "runtime"
    return "solver_code"


def memory_figures(build_dir: Path, ws_size: int) -> dict:
    """Static bytes by part and kind (const / mutable) from the symbol table of the
    static library (exactly the objects the controller is linked from), and the
    per-instance workspace (sizeof pdb_ws_t)."""
    p = subprocess.run(["nm", "-S", "--defined-only", str(Path(build_dir) / "libpdb.a")],
                       capture_output=True, text=True, check=True)
    parts: dict[str, dict[str, int]] = {}
    current = None
    for line in p.stdout.splitlines():
        if line.endswith(":"):
            current = _group(line[:-1])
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


def backend_library(design: Design, backend: str, work_dir: Path) -> tuple[Design, Path, str]:
    """The design with the QP backend replaced, generated and built under work_dir."""
    import dataclasses
    import json

    from pendubot_codegen.design import make_design
    from pendubot_codegen.export import generate

    from pendubot.cside.build import build
    cfg = design.config
    # OSQP gets the iteration cap it needs to converge on the random states (4000);
    # DAQP keeps the configured one
    cap = max(cfg.solver.max_iter, 4000) if backend == "osqp" else cfg.solver.max_iter
    if backend == "daqp" and cfg.solver.backend == "riccati":
        cap = max(cap, 400)   # the riccati cap counts interior-point iterations, not DAQP's
    d = make_design(dataclasses.replace(cfg, solver=dataclasses.replace(cfg.solver, backend=backend,
                                                                        max_iter=cap)))
    gen = Path(work_dir) / backend / "generated"
    generate(d, gen)
    lib = build(gen, Path(work_dir) / backend / "build")
    return d, lib, json.loads((gen / "design.json").read_text())["hash"]


def run_bench(design: Design, lib: Path, design_hash: str, traj, work_dir: Path,
              min_steps: int = 10_000, random_n: int = 1000, big_n: int = 100_000,
              seed: int = 0) -> dict:
    """Every figure of `pendubot bench`, both backends measured in this one run."""
    from pendubot.cside.cbinding import load_library
    from pendubot.cside.verify import ExactQp, check_random, random_cases
    default = design.config.solver.backend
    exact = ExactQp(design)
    cases = random_cases(design, random_n, seed)
    res = {"default_backend": default, "backends": {}, "machine": machine(),
           "scenario": dict(steps=len(traj.u), duration_s=len(traj.u) * design.config.mpc.T),
           "random_states_n": random_n, "seed": seed}
    # the structured backend is measured when it is the configuration's (beside the two others)
    for backend in ("daqp", "osqp") + (("riccati",) if default == "riccati" else ()):
        if backend == default:
            d, blib, h = design, lib, design_hash
        else:
            d, blib, h = backend_library(design, backend, work_dir)
        exe = blib.parent / "pdb_replay"
        b = c_step_figures(exe, traj, min_steps)
        rnd = c_random_figures(exe, cases)
        b["random_states"] = rnd["step_us"]
        b["random_states_best_of_repeats"] = rnd["best_of_repeats"]
        b["random_states_qp_only"] = rnd["qp_step_us"]
        b["random_iterations"] = rnd["iterations"]
        b["random_outcomes"] = rnd["outcomes"]
        b["random_states_by_band"] = rnd["by_band"]
        # the C QP solutions against the exact ones: verify's own check, on the same cases
        b["max_error_vs_exact"] = check_random(blib, d, h, n=random_n, seed=seed)["max_solution_gap_vs_exact"]
        b["iteration_cap"] = d.config.solver.max_iter
        b["python_step_us"] = python_step_figures(d, traj)   # the reference on this backend
        if backend == "daqp" and big_n > 0:
            big = c_random_figures(exe, random_cases(design, big_n, seed + 1), repeat=1)
            worst = max(big["iterations"]["max"], b["qp_iterations"]["max"], rnd["iterations"]["max"])
            b["large_set"] = dict(states=big_n, iterations=big["iterations"], outcomes=big["outcomes"],
                                  step_us=big["step_us"], max_iterations_seen=worst,
                                  cap_margin=d.config.solver.max_iter / max(1, worst))
        mem = memory_figures(blib.parent, int(load_library(blib).pdb_ws_size()))
        b["workspace_bytes"] = mem.pop("workspace_bytes")
        b["memory_bytes"] = mem
        res["backends"][backend] = b
    top = res["backends"][default]
    for key in ("c_step_us", "qp_iterations", "shortcut_fraction", "workspace_bytes", "memory_bytes",
                "steps", "repeat", "torque_gap_vs_python"):
        res[key] = top[key]
    res["python_step_us"] = top["python_step_us"]
    qps = random_qps(design, cases, exact)
    res["python_qp_us"] = python_qp_figures(design, qps)
    res["daqp_warm_start_floor"] = warm_start_floor(design, qps)
    res["model_function_us"] = model_figures(lib.parent / "pdb_replay")
    return res


def plot_steps(res: dict, traj, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = np.arange(len(traj.u)) * (res["scenario"]["duration_s"] / len(traj.u))
    fig, ax = plt.subplots(figsize=(9, 3.6))
    # the slower backend first, so the other stays visible on top
    for name, b in sorted(res["backends"].items(), key=lambda kv: -max(kv[1]["step_us_first_run"])):
        ax.semilogy(t, np.maximum(b["step_us_first_run"], 1e-2), lw=0.8, marker=".", ms=2,
                    label=f"C step, {name}")
    bal = np.flatnonzero(traj.mode == supervisor.BALANCING)
    if bal.size:
        ax.axvline(t[bal[0]], color="k", lw=0.6, ls="--", label="switch to balancing")
    ax.set_xlabel("time in the closed-loop scenario, s")
    ax.set_ylabel("step time, µs")
    ax.set_title("generated C controller step time, per sample (first timed pass)")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def table_lines(b: dict) -> list[str]:
    def row(name, s, extra=""):
        if not s or s.get("median") is None:
            return f"{name:<40} {'-':>9} {'-':>9} {'-':>9}"
        n = f"  ({s['n']})" if "n" in s else ""
        return f"{name:<40} {s['median']:9.2f} {s['p99']:9.2f} {s['max']:9.2f}{n}{extra}"
    lines = [f"machine: {b['machine']}; closed-loop scenario {b['scenario']['steps']} steps x "
             f"{b['repeat']}, {b['random_states_n']} random states x 3 (cold start each); "
             f"default backend: {b['default_backend']}",
             f"{'time, µs':<40} {'median':>9} {'p99':>9} {'max':>9}  (samples)"]
    for name, be in b["backends"].items():
        c = be["c_step_us"]
        lines += [row(f"C step [{name}], balancing", c["balancing"]),
                  row("  each step's best of the repeats", c["balancing_best_of_repeats"]),
                  row(f"C step [{name}], balancing, QP solved", c["balancing_qp_only"]),
                  row(f"C step [{name}], swing-up", c["swingup"]),
                  row(f"C step [{name}], random states", be["random_states"]),
                  row("  each state's best of the repeats", be["random_states_best_of_repeats"])]
        for band, v in be["random_states_by_band"].items():
            lines.append(row(f"  {band} band, best of the repeats", v["best_of_repeats"],
                             f"  max iterations {v['iterations_max']}"))
    a = b.get("angle_step")
    if a:
        lines += [row(f"C angle step [{a['estimator']}], balancing", a["balancing"]),
                  row("  each step's best of the repeats", a["balancing_best_of_repeats"]),
                  row(f"C angle step [{a['estimator']}], swing-up", a["swingup"])]
    rv = b.get("recovery")
    if rv:
        for name, v in rv["best_of_repeats_us"].items():
            lines.append(row(f"C step, recovery run: {name}", v, "  best of the repeats"))
    for name, be in b["backends"].items():
        lines += [row(f"Python reference step [{name}], balancing", be["python_step_us"]["balancing"]),
                  row(f"Python reference step [{name}], swing-up", be["python_step_us"]["swingup"])]
    for name, q in b["python_qp_us"].items():
        lines.append(row(f"Python {name} solve, random-state QPs", q["solve_us"]))
    fl = b.get("daqp_warm_start_floor")
    if fl:
        lines += [row("Python daqp, feasible QPs, cold", fl["cold_us"]),
                  row("  the same, handed the optimal working set", fl["oracle_us"]),
                  row("  and again, its factors kept", fl["kept_factors_us"])]
    for name, s in b["model_function_us"].items():
        lines.append(row(f"C {name}", s))
    lines.append("")
    lines.append(f"{'backend':<8} {'closed-loop iters':>18} {'random iters':>13} {'max |f - f*|':>13} "
                 f"{'shortcut':>9} {'workspace B':>12}")
    for name, be in b["backends"].items():
        q, r = be["qp_iterations"], be["random_iterations"]
        lines.append(f"{name:<8} {q['median']:>8g} / {q['max']:<7} {r['median']:>5g} / {r['max']:<5} "
                     f"{be['max_error_vs_exact']:13.1e} {100 * be['shortcut_fraction']:8.2f}% "
                     f"{be['workspace_bytes']:12d}")
        if "large_set" in be:
            ls = be["large_set"]
            lines.append(f"         {ls['states']} more states: iterations median {ls['iterations']['median']:g}, "
                         f"max {ls['iterations']['max']}; largest seen {ls['max_iterations_seen']}, "
                         f"cap {be['iteration_cap']} ({ls['cap_margin']:.0f}x margin); outcomes "
                         + ", ".join(f"{k} {v}" for k, v in ls["outcomes"].items() if v))
    for name, q in b["python_qp_us"].items():
        lines.append(f"Python {name}: max |f - f*| {q['max_error_vs_exact']:.1e} over {q['qps']} QPs")
    if fl and fl["hardest"]:
        h = fl["hardest"]
        its = fl["oracle_iterations_max"]
        lines.append(f"DAQP's floor over {fl['qps']} feasible QPs: handed its own optimal working set "
                     f"it still takes up to {fl['oracle_us']['max']:.0f} µs ({its} iteration"
                     f"{'s' if its != 1 else ''} at most, answers agree to "
                     f"{fl['oracle_vs_cold_max_gap']:.0e}); the QP with the most active rows "
                     f"({h['active_rows']} of {fl['rows']}) {h['oracle_us']:.0f} µs against "
                     f"{h['cold_us']:.0f} µs cold, {h['kept_factors_us']:.0f} µs with the factors kept; "
                     f"Python call {fl['call_us']:.0f} µs")
    m = b["memory_bytes"]
    lines.append(f"memory [{b['default_backend']}]: per instance {m['per_instance']} B (pdb_ws_t), "
                 f"static mutable {m['static_mutable']} B, static const {m['static_const']} B; "
                 f"workspace_bytes = {b['workspace_bytes']}")
    return lines

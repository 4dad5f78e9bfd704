"""`pendubot bench` for controller.kind = "nmpc": the generated NMPC's sample times on this
machine along a closed-loop route (the calls its C made, recorded by cside/nmpc_record.py, and
then a leg on the folder's own constants; replayed by runtime_c/pdb_nmpc_replay.c), best of R
repeats per sample: the feedback, the latency (from the measurement to the torque: the
feedback and what the measurement set off before it, a reset or new weights), the
preparation (before the next sample) and the sample's whole work, with the QP's iterations
and the workspace's size."""
from __future__ import annotations

import ctypes as C
import math
from pathlib import Path

import numpy as np

from pendubot.cside.bench import machine, stats
from pendubot.cside.nmpc_record import SAMPLES, STRESS_N, per_sample, record_route, record_stress

REPO = Path(__file__).resolve().parents[3]
HARNESS = REPO / "runtime_c" / "pdb_nmpc_replay.c"
DP, IP = C.POINTER(C.c_double), C.POINTER(C.c_int)


def build_bench_lib(ocp, generated: Path, build_dir: Path, opt: str = "-O2"):
    """The folder's NMPC with the replay harness, built into build_dir (the folder is left as
    generated)."""
    from pendubot_codegen.nmpc_export import rows_per_stage
    from pendubot.cside.nmpc_cbinding import CNmpcLib, build
    build_dir.mkdir(parents=True, exist_ok=True)
    path = build(generated, out=build_dir / "libpdb_nmpc_bench.so", opt=opt,
                 extra_sources=(str(HARNESS),))
    return CNmpcLib(path, ocp.N, max(max(rows_per_stage(ocp)), 1))


def call_replay(lib, ws, ev, refs, Ps, Ws, u, st, it, t) -> int:
    """pdb_nmpc_replay on these arrays (each table with its row count)."""
    f = lib.lib.pdb_nmpc_replay
    f.argtypes = [C.c_void_p, DP, C.c_int, DP, C.c_int, DP, C.c_int, DP, C.c_int, DP, IP, IP, DP]
    return f(C.cast(ws, C.c_void_p), ev.ctypes.data_as(DP), len(ev), refs.ctypes.data_as(DP),
             len(refs), Ps.ctypes.data_as(DP), len(Ps), Ws.ctypes.data_as(DP), len(Ws),
             u.ctypes.data_as(DP), st.ctypes.data_as(IP), it.ctypes.data_as(IP),
             t.ctypes.data_as(DP))


def replay(lib, rec, repeats: int) -> dict:
    """The recorded calls `repeats` times; per event the fastest repeat. Refused when a
    repeat's torques or statuses are not the recording's (then it is not the same loop)."""
    ev, refs, Ps, Ws = (np.ascontiguousarray(a, float) for a in rec.arrays())
    n = len(ev)
    ws = C.create_string_buffer(lib.lib.pdb_nmpc_ws_size())
    best = np.full((n, 2), np.inf)
    steps = np.isin(ev[:, 0], SAMPLES)
    want_u = np.array(rec.u)
    want_st = np.array(rec.status, int).reshape(-1, 3)
    for _ in range(repeats):
        u, t = np.zeros(n), np.zeros((n, 2))
        st, it = np.zeros(n, np.intc), np.zeros(n, np.intc)
        if call_replay(lib, ws, ev, refs, Ps, Ws, u, st, it, t) != 0:
            raise RuntimeError("pdb_nmpc_replay refused the recording")
        if not (np.array_equal(u[steps], want_u) and np.array_equal(st[steps], want_st[:, 0])
                and np.array_equal(it[steps], want_st[:, 2])):
            raise RuntimeError("the replay is not the recorded loop (torques or statuses differ)")
        best = np.minimum(best, t)
    ps = per_sample(ev[:, 0], best[:, 0], best[:, 1])
    fb, prep, lat, total = ps["feedback"], ps["prepare"], ps["latency"], ps["total"]
    us = 1e6
    return dict(feedback_us=stats(np.array(fb) * us), latency_us=stats(np.array(lat) * us),
                prepare_us=stats(np.array(prep) * us),
                sample_us=stats(np.array(total) * us), repeats=repeats,
                qp_iterations=stats(want_st[:, 2]), qp_status_counts={
                    int(s): int(np.count_nonzero(want_st[:, 1] == s)) for s in np.unique(want_st[:, 1])},
                samples=int(steps.sum()), workspace_bytes=int(lib.lib.pdb_nmpc_ws_size()),
                sample_us_all=np.array(total) * us)


def run_bench_nmpc(cfg, generated: Path, build_dir: Path, legs, dwell: float, min_steps: int,
                   opt: str = "-O2") -> dict:
    from pendubot.nmpc.problem import ocp_from_config
    from pendubot.nmpc.route import RouteSpec
    ocp = ocp_from_config(cfg)
    lib = build_bench_lib(ocp, generated, build_dir, opt=opt)
    run, rec, _ = record_route(ocp, lib, RouteSpec(tuple(legs), dwell=dwell), cfg.nmpc.hold_weights)
    record_stress(rec, ocp)
    repeats = max(10, math.ceil(min_steps / max(1, len(run.u))))
    r = replay(lib, rec, repeats)
    r.update(machine=machine(), route=list(legs), dwell_s=dwell, complete=run.complete,
             N=ocp.N, dt=ocp.dt, substeps=ocp.substeps, cflags=opt, t=run.t, leg=run.leg,
             route_samples=len(run.u))
    return r


def table_lines(r: dict) -> list[str]:
    def row(name, s):
        return f"| {name} | {s['median']:.1f} | {s['p99']:.1f} | {s['max']:.1f} |"
    it = r["qp_iterations"]
    return [f"NMPC N = {r['N']}, dt = {r['dt']:g} s, {r['substeps']} RK4 step(s); route "
            f"{' -> '.join(r['route'])} (dwell {r['dwell_s']:g} s, {r['route_samples']} samples, "
            f"{'complete' if r['complete'] else 'INCOMPLETE'}), "
            f"{r['samples'] - r['route_samples'] - STRESS_N} samples on the folder's own constants and "
            f"{STRESS_N} cold samples from random states; best of {r['repeats']} repeats per "
            f"sample, {r['cflags']}; {r['machine']}",
            "", "| phase | median (us) | p99 (us) | max (us) |", "|---|---|---|---|",
            row("feedback", r["feedback_us"]),
            row("latency (measurement to torque, with a reset or new weights)", r["latency_us"]),
            row("preparation (before the next sample)", r["prepare_us"]),
            row("sample (with resets and weight changes)", r["sample_us"]), "",
            f"QP interior-point iterations: median {it['median']:.0f}, max {it['max']:.0f}; QP "
            "statuses " + ", ".join(f"{k}: {v}" for k, v in r["qp_status_counts"].items())
            + f"; workspace pdb_nmpc_ws_t {r['workspace_bytes']} B (no heap)"]


def plot(r: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(9, 3.2))
    t, leg = r["t"], r["leg"]
    for i in np.unique(leg):
        sel = leg == i
        if i % 2:
            ax.axvspan(t[sel].min(), t[sel].max(), color="0.92", lw=0)
        ax.annotate(f"-> {r['route'][int(i) + 1]}", (t[sel].min(), 1.0), xycoords=("data", "axes fraction"),
                    xytext=(3, -12), textcoords="offset points", fontsize=8)
    ax.plot(t, r["sample_us_all"][:len(t)], lw=0.8, label="sample (feedback + preparation), best of "
            f"{r['repeats']}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("us")
    ax.set_title(f"NMPC C along {' -> '.join(r['route'])} (shading: every other leg)")
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def bench_supervisor(cfg, route_lib: Path, repeats: int, index: int = 0) -> dict | None:
    """The route supervisor's C (pdb_route_step_angles) along run `index` of route_rig_top.toml
    (a rig's measured angles, as `pendubot pil --supervisor` replays them), timed on the host by
    runtime_c/pdb_route_replay.c, best of `repeats` per sample, apart by the torque's source;
    None where the configuration has no C supervisor."""
    import ctypes as C
    from pendubot_codegen.route_export import unsupported
    from pendubot.cside.build import source_dir
    from pendubot.cside.route_cbinding import CRoute
    from pendubot.cside.verify_nmpc import SUPERVISOR_SCENARIO
    from pendubot.sim.scenario import load_scenario
    from pendubot.target.pil_route import SOURCES, record
    if unsupported(cfg):
        return None
    route, q, host, row = record(cfg, route_lib, load_scenario(source_dir() / SUPERVISOR_SCENARIO), index)
    c = CRoute(route_lib, cfg.mpc.T, route)
    c.reset()   # (the route set; the harness resets again)
    n = len(q)
    qa = np.ascontiguousarray(q, float)
    u, src, t = np.zeros(n), np.zeros(n, np.int32), np.zeros(n)
    f = c.lib.pdb_route_replay
    dp, ip = C.POINTER(C.c_double), C.POINTER(C.c_int)
    f.argtypes = [C.c_void_p, dp, C.c_int, dp, ip, dp]
    best = np.full(n, np.inf)
    for _ in range(repeats):
        st = f(c.buf, qa.ctypes.data_as(dp), n, u.ctypes.data_as(dp), src.ctypes.data_as(ip),
               t.ctypes.data_as(dp))
        if st != 0:
            raise RuntimeError(f"pdb_route_replay: status {st}")
        if not (np.array_equal(u, host[:, 0]) and np.array_equal(src, host[:, 2].astype(np.int32))):
            raise RuntimeError("the supervisor's replay is not the recorded loop")
        best = np.minimum(best, t)
    by = {}
    for s_, name in enumerate(SOURCES):
        m = src == s_
        if m.any():
            by[name] = dict(samples=int(m.sum()), **stats(best[m] * 1e6))
    return dict(scenario=str(SUPERVISOR_SCENARIO), index=index, samples=n, repeats=repeats,
                host_class=row["class"], sample_us=stats(best * 1e6), by_source_us=by,
                route_t_bytes=int(c.lib.pdb_route_size()))


def supervisor_lines(s: dict) -> list[str]:
    def row(name, v):
        return f"| {name} | {v['median']:.1f} | {v['p99']:.1f} | {v['max']:.1f} |"
    what = {"lmpc": "the linear MPC's leg (estimator, supervisor, its step)",
            "nmpc": "an NMPC sample (estimator, leg logic, feedback and preparation)",
            "held": "between the NMPC's samples (estimator, leg logic)",
            "no_state": "no state (the ramp)", "spin": "the spin brake"}
    return ["", f"The route supervisor's C, pdb_route_step_angles from the angles: run {s['index']} of "
            f"{s['scenario']} ({s['samples']} samples, {s['host_class']}), best of {s['repeats']} "
            f"repeats per sample; pdb_route_t {s['route_t_bytes']} B (no heap)",
            "", "| sample | median (us) | p99 (us) | max (us) |", "|---|---|---|---|"] + [
            row(f"{what.get(k, k)}, {v['samples']} samples", v) for k, v in s["by_source_us"].items()] + [
            row("every sample", s["sample_us"])]

"""`pendubot pil` for controller.kind = "nmpc": the generated NMPC (runtime_c/pdb_nmpc.c on the
folder's pdb_nmpc_* files) cross-compiled for the Cortex-M7 (QEMU's mps2-an500), replaying
the calls its host build made along a closed-loop route on the nominal plant: each sample's
feedback and preparation, and the resets, terminal weights and stage weights between them
(runtime_c/pil/pdb_pil_nmpc.c). The board's torques are compared with the host C's and with
the Python RTI's along the same route; each call is counted in instructions (QEMU -icount).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pendubot.cside.nmpc_record import (SAMPLES, Recorder, per_sample, python_stress,
                                       python_task_leg, record_route, record_stress)
from pendubot.target.pil import (INSTRUCTIONS_PER_TICK, _rows, check_calibration, cross_build,
                                 image_sizes, run_qemu, worst_stack)

#: the issue's figure for an NMPC step on the M7: half of T = 10 ms at 480 MHz, one
#: instruction a cycle (the other half for the estimator, the I/O and the margin)
STEP_TARGET_INSTRUCTIONS = 2.4e6
#: pdb_nmpc_status_t PDB_NMPC_QP_MAXITER: the QP ended at its cap, its iterate taken
QP_MAXITER = 1

def write_events_header(rec: Recorder, path: Path) -> None:
    """The recorded calls as const C arrays (round-trip doubles; C99 has no empty array: an
    unused row where a table is empty)."""
    ev, refs, Ps, Ws = rec.arrays()
    path.write_text(
        "/* replayed by the NMPC's PIL firmware; written by pendubot pil */\n"
        "#ifndef PDB_PIL_NMPC_EVENTS_H\n#define PDB_PIL_NMPC_EVENTS_H\n"
        f"#define PDB_PIL_NMPC_N_EV {len(ev)}\n"
        f"#define PDB_PIL_NMPC_N_REFS {len(refs)}\n#define PDB_PIL_NMPC_N_PS {len(Ps)}\n"
        f"#define PDB_PIL_NMPC_N_WS {len(Ws)}\n"
        "/* kind (0 step, 1 reset, 2 set_terminal, 3 set_weights, 4 init, 5 step and 6 reset\n"
        " * with the generated reference), x[4], u_prev or R, index (kinds 0-3) */\n"
        f"static const double PDB_PIL_NMPC_EV[{len(ev)}][7] = {{\n{_rows(ev)}\n}};\n"
        f"static const double PDB_PIL_NMPC_REFS[{len(refs)}][5] = {{\n{_rows(refs)}\n}};\n"
        f"static const double PDB_PIL_NMPC_PS[{len(Ps)}][16] = {{\n{_rows(Ps)}\n}};\n"
        f"static const double PDB_PIL_NMPC_WS[{len(Ws)}][17] = {{\n{_rows(Ws)}\n}};\n"
        "#endif\n")


def build_firmware(generated: Path, build_dir: Path, rec: Recorder) -> Path:
    d = cross_build(generated, build_dir, lambda b: write_events_header(rec, b / "pdb_pil_nmpc_events.h"),
                    "PDB_PIL_NMPC_DIR", "pdb_pil_nmpc")
    return d / "pdb_pil_nmpc.elf"


def parse_output(lines: list[str], n_events: int) -> dict:
    """The firmware's lines: per event its row (ticks turned into instructions, one tick is
    40, checked against the firmware's loop of a known count)."""
    ev = [ln.split() for ln in lines if ln.startswith(("s ", "e "))]
    calib = [ln.split()[1:] for ln in lines if ln.startswith("calib ")]
    stack = [int(ln.split()[1]) for ln in lines if ln.startswith("stack ")]
    ws = [int(ln.split()[1]) for ln in lines if ln.startswith("ws ")]
    if (not any(ln.strip() == f"done {n_events}" for ln in lines) or len(ev) != n_events
            or len(calib) != 1 or len(stack) != 1 or len(ws) != 1):
        raise RuntimeError(f"the NMPC firmware printed {len(ev)} of {n_events} calls:\n"
                           + "\n".join(lines[-10:]))
    check_calibration(calib[0])
    return {"events": ev, "stack": stack[0], "ws_bytes": ws[0]}


def sample_figures(rec: Recorder, out: dict) -> dict:
    """Per sample (nmpc_record.per_sample, in instructions): the feedback, the preparation,
    the latency and the whole work; the board's torques and statuses. The board's events must
    be the host's, in order, none refused."""
    u, st, call, prep = [], [], [], []
    for (kind, *_), row in zip(rec.events, out["events"]):
        if kind in SAMPLES:
            if row[0] != "s":
                raise RuntimeError(f"the firmware's event order differs from the host's: {row}")
            u.append(float(row[1]))
            st.append(tuple(int(v) for v in row[2:5]))
            call.append(int(row[5]) * INSTRUCTIONS_PER_TICK)
            prep.append(int(row[6]) * INSTRUCTIONS_PER_TICK)
        else:
            if row[0] != "e" or int(row[1]) != kind:
                raise RuntimeError(f"the firmware's event order differs from the host's: {row}")
            if int(row[2]) != 0:
                raise RuntimeError(f"the board refused a call the host made (kind {kind}, "
                                   f"status {row[2]})")
            call.append(int(row[3]) * INSTRUCTIONS_PER_TICK)
            prep.append(0)
    return dict(u=np.array(u), status=np.array(st, int).reshape(-1, 3),
                **per_sample([e[0] for e in rec.events], call, prep))


def at_cap(s: dict, cap: int, tangent: bool = False) -> dict:
    """The bound on a sample whose QP runs to its cap (nmpc.qp_max_iter): the feedback's
    cost per interior-point iteration as the upper envelope over the samples (its increase
    over the cheapest feedback of the fewest iterations, per extra iteration), each sample
    carried on at that cost from its own iterations to the cap, plus the dearest
    preparation and the dearest calls before a feedback. An extrapolation: a route's
    samples stop well below the cap. cap_within_target: the largest cap whose bound meets
    the target, None when none does (not even the fewest iterations seen). tangent ([nmpc]
    feedback = "tangent"): not estimated, a feedback's iterations being those of the QP the
    preparation before it solved."""
    it, fb = s["status"][:, 2], s["feedback"]
    none = dict(per_iteration=None, qp_cap=cap, sample_at_cap=None, cap_within_target=None)
    if it.size == 0 or tangent:
        return {**none, "samples_at_cap": 0, "samples_capped": 0, "measured_at_cap": None}
    lo = it.min()
    base = float(fb[it == lo].min())
    more = it > lo
    if not np.any(more):
        return {**none, "samples_at_cap": 0, "samples_capped": 0, "measured_at_cap": None}
    per_it = float(np.max((fb[more] - base) / (it[more] - lo)))
    extra = float(np.max(s["latency"] - s["feedback"], initial=0.0)) + float(s["prepare"].max())

    def bound(c: int) -> float:
        return float(np.max(fb + per_it * (c - it))) + extra
    fits = None
    for c in range(int(lo), cap + 1):   # a smaller cap than the counts seen caps those samples
        if bound(c) <= STEP_TARGET_INSTRUCTIONS:
            fits = c
    hit = it >= cap                       # ran the QP to its last allowed iteration
    return dict(per_iteration=per_it, qp_cap=cap, sample_at_cap=bound(cap), cap_within_target=fits,
                samples_at_cap=int(np.count_nonzero(hit)),
                samples_capped=int(np.count_nonzero(s["status"][:, 0] == QP_MAXITER)),
                measured_at_cap=float(s["total"][hit].max()) if np.any(hit) else None)


def run_pil_nmpc(cfg, generated: Path, build_dir: Path, legs: tuple, dwell: float,
                 mhz: float = 480.0, progress=None) -> dict:
    """The route on the host's C (recorded) and the Python RTI, then the leg on the folder's
    constants and the cold samples; the recording replayed on the board; the torques compared
    and the figures."""
    from pendubot_codegen.contract import check_generated
    from pendubot.cside.bench import stats
    from pendubot.cside.nmpc_cbinding import load_generated
    from pendubot.nmpc.problem import ocp_from_config
    from pendubot.nmpc.route import RouteSpec, run_route
    check_generated(generated)   # the folder as generated, before it is cross-compiled
    build_dir = Path(build_dir)
    ocp = ocp_from_config(cfg)
    hold = cfg.nmpc.hold_weights
    spec = RouteSpec(tuple(legs), dwell=dwell)
    lib = load_generated(ocp, generated, build_dir / "host")
    host, rec, (_, u_leg) = record_route(ocp, lib, spec, hold, progress=progress)
    u_stress = record_stress(rec, ocp)
    py = run_route(ocp, spec, hold=hold, controller="python")
    _, u_leg_py = python_task_leg(cfg, ocp)
    u_stress_py = python_stress(cfg, ocp)
    elf = build_firmware(generated, build_dir / "m7", rec)
    out = parse_output(run_qemu(elf, timeout_s=1800.0), len(rec.events))
    s = sample_figures(rec, out)
    cap = at_cap(s, ocp.qp_max_iter, tangent=ocp.feedback == "tangent")
    cold = slice(len(s["u"]) - len(u_stress), len(s["u"]))
    it_cold = s["status"][cold, 2]
    n = min(len(py.u), len(host.u))
    budget = cfg.nmpc.resolved(cfg.mpc).dt * mhz * 1e6
    worst = float(s["total"].max())
    return dict(
        board="mps2-an500 (Cortex-M7, fpv5-d16), QEMU", elf=str(elf), feedback=ocp.feedback,
        route=dict(legs=list(legs), dwell_s=dwell, samples=len(host.u), complete=host.complete,
                   python_complete=py.complete, python_samples=len(py.u),
                   task_leg_samples=len(u_leg), samples_replayed=len(s["u"])),
        torque_gap=dict(pil_vs_host_c=float(np.abs(s["u"] - np.array(rec.u)).max()),
                        host_c_vs_python=float(np.abs(host.u[:n] - py.u[:n]).max()),
                        samples_compared_with_python=n,
                        task_leg_host_c_vs_python=float(np.abs(u_leg - u_leg_py).max()),
                        cold_host_c_vs_python=float(np.abs(u_stress - u_stress_py).max())),
        cold=dict(samples=len(u_stress), qp_iterations_max=int(it_cold.max(initial=0)),
                  at_cap=int(np.count_nonzero(it_cold >= ocp.qp_max_iter)),
                  capped=int(np.count_nonzero(s["status"][cold, 0] == QP_MAXITER)),
                  sample=stats(s["total"][cold]), latency=stats(s["latency"][cold])),
        **status_agreement(s["status"], np.array(rec.status, int).reshape(-1, 3)),
        qp_iterations_max=int(s["status"][:, 2].max(initial=0)),
        instructions=dict(feedback=stats(s["feedback"]), prepare=stats(s["prepare"]),
                          latency=stats(s["latency"]), sample=stats(s["total"]), worst=worst,
                          worst_sample_index=int(np.argmax(s["total"])), mhz=mhz,
                          worst_ms_at_mhz=worst / (mhz * 1e3), budget_dt_at_mhz=budget,
                          target=STEP_TARGET_INSTRUCTIONS,
                          within_target=bool(worst <= STEP_TARGET_INSTRUCTIONS), **cap),
        sizes=image_sizes(elf), workspace_bytes=out["ws_bytes"],
        stack_measured_bytes=out["stack"],
        stack_static=dict(feedback=worst_stack(build_dir / "m7", root="pdb_nmpc_feedback"),
                          prepare=worst_stack(build_dir / "m7", root="pdb_nmpc_prepare"),
                          reset=worst_stack(build_dir / "m7", root="pdb_nmpc_reset"),
                          set_weights=worst_stack(build_dir / "m7", root="pdb_nmpc_set_weights")))


def status_agreement(board: np.ndarray, host: np.ndarray) -> dict:
    """The board's (status, QP status, QP iterations) a sample against the host's: the
    outcomes (status, QP status) must be the same everywhere; the iteration counts may part
    only where both QPs were solved to tolerance (a long, ill-conditioned solve meeting its
    stopping test an iteration or two apart under the board's rounding: the torques are then
    compared by their own limit). iterations_apart lists those samples (index, board, host)."""
    outcome = bool(np.array_equal(board[:, :2], host[:, :2]))
    apart = np.where(board[:, 2] != host[:, 2])[0]
    solved = bool(np.all((board[apart, 1] == 0) & (host[apart, 1] == 0)))
    return dict(statuses_identical=outcome and solved,
                iterations_apart=[(int(i), int(board[i, 2]), int(host[i, 2])) for i in apart])


def _apart(r: dict) -> str:
    ap = r["iterations_apart"]
    if not ap:
        return ""
    shown = ", ".join(f"sample {i}: {b} on the board, {h} on the host" for i, b, h in ap[:3])
    return (f" (QP iterations apart in {len(ap)} sample{'s' if len(ap) > 1 else ''}, solved on both "
            f"sides: {shown}{', ...' if len(ap) > 3 else ''})")


def print_report(r: dict, dt: float) -> None:
    ins, g, ro = r["instructions"], r["torque_gap"], r["route"]

    def m(v):
        return f"{v / 1e6:.3f} M"
    print(f"board       {r['board']}")
    print(f"route       {' -> '.join(ro['legs'])}, dwell {ro['dwell_s']:g} s: {ro['samples']} samples "
          f"(host C route {'complete' if ro['complete'] else 'INCOMPLETE'}, Python "
          f"{'complete' if ro['python_complete'] else 'INCOMPLETE'}), then {ro['task_leg_samples']} "
          f"samples to the task's equilibrium on the folder's own constants, {r['cold']['samples']} "
          "cold samples from random states")
    print(f"torques     max |u_PIL - u_host C| {g['pil_vs_host_c']:.1e} over {ro['samples_replayed']} "
          f"samples, statuses identical: {r['statuses_identical']}{_apart(r)}; max |u_host C - u_Python| "
          f"{g['host_c_vs_python']:.1e} on the route, {g['task_leg_host_c_vs_python']:.1e} on the leg, "
          f"{g['cold_host_c_vs_python']:.1e} on the cold samples")
    co = r["cold"]
    print(f"QP          interior-point iterations at most {r['qp_iterations_max']}; the cold samples: "
          f"{co['at_cap']} of {co['samples']} ran the QP to the cap of {ins['qp_cap']} ({co['capped']} "
          f"ended there unsolved), their worst sample {m(co['sample']['max'])} (latency "
          f"{m(co['latency']['max'])})")
    for name in ("feedback", "latency", "prepare", "sample"):
        st = ins[name]
        print(f"{name:11s} instructions median {m(st['median'])}, p99 {m(st['p99'])}, max {m(st['max'])}")
    print(f"at {ins['mhz']:g} MHz, one instruction a cycle (an estimate: confirm on the part): worst "
          f"sample {ins['worst_ms_at_mhz']:.2f} ms of dt = {dt * 1e3:g} ms; the issue's target "
          f"{m(ins['target'])} (T/2 of 10 ms): {'met' if ins['within_target'] else 'NOT met'}")
    if ins["sample_at_cap"] is None and r.get("feedback") == "tangent":
        print("bound       not estimated: with the tangent feedback a sample's QP is solved in the "
              "preparation before it (the measured samples above)")
    if ins["sample_at_cap"] is not None:
        at = (f"measured {m(ins['measured_at_cap'])} at most over the {ins['samples_at_cap']} samples "
              "that reached it; " if ins["measured_at_cap"] is not None else "")
        print(f"bound       {ins['per_iteration'] / 1e3:.1f} k instructions per QP iteration (upper "
              f"envelope); a sample whose QP runs to its cap of {ins['qp_cap']}: {at}extrapolated, "
              f"every cost at its worst at once, {m(ins['sample_at_cap'])} "
              f"({ins['sample_at_cap'] / (ins['mhz'] * 1e3):.2f} ms); the largest cap whose "
              "extrapolation meets the target: "
              + (str(ins['cap_within_target']) if ins['cap_within_target'] is not None else "none"))
    sz = r["sizes"]
    print(f"image       text {sz['text']} B, data {sz['data']} B, bss {sz['bss']} B "
          f"(workspace pdb_nmpc_ws_t {r['workspace_bytes']} B)")
    st = r["stack_static"]
    print(f"stack       measured high-water {r['stack_measured_bytes']} B; static, without recursion: "
          + ", ".join(f"pdb_nmpc_{k} {v['without_recursion']} B" for k, v in st.items()))


def check_mhz(v: float) -> None:
    from pendubot_codegen.config import ConfigError
    if not (math.isfinite(v) and v > 0):
        raise ConfigError(f"--mhz = {v!r}: must be a finite number > 0")

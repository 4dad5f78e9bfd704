"""`pendubot pil`: processor in the loop. The generated controller, cross-compiled
for a Cortex-M7 (QEMU's mps2-an500, double-precision FPU), replays the measured
states of the Python closed loop under emulation; its torques are compared with
the Python reference, and the image's size and the controller's worst stack use
are reported."""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path
from typing import NamedTuple

import numpy as np

from pendubot.cside.build import BuildError, configure_and_build, source_dir

TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-size", "qemu-system-arm", "cmake")


def check_tools() -> None:
    missing = [t for t in TOOLS if shutil.which(t) is None]
    if missing:
        raise BuildError(f"{', '.join(missing)} not found: apt-get install gcc-arm-none-eabi "
                         "libnewlib-arm-none-eabi qemu-system-arm cmake")


def _rows(a) -> str:
    return ",\n".join("    {" + ", ".join(repr(float(v)) for v in r) + "}" for r in a)


# iteration caps the firmware tries the cases under (those below the configured cap)
CAP_SWEEP = (5, 10, 15, 20, 25, 30, 35, 40, 50, 60, 80, 100, 150, 200, 300)


def write_states_header(xs: np.ndarray, cases, path: Path, caps=(), angles=None) -> None:
    """The recorded measurements, the balancing cases (u(k-1), eps, state) as const C
    arrays (round-trip doubles), the iteration caps to sweep, and the measured angles
    of an angle-step run (replayed through pdb_step_angles)."""
    angles = np.zeros((0, 2)) if angles is None else np.asarray(angles, float)
    n_angles = len(angles)
    angle_rows = angles if n_angles else np.zeros((1, 2))
    c = np.column_stack([cases[1], cases[2], cases[0]]) if len(cases[0]) else np.zeros((0, 6))
    n_cases = len(c)
    if n_cases == 0:   # C99 has no empty array: one unused row
        c = np.zeros((1, 6))
    caps = [int(k) for k in caps]
    path.write_text("/* replayed by the PIL firmware; written by pendubot pil */\n"
                    "#ifndef PDB_PIL_STATES_H\n#define PDB_PIL_STATES_H\n"
                    f"#define PDB_PIL_STEPS {len(xs)}\n#define PDB_PIL_N_CASES {n_cases}\n"
                    f"static const double PDB_PIL_STATES[{len(xs)}][4] = {{\n{_rows(xs)}\n}};\n"
                    f"static const double PDB_PIL_CASES[{len(c)}][6] = {{\n{_rows(c)}\n}};\n"
                    f"#define PDB_PIL_N_CAPS {len(caps)}\n"
                    # C99 has no empty array: one unused entry when there is nothing to sweep
                    f"static const int PDB_PIL_CAPS[{max(1, len(caps))}] = {{{', '.join(map(str, caps or [0]))}}};\n"
                    f"#define PDB_PIL_N_ANGLES {n_angles}\n"
                    f"static const double PDB_PIL_ANGLES[{len(angle_rows)}][2] = {{\n{_rows(angle_rows)}\n}};\n"
                    "#endif\n")


def cross_build(generated: Path, build_dir: Path, write_header, header_dir_var: str,
                target: str | None) -> Path:
    """A PIL firmware: the build folder made, its data header written there by
    write_header(folder), CMake configured for the Cortex-M7 with -D`header_dir_var` naming
    that folder, `target` (None: all) built; the folder."""
    check_tools()
    src = source_dir()
    build_dir = Path(build_dir).resolve()
    build_dir.mkdir(parents=True, exist_ok=True)
    write_header(build_dir)
    cfg = ["cmake", "-S", str(src), "-B", str(build_dir),
           f"-DCMAKE_TOOLCHAIN_FILE={src / 'cmake' / 'arm-none-eabi-cortex-m7.cmake'}",
           f"-DPDB_GENERATED_DIR={Path(generated).resolve()}", "-DCMAKE_BUILD_TYPE=Release",
           f"-D{header_dir_var}={build_dir}"]
    configure_and_build(cfg, build_dir, target=target)
    return build_dir


def build_firmware(generated: Path, build_dir: Path, states: np.ndarray, cases, caps=(),
                   angles=None) -> Path:
    d = cross_build(generated, build_dir, lambda b: write_states_header(
        states, cases, b / "pdb_pil_states.h", caps, angles), "PDB_PIL_STATES_DIR", None)
    return d / "pdb_pil.elf"


def run_qemu(elf: Path, timeout_s: float = 300.0) -> list[str]:
    # -icount shift=0: one instruction per ns of virtual time, so the firmware's
    # timer counts instructions and the run is deterministic
    cmd = ["qemu-system-arm", "-M", "mps2-an500", "-icount", "shift=0", "-nographic", "-monitor", "none",
           "-semihosting-config", "enable=on,target=native", "-kernel", str(elf)]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired as exc:
        raise RuntimeError(f"the firmware did not finish within {timeout_s:g} s under QEMU "
                           "(a fault stops it in pdb_fault_handler)") from exc
    if p.returncode != 0:
        raise RuntimeError(f"the firmware exited with {p.returncode}:\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}")
    return p.stdout.splitlines()


# QEMU's MPS2 timer runs at 25 MHz; under -icount shift=0 an instruction takes 1 ns
INSTRUCTIONS_PER_TICK = 40


class PilOutput(NamedTuple):
    loop: np.ndarray       # closed-loop rows: u, mode, status, iterations, instructions
    cases: np.ndarray      # the cases' rows, the same columns
    stack: int             # measured high-water bytes
    caps: list             # (cap, worst instructions, cases that reached the cap)
    angles: np.ndarray     # the angle-step replay's rows, the same columns


def check_calibration(calib: list[str]) -> None:
    """The firmware's "calib TICKS INSTRUCTIONS": one tick must be 40 instructions."""
    ticks, insns = (int(v) for v in calib)
    if ticks <= 0 or abs(insns / ticks - INSTRUCTIONS_PER_TICK) > 0.01:
        raise RuntimeError(f"the firmware's timer counted {ticks} ticks for {insns} instructions, "
                           f"not one per {INSTRUCTIONS_PER_TICK}: is QEMU run with -icount shift=0?")


def parse_output(lines: list[str], steps: int, n_cases: int) -> PilOutput:
    """The firmware's output, timer ticks turned into instructions (one tick is 40,
    checked against the firmware's loop of a known instruction count)."""
    rows = [ln.split() for ln in lines if ln and ln[0] in "-0123456789" and len(ln.split()) == 5]
    stack = [int(ln.split()[1]) for ln in lines if ln.startswith("stack ")]
    calib = [ln.split()[1:] for ln in lines if ln.startswith("calib ")]
    if (not any(ln.strip() == f"done {steps} {n_cases}" for ln in lines)
            or len(rows) != steps + n_cases or len(stack) != 1 or len(calib) != 1):
        raise RuntimeError(f"the firmware printed {len(rows)} of {steps + n_cases} steps:\n"
                           + "\n".join(lines[-10:]))
    check_calibration(calib[0])
    a = np.array(rows, float)
    a[:, 4] *= INSTRUCTIONS_PER_TICK
    caps = [(int(c), int(t) * INSTRUCTIONS_PER_TICK, int(n))
            for c, t, n in (ln.split()[1:] for ln in lines if ln.startswith("cap "))]
    ang = np.array([ln.split()[1:] for ln in lines if ln.startswith("a ")], float).reshape(-1, 5)
    ang[:, 4] *= INSTRUCTIONS_PER_TICK
    return PilOutput(a[:steps], a[steps:], stack[0], caps, ang)


def image_sizes(elf: Path) -> dict:
    p = subprocess.run(["arm-none-eabi-size", str(elf)], capture_output=True, text=True, check=True)
    text, data, bss = (int(v) for v in p.stdout.splitlines()[1].split()[:3])
    return dict(text=text, data=data, bss=bss)


def _cycles(nodes: set[str], calls: dict[str, set[str]]) -> list[tuple[str, ...]]:
    """Every simple cycle of the call graph through `nodes`, each once, starting at its
    smallest name (the recursive part of this graph has a handful of functions)."""
    found = []
    for start in sorted(nodes):
        stack = [(start, (start,))]
        while stack:
            f, path = stack.pop()
            for g in sorted(calls.get(f, ())):
                if g == start:
                    found.append(path)
                elif g in nodes and g > start and g not in path:
                    stack.append((g, path + (g,)))
    return sorted(found)


def _recursive_nodes(calls: dict[str, set[str]]) -> set[str]:
    """Functions on some cycle of the call graph (reachable from themselves)."""
    out = set()
    for f in calls:
        seen, todo = set(), list(calls[f])
        while todo:
            g = todo.pop()
            if g == f:
                out.add(f)
                break
            if g not in seen:
                seen.add(g)
                todo.extend(calls.get(g, ()))
    return out


def worst_stack(build_dir: Path, root: str = "pdb_step", recursion_bound: int = 101) -> dict:
    """The deepest stack of `root` over GCC's call graph (-fcallgraph-info=su): the
    largest sum of frames (static or bounded) along a call chain in which no function
    appears twice. Calls out of the controller's objects (libm, libc) are listed, not
    counted. The search is exhaustive where the chain can reach a recursive function and
    memoized elsewhere, in name order: the same graph always gives the same answer.

    DAQP recurses in its pivoting (daqp_pivot_last calls daqp_remove_constraint and
    daqp_add_constraint_keep_slack, which call it again); the depth depends on the
    data, so the static figure is the deepest chain without recursion plus the cost
    of one level of the dearest cycle; `pendubot pil` reports the measured high-water
    mark beside it. `bound_if_depth` is the static figure if no cycle ran deeper than
    recursion_bound levels (the working set holds at most N + 1 constraints)."""
    frames: dict[str, int] = {}
    calls: dict[str, set[str]] = {}
    dynamic: set[str] = set()
    node = re.compile(r'node: \{ title: "([^"]+)" label: "[^\\]*\\n[^\\]*\\n(\d+) bytes \(([^)]+)\)')
    edge = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')
    for ci in sorted(Path(build_dir).rglob("*.ci")):
        text = ci.read_text()
        for name, size, kind in node.findall(text):
            frames[name] = max(frames.get(name, 0), int(size))
            if "dynamic" in kind and "bounded" not in kind:
                dynamic.add(name)
        for a, b in edge.findall(text):
            calls.setdefault(a, set()).add(b)
    if root not in frames:
        raise RuntimeError(f"{root} not in the call graph: was the library built with -fcallgraph-info?")
    recursive = _recursive_nodes(calls)
    reaches: dict[str, bool] = {}

    def reaches_recursion(f: str) -> bool:
        if f not in reaches:
            reaches[f] = False          # a cycle back here is found through `recursive`
            reaches[f] = f in recursive or any(reaches_recursion(g) for g in calls.get(f, ()))
        return reaches[f]

    outside: set[str] = set()
    memo: dict[str, tuple[int, list[str]]] = {}

    def deepest(f: str, path: frozenset) -> tuple[int, list[str]]:
        if f not in frames:
            outside.add(f)
            return 0, []
        exhaustive = reaches_recursion(f)
        if not exhaustive and f in memo:
            return memo[f]
        best: tuple[int, list[str]] = (0, [])
        for g in sorted(calls.get(f, ())):
            if g in path:
                continue
            d = deepest(g, path | {g})
            if d[0] > best[0]:
                best = d
        out = (frames[f] + best[0], [f] + best[1])
        if not exhaustive:
            memo[f] = out
        return out

    total, chain = deepest(root, frozenset({root}))
    cycles = {c: sum(frames.get(h, 0) for h in c) for c in _cycles(recursive & set(frames), calls)}
    per_level = max(cycles.values(), default=0)
    short = [[name.rsplit(":", 1)[-1] for name in c] for c in cycles]
    return dict(root=root, without_recursion=total, chain=[c.rsplit(":", 1)[-1] for c in chain],
                recursion_cycles=short, bytes_per_recursion_level=per_level,
                bound_if_depth=dict(levels=recursion_bound, bytes=total + per_level * recursion_bound),
                dynamic_frames=sorted(dynamic & set(chain)),
                external_calls=sorted(c.rsplit(":", 1)[-1] for c in outside))


def host_rows(generated: Path, traj, cases) -> np.ndarray:
    """The same inputs through the host build of the same generated folder."""
    from pendubot.cside.bench import case_lines
    from pendubot.cside.build import build
    from pendubot.cside.verify import replay_run, state_lines
    exe = build(generated).parent / "pdb_replay"
    lines = state_lines(traj.x[: len(traj.u)]) + case_lines(*cases)
    rows, _ = replay_run(exe, lines)
    return rows


def instruction_figures(out: PilOutput, cap: int, T: float, mhz: float) -> dict:
    """Instructions per step on the Cortex-M7 (QEMU's -icount; to one timer tick).

    `per_iteration` is the upper envelope over the cases of (instructions - the
    cheapest QP-free case) / iterations: an average per solve. An iteration costs
    more on a larger working set; `per_iteration_large_working_set` is the sweep's
    steepest slope, and `cap_conservative_at_mhz` the cap whose step fits T even if
    every iteration costs that much; the step at the configured cap is extrapolated
    at that cost, unless a case reached the cap. The sweep is measured: the cases
    again under smaller caps (those that reach one take the fallback). Times are instructions at `mhz` and one instruction per cycle: an
    estimate for a real part, whose flash wait states, caches and multi-cycle
    double-precision operations move it either way."""
    from pendubot.cside.bench import stats
    from pendubot.reference.status import Status
    from pendubot.reference.supervisor import BALANCING
    loop, rows = out.loop, out.cases
    bal = loop[:, 1] == BALANCING
    qp = rows[:, 3] > 0
    infeasible = rows[:, 2] == Status.QP_INFEASIBLE
    solved = qp & (rows[:, 2] == Status.OK)
    budget = T * mhz * 1e6
    res = dict(mhz=mhz, budget_at_mhz=budget, cap=cap,
               swingup=stats(loop[~bal, 4]), balancing=stats(loop[bal, 4]),
               balancing_qp=stats(loop[bal & (loop[:, 3] > 0), 4]), cases=stats(rows[:, 4]),
               cases_solved=stats(rows[solved, 4]), cases_infeasible=stats(rows[infeasible, 4]),
               iterations_solved_max=int(rows[solved, 3].max(initial=0)),
               iterations_infeasible_max=int(rows[infeasible, 3].max(initial=0)),
               per_iteration=None, at_cap=None, at_cap_measured=False,
               sweep=[dict(cap=c, worst=w, capped=n) for c, w, n in out.caps])
    base = float(rows[~qp, 4].min()) if np.any(~qp) else 0.0
    if np.any(qp):
        res["per_iteration"] = float(np.max((rows[qp, 4] - base) / rows[qp, 3]))
    # An iteration costs more as the working set grows: the sweep's steepest slope is
    # the cost of an iteration on a large working set, which a warm-started step can
    # meet from its first iteration. The conservative figures charge every iteration
    # that much.
    sw = sorted(res["sweep"], key=lambda r: r["cap"])
    slopes = [(b["worst"] - a["worst"]) / (b["cap"] - a["cap"]) for a, b in zip(sw, sw[1:])]
    res["per_iteration_large_working_set"] = max(slopes, default=None)
    per_it = max(slopes + ([res["per_iteration"]] if res["per_iteration"] else []), default=None)
    # at the cap: the iterations counted to it, or the cap's status (the structured backend
    # counts a failed polish against the cap, and its count of iterations stays below it)
    capped = (rows[:, 3] >= cap) | (rows[:, 2] == Status.QP_MAX_ITER) if rows.size else np.zeros(0, bool)
    if np.any(capped):
        res["at_cap"], res["at_cap_measured"] = float(rows[capped, 4].max()), True
    elif per_it:
        res["at_cap"] = base + per_it * cap
    worst = float(max(loop[:, 4].max(), rows[:, 4].max() if rows.size else 0.0))
    res["worst"] = worst
    res["worst_ms_at_mhz"] = worst / (mhz * 1e3)
    if res["at_cap"] is not None:
        res["cap_ms_at_mhz"] = res["at_cap"] / (mhz * 1e3)
    # the largest swept cap that some case reached and under which every case fits T
    fits = [r["cap"] for r in res["sweep"] if r["capped"] > 0 and r["worst"] <= budget]
    res["cap_within_T_at_mhz"] = max(fits, default=None)
    res["cap_conservative_at_mhz"] = int(max(0.0, (budget - base) / per_it)) if per_it else None
    return res


def run_pil(design, generated: Path, build_dir: Path, traj, cases, mhz: float = 480.0) -> dict:
    """Build, run under QEMU, compare with the Python reference; the figures."""
    from pendubot_codegen.contract import check_generated
    check_generated(generated)   # the folder as generated, before it is cross-compiled
    from pendubot.reference.controller import Controller
    from pendubot.reference.supervisor import BALANCING
    from pendubot.cside.verify import reference_angle_run
    K = len(traj.u)
    cap = design.config.solver.max_iter
    qs, u_angles, modes_angles = reference_angle_run(design)
    elf = build_firmware(generated, build_dir, traj.x[:K], cases, [c for c in CAP_SWEEP if c < cap],
                         qs)
    out = parse_output(run_qemu(elf), K, len(cases[0]))
    if len(out.angles) != len(qs):
        raise RuntimeError(f"the firmware printed {len(out.angles)} of {len(qs)} angle steps")
    loop, case_rows = out.loop, out.cases
    host = host_rows(generated, traj, cases)
    ref = Controller(design)
    u_ref = []
    for x, up, ep in zip(*cases):
        ref.reset()
        ref.set_history(BALANCING, up, ep)
        u_ref.append(ref.step(x).u)
    u_ref = np.array(u_ref)
    return dict(
        board="mps2-an500 (Cortex-M7, fpv5-d16), QEMU", elf=str(elf),
        closed_loop=dict(steps=K, max_torque_gap=float(np.abs(loop[:, 0] - traj.u).max()),
                         mode_mismatches=int(np.count_nonzero(loop[:, 1] != traj.mode))),
        cases=dict(n=len(u_ref), max_torque_gap=float(np.abs(case_rows[:, 0] - u_ref).max(initial=0.0)),
                   qp_iterations_max=int(case_rows[:, 3].max(initial=0)),
                   infeasible=int(np.count_nonzero(case_rows[:, 2] == 3))),
        host=dict(closed_loop_max_torque_gap=float(np.abs(host[:K, 0] - traj.u).max()),
                  cases_max_torque_gap=float(np.abs(host[K:, 0] - u_ref).max(initial=0.0)),
                  max_abs_difference_to_pil=float(np.abs(host[:, 0] - np.concatenate(
                      [loop[:, 0], case_rows[:, 0]])).max())),
        angle_step=dict(steps=len(qs), estimator=design.config.estimator.kind,
                        max_torque_gap=float(np.abs(out.angles[:, 0] - u_angles).max()),
                        mode_mismatches=int(np.count_nonzero(out.angles[:, 1] != modes_angles)),
                        instructions_balancing_median=float(np.median(
                            out.angles[out.angles[:, 1] == BALANCING, 4])) if np.any(
                                out.angles[:, 1] == BALANCING) else None,
                        instructions_max=float(out.angles[:, 4].max()),
                        stack_static=worst_stack(build_dir, root="pdb_step_angles")),
        sizes=image_sizes(elf), stack_measured_bytes=out.stack, stack_static=worst_stack(build_dir),
        instructions=instruction_figures(out, cap, design.config.mpc.T, mhz))

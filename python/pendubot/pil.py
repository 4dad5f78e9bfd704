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

import numpy as np

from .build import BuildError, configure_and_build, source_dir

TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-size", "qemu-system-arm", "cmake")


def check_tools() -> None:
    missing = [t for t in TOOLS if shutil.which(t) is None]
    if missing:
        raise BuildError(f"{', '.join(missing)} not found: apt-get install gcc-arm-none-eabi "
                         "libnewlib-arm-none-eabi qemu-system-arm cmake")


def _rows(a) -> str:
    return ",\n".join("    {" + ", ".join(repr(float(v)) for v in r) + "}" for r in a)


def write_states_header(xs: np.ndarray, cases, path: Path) -> None:
    """The recorded measurements and the balancing cases (u(k-1), eps, state) as
    const C arrays (round-trip doubles)."""
    c = np.column_stack([cases[1], cases[2], cases[0]])
    path.write_text("/* replayed by the PIL firmware; written by pendubot pil */\n"
                    "#ifndef PDB_PIL_STATES_H\n#define PDB_PIL_STATES_H\n"
                    f"#define PDB_PIL_STEPS {len(xs)}\n#define PDB_PIL_N_CASES {len(c)}\n"
                    f"static const double PDB_PIL_STATES[{len(xs)}][4] = {{\n{_rows(xs)}\n}};\n"
                    f"static const double PDB_PIL_CASES[{len(c)}][6] = {{\n{_rows(c)}\n}};\n#endif\n")


def build_firmware(generated: Path, build_dir: Path, states: np.ndarray, cases) -> Path:
    check_tools()
    src = source_dir()
    build_dir = Path(build_dir).resolve()
    build_dir.mkdir(parents=True, exist_ok=True)
    write_states_header(states, cases, build_dir / "pdb_pil_states.h")
    cfg = ["cmake", "-S", str(src), "-B", str(build_dir),
           f"-DCMAKE_TOOLCHAIN_FILE={src / 'cmake' / 'arm-none-eabi-cortex-m7.cmake'}",
           f"-DPDB_GENERATED_DIR={Path(generated).resolve()}", "-DCMAKE_BUILD_TYPE=Release",
           f"-DPDB_PIL_STATES_DIR={build_dir}"]
    configure_and_build(cfg, build_dir)
    return build_dir / "pdb_pil.elf"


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


def parse_output(lines: list[str], steps: int, n_cases: int) -> tuple[np.ndarray, np.ndarray, int, float]:
    """(closed-loop rows, case rows, stack bytes, instructions per tick) of the
    firmware's output; a row is u, mode, status, iterations, instructions."""
    rows = [ln.split() for ln in lines if ln and ln[0] in "-0123456789" and len(ln.split()) == 5]
    stack = [int(ln.split()[1]) for ln in lines if ln.startswith("stack ")]
    calib = [ln.split()[1:] for ln in lines if ln.startswith("calib ")]
    if (not any(ln.strip() == f"done {steps} {n_cases}" for ln in lines)
            or len(rows) != steps + n_cases or len(stack) != 1 or len(calib) != 1):
        raise RuntimeError(f"the firmware printed {len(rows)} of {steps + n_cases} steps:\n"
                           + "\n".join(lines[-10:]))
    ticks, insns = (int(v) for v in calib[0])
    if ticks <= 0:
        raise RuntimeError("the firmware's timer did not count (is QEMU run with -icount?)")
    a = np.array(rows, float)
    per_tick = insns / ticks
    a[:, 4] *= per_tick
    return a[:steps], a[steps:], stack[0], per_tick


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
    from .bench import case_lines
    from .build import build
    from .verify import replay_run, state_lines
    exe = build(generated).parent / "pdb_replay"
    lines = state_lines(traj.x[: len(traj.u)]) + case_lines(*cases)
    rows, _ = replay_run(exe, lines)
    return rows


def _stats(a) -> dict:
    a = np.asarray(a, float)
    if a.size == 0:
        return dict(n=0, median=None, max=None)
    return dict(n=int(a.size), median=float(np.median(a)), max=float(a.max()))


def instruction_figures(loop: np.ndarray, case_rows: np.ndarray, cap: int, T: float,
                        mhz: float) -> dict:
    """Instructions per step on the Cortex-M7 (exact counts under QEMU's -icount).

    The cost of one QP iteration is the slope of a least-squares line through the
    cases' (iterations, instructions); the step at the iteration cap is its value
    at the cap. The times are those instruction counts at `mhz` and one instruction
    per cycle: an estimate for a real part, whose caches, flash wait states and
    multi-cycle double-precision operations move it either way."""
    from .supervisor import BALANCING
    bal = loop[:, 1] == BALANCING
    qp = case_rows[:, 3] > 0
    out = dict(swingup=_stats(loop[~bal, 4]), balancing=_stats(loop[bal, 4]),
               balancing_qp=_stats(loop[bal & (loop[:, 3] > 0), 4]), cases=_stats(case_rows[:, 4]),
               mhz=mhz, per_iteration=None, at_cap=None, cap=cap)
    if np.count_nonzero(qp) >= 2 and np.ptp(case_rows[qp, 3]) > 0:
        slope, base = np.polyfit(case_rows[qp, 3], case_rows[qp, 4], 1)
        out["per_iteration"] = float(slope)
        out["at_cap"] = float(base + slope * cap)
    worst = max(out["cases"]["max"] or 0.0, out["balancing"]["max"] or 0.0)
    out["worst_ms_at_mhz"] = worst / (mhz * 1e3)
    if out["at_cap"] is not None:
        out["cap_ms_at_mhz"] = out["at_cap"] / (mhz * 1e3)
        # the largest cap whose step still fits in the sample time at that clock
        out["cap_within_T_at_mhz"] = int(max(0.0, (T * mhz * 1e6 - base) / slope))
    return out


def run_pil(design, generated: Path, build_dir: Path, traj, cases, mhz: float = 480.0) -> dict:
    """Build, run under QEMU, compare with the Python reference; the figures."""
    from .controller import Controller
    from .supervisor import BALANCING
    K = len(traj.u)
    elf = build_firmware(generated, build_dir, traj.x[:K], cases)
    lines = run_qemu(elf)
    loop, case_rows, stack, per_tick = parse_output(lines, K, len(cases[0]))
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
        cases=dict(n=len(u_ref), max_torque_gap=float(np.abs(case_rows[:, 0] - u_ref).max()),
                   qp_iterations_max=int(case_rows[:, 3].max()),
                   infeasible=int(np.count_nonzero(case_rows[:, 2] == 3))),
        host=dict(closed_loop_max_torque_gap=float(np.abs(host[:K, 0] - traj.u).max()),
                  cases_max_torque_gap=float(np.abs(host[K:, 0] - u_ref).max()),
                  max_abs_difference_to_pil=float(np.abs(host[:, 0] - np.concatenate(
                      [loop[:, 0], case_rows[:, 0]])).max())),
        sizes=image_sizes(elf), stack_measured_bytes=stack, stack_static=worst_stack(build_dir),
        instructions=dict(instruction_figures(loop, case_rows, design.config.solver.max_iter,
                                              design.config.mpc.T, mhz), per_timer_tick=per_tick))

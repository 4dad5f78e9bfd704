"""`pendubot pil --supervisor` for controller.kind = "nmpc": the route supervisor
(runtime_c/pdb_route.c: the estimator, the linear MPC's leg, the NMPC, the leg logic)
cross-compiled for the Cortex-M7 (QEMU's mps2-an500), fed the measured angles its host build
was fed along a route campaign's run (a simulated rig: drawn parameters, friction, offset,
encoder angles, delay), or, as DFKI's regulator (route_cbinding.c_regulator), along a run of one
of their boards through their interface, one pdb_route_step_angles a sample
(runtime_c/pil/pdb_pil_route.c).
The board's torques, legs and sources are compared with the host's sample by sample; each
sample is counted in instructions (QEMU -icount): the supervisor's whole step, what a rig's
period must hold.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pendubot.target.pil import (INSTRUCTIONS_PER_TICK, _rows, check_calibration, cross_build,
                                 image_sizes, run_qemu, worst_stack)

#: pdb_route_source_t
SOURCES = ("lmpc", "nmpc", "no_state", "spin", "held")
#: N m: the board's torques against the host's (another libm and FPU: the same inputs, the
#: same decisions, torques apart by rounding)
TORQUE_GAP = 1e-6


class _Recording:
    """The host C supervisor with each step's angles and output kept."""

    def __init__(self, ctl):
        self.ctl, self.q, self.out = ctl, [], []

    def __getattr__(self, name):
        return getattr(self.ctl, name)

    def step_angles(self, q):
        r = self.ctl.step_angles(q)
        self.q.append((float(q[0]), float(q[1])))
        self.out.append((r.u, r.mode, self.ctl.source, r.status))
        return r


def record(cfg, route_lib: Path, scenario, index: int) -> tuple:
    """(the route's spec, the angles fed, the host's (u, leg, source, status) per sample,
    the judged row) of run `index` of a route scenario, on the host's C supervisor."""
    from pendubot_codegen.model import truth_functions
    from pendubot.cside.route_cbinding import CRoute
    from pendubot.nmpc.problem import ocp_from_config
    from pendubot.nmpc.route_campaign import draw_route_run, judge
    from pendubot.sim.rig import simulate_rig
    spec = draw_route_run(scenario, cfg, index)
    if not spec.rig.angle_step:
        from pendubot_codegen.config import ConfigError
        raise ConfigError(f"--scenario {scenario.source}: its rigs give the exact state; the "
                          "supervisor's PIL replays measured angles (a scenario with [measurement])")
    rec = _Recording(CRoute(route_lib, cfg.mpc.T, spec.route))
    tr = simulate_rig(spec.rig, rec, truth_functions(cfg.simulation.substeps)[1], cfg.mpc.T,
                      until=lambda k: rec.done())
    row = judge(spec, rec.ctl, tr, ocp_from_config(cfg))
    return spec.route, np.array(rec.q, float), np.array(rec.out, float), row


def record_regulator(config, generated: Path, board, index: int) -> tuple:
    """(the regulator's spec, its (restart_bad_guess, lmpc_until_brake), the angles fed, the
    host's (u, leg, source, status) per sample, their run's row) of run `index` of DFKI's
    board (dfki_benchmark.DfkiScenario) through their interface, on the host's C regulator."""
    from pendubot_codegen.config import ConfigError
    from pendubot.integrations.dfki_benchmark import run_one
    from pendubot.integrations.double_pendulum import make_controller
    if board.measure != "angles":
        raise ConfigError(f"--scenario {board.source}: measure = {board.measure!r}; the "
                          "supervisor's PIL replays measured angles")
    ctl = make_controller(config, generated, board.measure, board.hold, supervisor="c")
    rec = _Recording(ctl.c)
    ctl.c = rec
    row = run_one(board, board.specs()[index], ctl)
    if ctl.restarts:
        raise ConfigError(f"--run = {index}: that run of {board.source} restarts the controller "
                          f"{ctl.restarts} times (their resets); the board replays one start: a "
                          "run of a board without resets (robustness_v2.toml, simulation_v2.toml)")
    c = rec.ctl
    flags = (int(c.restart_bad_guess), int(c.lmpc_until == "brake"))
    return c.spec, flags, np.array(rec.q, float), np.array(rec.out, float), row


def write_angles_header(route, q: np.ndarray, path: Path, flags=(0, 0)) -> None:
    """flags: pdb_route_spec_t's (restart_bad_guess, lmpc_until_brake)."""
    from pendubot_codegen.task import EQUILIBRIA
    names = tuple(EQUILIBRIA)
    legs = [names.index(n) for n in route.legs]
    n = len(legs) - 1
    dwell = route.dwells if route.dwells else (route.dwell,) * n
    rows = _rows(q).replace("nan", "NAN")
    path.write_text(
        "/* replayed by the route supervisor's PIL firmware; written by pendubot pil */\n"
        "#ifndef PDB_PIL_ROUTE_ANGLES_H\n#define PDB_PIL_ROUTE_ANGLES_H\n#include <math.h>\n"
        f"#define PDB_PIL_ROUTE_N {len(q)}\n"
        f"#define PDB_PIL_ROUTE_SPEC {{ {n}, {{ {', '.join(map(str, legs))} }}, "
        f"{{ {', '.join(repr(float(d)) for d in dwell)} }}, {route.settle!r}, "
        f"{route.tol_angle!r}, {route.tol_rate!r}, {route.leg_timeout!r}, {int(flags[0])}, "
        f"{int(flags[1])} }}\n"
        "/* the measured angles (q1, q2) of each sample, NAN: missing */\n"
        f"static const double PDB_PIL_ROUTE_Q[{len(q)}][2] = {{\n{rows}\n}};\n#endif\n")


def build_firmware(generated: Path, build_dir: Path, route, q: np.ndarray, flags=(0, 0)) -> Path:
    d = cross_build(generated, build_dir, lambda b: write_angles_header(
        route, q, b / "pdb_pil_route_angles.h", flags), "PDB_PIL_ROUTE_DIR", "pdb_pil_route")
    return d / "pdb_pil_route.elf"


def parse_output(lines: list[str], n: int) -> dict:
    rows = [ln.split()[1:] for ln in lines if ln.startswith("s ")]
    kv = {ln.split()[0]: ln.split()[1:] for ln in lines if ln.split() and ln.split()[0] in
          ("calib", "stack", "ws", "done")}
    if len(rows) != n or kv.get("done") != [str(n)]:
        raise RuntimeError(f"the route PIL firmware printed {len(rows)} of {n} samples: "
                           + " | ".join(lines[-5:]))
    check_calibration(kv["calib"])
    a = np.array(rows, float)
    return dict(u=a[:, 0], leg=a[:, 1].astype(int), source=a[:, 2].astype(int),
                status=a[:, 3].astype(int), ticks=a[:, 4], stack=int(kv["stack"][0]),
                ws_bytes=int(kv["ws"][0]))


def run_pil_route(cfg, generated: Path, build_dir: Path, route_lib: Path, scenario, index: int,
                  mhz: float = 480.0, config=None) -> dict:
    """Run `index` of `scenario` on the host's C supervisor (recorded), replayed on the board;
    the torques compared and the per-sample instruction counts by source. A DFKI board
    (dfki_benchmark.DfkiScenario) is flown by the regulator of `config` (its file)."""
    from pendubot_codegen.contract import check_generated
    from pendubot.cside.bench import stats
    check_generated(generated)
    from pendubot.integrations.dfki_benchmark import DfkiScenario
    regulator = isinstance(scenario, DfkiScenario)
    if regulator:
        route, flags, q, host, row = record_regulator(config, generated, scenario, index)
        host_class = "success" if row["success"] else "not at the goal"
    else:
        (route, q, host, row), flags = record(cfg, route_lib, scenario, index), (0, 0)
        host_class = row["class"]
    elf = build_firmware(generated, Path(build_dir) / "m7_route", route, q, flags)
    b = parse_output(run_qemu(elf, timeout_s=3600.0), len(q))
    ins = b["ticks"] * INSTRUCTIONS_PER_TICK
    by = {}
    for s, name in enumerate(SOURCES):
        m = b["source"] == s
        if m.any():
            by[name] = dict(samples=int(m.sum()), **stats(ins[m]))
    worst = float(ins.max())
    T = cfg.mpc.T
    return dict(
        board="mps2-an500 (Cortex-M7, fpv5-d16), QEMU", elf=str(elf),
        run=dict(scenario=str(scenario.source), index=index, legs=list(route.legs),
                 regulator=regulator, lmpc_until_brake=bool(flags[1]),
                 samples=len(q), missing_angles=int(np.count_nonzero(~np.isfinite(q).all(axis=1))),
                 host_class=host_class),
        torque_gap=float(np.abs(b["u"] - host[:, 0]).max()),
        legs_identical=bool(np.all(b["leg"] == host[:, 1].astype(int))),
        sources_identical=bool(np.all(b["source"] == host[:, 2].astype(int))),
        statuses_identical=bool(np.all(b["status"] == host[:, 3].astype(int))),
        instructions=dict(sample=stats(ins), by_source=by, worst=worst,
                          worst_sample_index=int(np.argmax(ins)), mhz=mhz,
                          worst_ms_at_mhz=worst / (mhz * 1e3), budget_T_at_mhz=T * mhz * 1e6,
                          within_T=bool(worst <= T * mhz * 1e6),
                          samples_over_T=int(np.count_nonzero(ins > T * mhz * 1e6))),
        sizes=image_sizes(elf), workspace_bytes=b["ws_bytes"], stack_measured_bytes=b["stack"],
        stack_static=worst_stack(Path(build_dir) / "m7_route", root="pdb_route_step_angles"))


def print_report(r: dict) -> None:
    ru, ins = r["run"], r["instructions"]
    print(f"board       {r['board']}")
    what = (f"regulator   at {ru['legs'][0]}" + (" behind the linear MPC" if ru["lmpc_until_brake"] else "")
            if ru.get("regulator") else f"route       {' -> '.join(ru['legs'])}")
    print(f"{what}: run {ru['index']} of {ru['scenario']}, "
          f"{ru['samples']} samples of measured angles ({ru['missing_angles']} missing), "
          f"host: {ru['host_class']}")
    print(f"torques     max |u_PIL - u_host| {r['torque_gap']:.1e}; legs identical: "
          f"{r['legs_identical']}, sources identical: {r['sources_identical']}, statuses "
          f"identical: {r['statuses_identical']}")

    def m(v):
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.0f}"
    print("instructions per sample (QEMU -icount, to one timer tick = 40): "
          + "; ".join(f"{k} ({v['samples']} samples) median {m(v['median'])}, max {m(v['max'])}"
                      for k, v in ins["by_source"].items()))
    print(f"at {ins['mhz']:g} MHz, one instruction per cycle (an estimate: confirm on the part): worst "
          f"sample {ins['worst_ms_at_mhz']:.2f} ms (sample {ins['worst_sample_index']}); T is "
          f"{ins['budget_T_at_mhz']:.0f} instructions: "
          + ("within T" if ins["within_T"] else f"NOT within T ({ins['samples_over_T']} of "
                                                 f"{ru['samples']} samples over)"))
    sz, st = r["sizes"], r["stack_static"]
    print(f"image       text {sz['text']} B, data {sz['data']} B, bss {sz['bss']} B; pdb_route_t "
          f"{r['workspace_bytes']} B")
    print(f"stack       measured high-water {r['stack_measured_bytes']} B below main; static, "
          f"pdb_route_step_angles: {st['without_recursion']} B without recursion, "
          f"+{st['bytes_per_recursion_level']} B per level of DAQP's pivoting recursion")

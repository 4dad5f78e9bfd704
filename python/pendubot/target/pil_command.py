"""`pendubot pil`: the controller on a Cortex-M7 under QEMU beside the Python reference and the host C.
"""
from __future__ import annotations

import math
from pathlib import Path

from pendubot_codegen.config import ConfigError

from pendubot.command_common import (check_seed, generated_hash, generated_lib, load_design,
                                     linear_mpc_options, route_options)


def cmd_pil(args) -> int:
    from pendubot.target import pil
    from pendubot.sim.simulate import write_json
    from pendubot.cside.verify import TORQUE_GAP, random_cases, reference_run
    cfg, d = load_design(args)
    if getattr(args, "supervisor", False):
        return cmd_pil_route(cfg, d, args)
    for opt in ("scenario", "run"):
        if getattr(args, opt, None) is not None:
            raise ConfigError(f"--{opt}: with --supervisor only (the route supervisor's PIL)")
    legs, dwell = route_options(args, cfg)
    linear_mpc_options(args, cfg, {"cases": 200, "seed": 0})
    if cfg.controller.kind == "nmpc":
        return cmd_pil_nmpc(cfg, d, args, legs, dwell)
    if args.cases < 0:
        raise ConfigError(f"--cases = {args.cases!r}: must be >= 0")
    if not (math.isfinite(args.mhz) and args.mhz > 0):
        raise ConfigError(f"--mhz = {args.mhz!r}: must be a finite number > 0")
    check_seed(args.seed)
    generated = Path(args.generated)
    generated_lib(d, generated)          # the hash check, and the host build to compare with
    r = pil.run_pil(d, generated, Path(args.build_dir), reference_run(d), random_cases(d, args.cases, args.seed),
                    mhz=args.mhz)
    cl, cs, h, sz, st = r["closed_loop"], r["cases"], r["host"], r["sizes"], r["stack_static"]
    ok = (cl["max_torque_gap"] <= TORQUE_GAP and cs["max_torque_gap"] <= TORQUE_GAP
          and cl["max_torque_gap"] <= h["closed_loop_max_torque_gap"]
          and cs["max_torque_gap"] <= h["cases_max_torque_gap"] and cl["mode_mismatches"] == 0
          and r["angle_step"]["max_torque_gap"] <= TORQUE_GAP and r["angle_step"]["mode_mismatches"] == 0)
    r["passed"] = ok
    print(f"board       {r['board']}")
    print(f"closed loop {cl['steps']} steps: max |u_PIL - u_Py| {cl['max_torque_gap']:.1e} "
          f"(host C {h['closed_loop_max_torque_gap']:.1e}), modes identical: {cl['mode_mismatches'] == 0}")
    print(f"cases       {cs['n']} balancing cases from a cold start: max |u_PIL - u_Py| "
          f"{cs['max_torque_gap']:.1e} (host C {h['cases_max_torque_gap']:.1e}); "
          f"QP iterations max {cs['qp_iterations_max']}, infeasible {cs['infeasible']}")
    print(f"PIL vs host C: max |difference| {h['max_abs_difference_to_pil']:.1e}")
    an = r["angle_step"]
    print(f"angle step  {an['steps']} steps on 8000-count angles, estimator {an['estimator']}: max "
          f"|u_PIL - u_Py| {an['max_torque_gap']:.1e}, modes identical: {an['mode_mismatches'] == 0}; "
          f"instructions, balancing median {an['instructions_balancing_median'] or 0:.0f}, "
          f"max {an['instructions_max']:.0f}; static stack of pdb_step_angles "
          f"{an['stack_static']['without_recursion']} B without recursion")
    print(f"image       text {sz['text']} B, data {sz['data']} B, bss {sz['bss']} B")
    print(f"stack       measured high-water {r['stack_measured_bytes']} B below main (pdb_step, pdb_step_angles and "
          f"the harness's loop); static, pdb_step: {st['without_recursion']} B without recursion, "
          f"+{st['bytes_per_recursion_level']} B per level of DAQP's pivoting recursion")
    ins = r["instructions"]

    def n(v):
        return "-" if v is None else f"{v:.0f}"
    print(f"instructions per step (QEMU -icount, to one timer tick = 40): swing-up median "
          f"{n(ins['swingup']['median'])}, max {n(ins['swingup']['max'])}; balancing median "
          f"{n(ins['balancing']['median'])}, max {n(ins['balancing']['max'])}; cases median "
          f"{n(ins['cases']['median'])}, solved max {n(ins['cases_solved']['max'])} "
          f"({ins['iterations_solved_max']} iterations), infeasible max "
          f"{n(ins['cases_infeasible']['max'])} ({ins['iterations_infeasible_max']} iterations)")
    if ins["per_iteration"] is not None:
        how = "measured" if ins["at_cap_measured"] else "extrapolated"
        big = ins["per_iteration_large_working_set"]
        print(f"             per QP iteration: at most {ins['per_iteration']:.0f} averaged over a solve"
              + (f", {big:.0f} on a large working set (the sweep's steepest slope)" if big else "")
              + f"; at the cap of {ins['cap']} iterations {ins['at_cap']:.0f} ({how})")
    if ins["sweep"]:
        print("cap sweep    the cases again under a smaller cap, worst step (cases that reached it): "
              + ", ".join(f"{c['cap']}: {c['worst']} ({c['capped']})" for c in ins["sweep"]))
    fit = ins["cap_within_T_at_mhz"]
    print(f"at {ins['mhz']:g} MHz, one instruction per cycle (an estimate: confirm on the part): worst step "
          f"{ins['worst_ms_at_mhz']:.2f} ms"
          + (f", a step at the cap {ins['cap_ms_at_mhz']:.2f} ms" if ins["at_cap"] is not None else "")
          + f"; T = {d.config.mpc.T * 1e3:g} ms is {ins['budget_at_mhz']:.0f} instructions; "
          + (f"the largest swept cap that fits it: {fit}" if fit is not None
             else "none of the swept caps fits it" if ins["sweep"]
             else "no smaller cap swept (no case went past one)")
          + (f"; the conservative cap (every iteration at the largest cost): {ins['cap_conservative_at_mhz']}"
             if ins["cap_conservative_at_mhz"] is not None else ""))
    print("passed" if ok else "FAILED: the PIL torques differ more than the host C's")
    if args.json:
        write_json(r, args.json)
        print(f"wrote {args.json}")
    return 0 if ok else 1


def cmd_pil_nmpc(cfg, d, args, legs: tuple, dwell: float) -> int:
    """The NMPC's PIL (target/pil_nmpc.py): the host C's calls along a route on the board."""
    import sys
    from pendubot.sim.simulate import write_json
    from pendubot.target import pil_nmpc
    pil_nmpc.check_mhz(args.mhz)
    generated = Path(args.generated)
    generated_hash(d, generated)          # damaged, or from another design: refused

    def progress(leg, k):
        if k % 100 == 0:
            print(f"\r  host C route, leg {leg + 1}/{len(legs) - 1}: {k} samples", end="",
                  file=sys.stderr, flush=True)
    r = pil_nmpc.run_pil_nmpc(cfg, generated, Path(args.build_dir), legs, dwell, mhz=args.mhz,
                              progress=progress)
    print(file=sys.stderr)
    g = r["torque_gap"]
    ro = r["route"]
    ok = (ro["complete"] and ro["python_complete"] and ro["samples"] == ro["python_samples"]
          and r["statuses_identical"] and g["pil_vs_host_c"] <= TORQUE_GAP_NMPC
          and g["host_c_vs_python"] <= TORQUE_GAP_NMPC
          and g["task_leg_host_c_vs_python"] <= TORQUE_GAP_NMPC
          and g["cold_host_c_vs_python"] <= TORQUE_GAP_NMPC)
    r["passed"] = ok
    pil_nmpc.print_report(r, cfg.nmpc.resolved(cfg.mpc).dt)
    print("passed" if ok else "FAILED: the board's torques, statuses or the route differ from the "
          "host's (see above)")
    if args.json:
        write_json(r, args.json)
        print(f"wrote {args.json}")
    return 0 if ok else 1


#: N m: the NMPC's C against the Python RTI along closed loops (issue 20), and the board's
#: against the host's
TORQUE_GAP_NMPC = 1e-9


#: the route scenario whose run the supervisor's PIL replays by default (issue 18's up-up rig)
DEFAULT_SUPERVISOR_SCENARIO = "configs/campaigns/route_rig_top.toml"


def cmd_pil_route(cfg, d, args) -> int:
    """The route supervisor's PIL (target/pil_route.py): a rig's measured angles on the board."""
    from pendubot.nmpc.route_campaign import route_library
    from pendubot.sim.scenario import load_scenario
    from pendubot.sim.simulate import write_json
    from pendubot.target import pil_nmpc, pil_route
    from pendubot.integrations.dfki_command import split_scenarios
    from pendubot_codegen.route_export import regulator_unsupported, unsupported
    if args.scenario and not Path(args.scenario).is_file():
        raise ConfigError(f"--scenario = {args.scenario!r}: no such file (a route scenario, "
                          "configs/campaigns/route*.toml, or a DFKI board, configs/campaigns/dfki/)")
    board = bool(args.scenario) and bool(split_scenarios([args.scenario])[0])
    why = (regulator_unsupported if board else unsupported)(cfg)
    if why:
        hint = ""
        if cfg.controller.kind != "nmpc":
            hint = " (e.g. --config configs/route.toml, or configs/dfki_nmpc.toml with a DFKI board)"
        elif not board and not regulator_unsupported(cfg):
            hint = (" (its regulator flies a DFKI board: --scenario "
                    "configs/campaigns/dfki/robustness_v2.toml --run 111)")
        raise ConfigError(f"--supervisor with {cfg.source}"
                          + (f" and --scenario {args.scenario}" if args.scenario else "")
                          + f": {why}{hint}")
    for opt in ("route", "dwell", "cases", "seed"):
        if getattr(args, opt, None) is not None:
            raise ConfigError(f"--{opt}: not with --supervisor (the route and its dwells are the "
                              "scenario's run)")
    pil_nmpc.check_mhz(args.mhz)
    index = 0 if args.run is None else args.run
    if board:   # DFKI's board: their run through their interface, the regulator's C
        from pendubot.integrations.dfki_benchmark import load_dfki_scenario
        sc = load_dfki_scenario(Path(args.scenario))
        runs = len(sc.specs())
    else:
        sc = load_scenario(Path(args.scenario or DEFAULT_SUPERVISOR_SCENARIO))
        if not sc.is_route:
            raise ConfigError(f"--scenario {sc.source}: not a route scenario (no [route] table) "
                              "nor a DFKI board (configs/campaigns/dfki/)")
        runs = sc.campaign.runs
    if not 0 <= index < runs:
        raise ConfigError(f"--run = {index!r}: the scenario has runs 0..{runs - 1}")
    lib, _ = generated_lib(d, Path(args.generated))   # the hash check, and the host build
    r = pil_route.run_pil_route(cfg, Path(args.generated), Path(args.build_dir),
                                route_library(lib), sc, index, mhz=args.mhz, config=args.config)
    ok = (r["torque_gap"] <= pil_route.TORQUE_GAP and r["legs_identical"]
          and r["sources_identical"] and r["statuses_identical"])
    r["passed"] = ok
    pil_route.print_report(r)
    print("passed" if ok else f"FAILED: the board's torques (more than {pil_route.TORQUE_GAP:g} N m "
          "apart), legs, sources or statuses differ from the host's")
    if args.json:
        write_json(r, args.json)
        print(f"wrote {args.json}")
    return 0 if ok else 1

"""`pendubot verify`: the generated C beside the Python reference, as a gap table.
"""
from __future__ import annotations

from pathlib import Path

from pendubot_codegen.config import ConfigError

from pendubot.command_common import (check_seed, generated_hash, generated_lib, load_design,
                                     linear_mpc_options, print_gap_table, route_options)


def _verify_rows(r: dict) -> list[tuple[str, str, str, str, bool]]:
    """(check, measure, value, limit, passed) for the gap table."""
    rows = []
    m = r["model"]
    rows.append(("model: f, jac, rk4, energies", f"max relative gap, {m['states']} states",
                 f"{max(m['max_rel_gap'].values()):.1e}", f"{m['threshold']:.0e}", m["passed"]))
    for rp in r["replay"]:
        if rp.get("skipped"):
            rows.append((f"replay ({rp['run']})", rp["skipped"], "-", "-", None))
            continue
        extra = "modes identical" if rp["mode_mismatches"] == 0 else f"{rp['mode_mismatches']} modes differ"
        if rp["tool_reports"]:
            extra += f"; report: {rp['first_report'][:60]}"
        rows.append((f"replay ({rp['run']})", f"max |u_C - u_Py|, {rp['steps']} steps; {extra}",
                     f"{rp['max_torque_gap']:.1e}", f"{rp['threshold']:.0e}", rp["passed"]))
    for ra in r.get("angles", []):
        extra = "modes identical" if ra["mode_mismatches"] == 0 else f"{ra['mode_mismatches']} modes differ"
        if ra["tool_reports"]:
            extra += f"; report: {ra['first_report'][:60]}"
        rows.append((f"angle step ({ra['run']})", f"max |u_C - u_Py|, estimator {r['estimator']}, "
                     f"{ra['steps']} steps on {ra['counts']}-count angles; {extra}",
                     f"{ra['max_torque_gap']:.1e}", f"{ra['threshold']:.0e}", ra["passed"]))
    q = r["random"]
    rows.append(("random states", f"max |u_C - u_Py|, {q['states']} states",
                 f"{q['max_torque_gap']:.1e}", f"{q['torque_threshold']:.0e}",
                 q["max_torque_gap"] <= q["torque_threshold"] and q["status_mismatches"] == 0))
    rows.append(("random states", "max |f_C - f*| vs qpOASES, solved QPs",
                 f"{q['max_solution_gap_vs_exact']:.1e}", f"{q['solution_threshold']:.0e}",
                 q["max_solution_gap_vs_exact"] <= q["solution_threshold"] and q["exact_solve_failures"] == 0))
    a = q["states_with_active_rows"]
    rows.append(("random states", "states with active rows: " + ", ".join(f"{k} {v}" for k, v in a.items()),
                 "", "each > 0", all(v > 0 for v in a.values())))
    rows.append(("random states", "outcomes: " + ", ".join(f"{k} {v}" for k, v in q["outcomes"].items()),
                 "", "", True))
    tr = r["transients"]
    rows.append(("balancing transients", f"max |u_C - u_Py|, {tr['runs']} runs, {tr['qp_steps']} "
                 "consecutive warm-started QP steps", f"{tr['max_torque_gap']:.1e}",
                 f"{tr['threshold']:.0e}", tr["passed"]))
    k = r["catch"]
    rows.append(("catch decision", f"{k['states']} states in the enter box: {k['caught']} caught, "
                 f"{k['refused']} refused (predictive check: {k['catch_steps']} steps); "
                 f"{k['mode_mismatches']} modes differ; max |u_C - u_Py|",
                 f"{k['max_torque_gap']:.1e}", f"{k['threshold']:.0e}", k["passed"]))
    c = r["closed_loop"]

    def t(v):
        return "never" if v is None else f"{v:.2f} s"
    rows.append(("closed loop", f"switch time Python {t(c['switch_time_python_s'])}, C {t(c['switch_time_c_s'])}; "
                 f"balanced {c['balanced_python']}/{c['balanced_c']}", "", "same", c["passed"]))
    rows.append(("closed loop", "max state gap before the first switch",
                 f"{c['max_state_gap_before_switch']:.1e}", "", True))
    g = r.get("rig")
    if g:
        mg = g["max_gap"]
        rows.append(("campaign rig (pdb_campaign)", f"max gap of state, measurement, torque over the "
                     f"first {g['seconds']:g} s, {g['runs']} runs of verify's rig"
                     + (f" (half glitching: {g['glitches']} glitches)" if g.get("glitches") else ""),
                     f"{max(mg['state'], mg['measurement'], mg['torque']):.1e}",
                     f"{g['threshold']:.0e}", g["passed"]))
        rows.append(("campaign rig (pdb_campaign)", "truth plant steps vs CasADi RK4, relative",
                     f"{mg['plant']:.1e}", f"{g['plant_threshold']:.0e}", mg["plant"] <= g["plant_threshold"]))
        rows.append(("campaign rig (pdb_campaign)", f"same failure class, {g['agreeing_runs']} runs "
                     "that agree to the end" + ("" if g["sanitized_same"] is None else
                     "; ASan/UBSan build: same results" if g["sanitized_same"] else "; ASan/UBSan build DIFFERS"),
                     f"{g['same_class']}/{g['agreeing_runs']}", "all", g["same_class"] == g["agreeing_runs"]
                     and g["sanitized_same"] is not False))
    return rows


def cmd_verify(args) -> int:
    from pendubot.cside import verify as V
    from pendubot.sim.simulate import write_json
    cfg, d = load_design(args)
    legs, dwell = route_options(args, cfg)
    linear_mpc_options(args, cfg, {"states": 1000, "seed": 0})
    if cfg.controller.kind == "nmpc":
        return cmd_verify_nmpc(cfg, d, args, legs, dwell)
    if args.states < 1:
        raise ConfigError(f"--states = {args.states!r}: must be >= 1")
    check_seed(args.seed)
    generated = Path(args.generated)
    lib, h = generated_lib(d, generated)
    traj = V.reference_run(d)
    r = {"generated": str(generated), "design_hash": h, "config": cfg.source}
    r["model"] = V.check_model(lib, d, n=args.states, seed=args.seed)
    r["replay"] = [V.check_replay(lib.parent / "pdb_replay", traj, name="plain")]
    if args.no_sanitizers:
        r["replay"].append(dict(run="ASan/UBSan", skipped="skipped (--no-sanitizers)", passed=None))
    else:
        san_lib, _ = generated_lib(d, generated, sanitize=True)
        r["replay"].append(V.check_replay(san_lib.parent / "pdb_replay", traj, name="ASan/UBSan"))
    vg = V.valgrind_wrapper()
    if vg is None or args.no_sanitizers:
        why = "skipped (--no-sanitizers)" if args.no_sanitizers else "skipped (valgrind not installed)"
        r["replay"].append(dict(run="valgrind memcheck", skipped=why, passed=None))
    else:
        r["replay"].append(V.check_replay(lib.parent / "pdb_replay", traj, wrapper=vg,
                                          name="valgrind memcheck"))
    angle_run = V.reference_angle_run(d)
    r["angles"] = [V.check_replay_angles(lib.parent / "pdb_replay", angle_run, name="plain")]
    if not args.no_sanitizers:
        r["angles"].append(V.check_replay_angles(san_lib.parent / "pdb_replay", angle_run,
                                                 name="ASan/UBSan"))
        if vg is not None:
            r["angles"].append(V.check_replay_angles(lib.parent / "pdb_replay", angle_run,
                                                     wrapper=vg, name="valgrind memcheck"))
    r["estimator"] = d.config.estimator.kind
    r["random"] = V.check_random(lib, d, h, n=args.states, seed=args.seed)
    r["transients"] = V.check_transients(lib, d, h, seed=args.seed)
    r["catch"] = V.check_catch(lib, d, h, seed=args.seed)
    r["closed_loop"] = V.check_closed_loop(lib, d, h, traj)
    san_exe = None if args.no_sanitizers else generated_lib(d, generated, sanitize=True)[0].with_name("pdb_campaign")
    r["rig"] = V.check_rig(lib.with_name("pdb_campaign"), d, san_exe=san_exe)
    r["passed"] = print_gap_table(f"verify {generated} (design {h[:12]}...) against the Python "
                                  "reference", _verify_rows(r))
    if args.json:
        write_json(r, args.json)
        print(f"wrote {args.json}")
    return 0 if r["passed"] else 1


def cmd_verify_nmpc(cfg, d, args, legs: tuple, dwell: float) -> int:
    """The NMPC's gap table (cside/verify_nmpc.py): C against the Python RTI along a route,
    plain and sanitized; the RTI against IPOPT's NLP; the failure paths."""
    from pendubot.cside import verify_nmpc as VN
    from pendubot.sim.simulate import write_json
    generated = Path(args.generated)
    h = generated_hash(d, generated)
    build_dir = Path(args.build_dir)
    route, snaps, ocp = VN.route_gap(cfg, generated, build_dir / "plain", legs, dwell)
    u_c = route.pop("u_c")
    r = {"generated": str(generated), "design_hash": h, "config": cfg.source, "route": route,
         "legs": list(legs), "dwell_s": dwell}
    if args.no_sanitizers:
        r["sanitized"] = dict(skipped="skipped (--no-sanitizers)", passed=None)
    else:
        r["sanitized"] = VN.sanitized_route(str(cfg.source), generated, build_dir / "san", legs,
                                            dwell, u_c)
    r["nlp"] = VN.nlp_gap(snaps)
    from pendubot.cside.nmpc_cbinding import load_generated
    lib = load_generated(ocp, generated, build_dir / "plain")
    r["task_leg"] = VN.task_leg_gap(cfg, lib, ocp)
    r["cold"] = VN.cold_gap(cfg, lib, ocp)
    r["failure_paths"] = VN.failure_paths(lib, ocp)
    from pendubot_codegen.route_export import unsupported
    est_lib = None
    if not unsupported(cfg):   # the two libraries the supervisor's check loads, and no more
        from pendubot.cside.build import build_folder
        for target in ("pdb_shared", "pdb_route_shared"):
            est_lib = build_folder(generated, build_dir / "supervisor", target=target) / "libpdb.so"
    r["supervisor"] = VN.supervisor_gap(cfg, generated, est_lib, lib)
    ro, sa, nl, fp, tl = r["route"], r["sanitized"], r["nlp"], r["failure_paths"], r["task_leg"]
    rows = [("route (C vs Python RTI)", f"max |u_C - u_Py|, {ro['samples']} samples of "
             f"{' -> '.join(legs)}; complete C {ro['complete_c']}, Python {ro['complete_python']}",
             f"{ro['max_torque_gap']:.1e}", f"{ro['threshold']:.0e}", ro["passed"]),
            ("the folder's constants", f"max |u_C - u_Py|, {tl['samples']} samples from hanging to "
             f"{cfg.task.equilibrium}, the C on its generated x_ref, u_ref, P, Q, R (no reference "
             "or weights handed to it)", f"{tl['max_torque_gap']:.1e}", f"{tl['threshold']:.0e}",
             tl["passed"]),
            ("cold samples", f"max |u_C - u_Py|, {r['cold']['samples']} random states, a reset and "
             f"one sample each ({r['cold']['capped']} ended at the QP's cap of {ocp.qp_max_iter}, "
             "its iterate taken)",
             f"{r['cold']['max_torque_gap']:.1e}", f"{r['cold']['threshold']:.0e}", r["cold"]["passed"])]
    if sa.get("skipped"):
        rows.append(("route, ASan/UBSan build", sa["skipped"], "-", "-", None))
    else:
        rows.append(("route, ASan/UBSan build", "max |u_san - u_plain|"
                     + (f"; report: {sa['report'][:60]}" if sa["report"] else "; no report"),
                     "-" if sa["max_torque_gap"] is None else f"{sa['max_torque_gap']:.1e}",
                     f"{sa['threshold']:.0e}", sa["passed"]))
    sv = r["supervisor"]
    if sv.get("skipped"):
        rows.append(("route supervisor (C vs Python)", sv["skipped"], "-", "-", None))
    else:
        rows.append(("route supervisor (C vs Python)", f"max |u_C - u_Py|, {sv['samples']} samples of "
                     f"run {sv['index']} of {sv['scenario']} from encoder angles ({sv['legs_reached_c']} "
                     f"of {sv['legs']} legs reached); legs and statuses identical: "
                     f"{sv['legs_and_statuses_identical']}", f"{sv['max_torque_gap']:.1e}",
                     f"{sv['threshold']:.0e}", sv["passed"]))
    st = ", ".join(f"{k} {v}" for k, v in nl["statuses"].items())
    rows.append(("RTI vs converged NLP", f"|u_RTI - u_IPOPT| at {nl['converged']} of {nl['samples']} "
                 f"samples of the route (IPOPT: {st}), median {nl['median_torque_gap'] or 0:.1e}; "
                 "the gap reported, not a limit", "-" if nl["max_torque_gap"] is None
                 else f"{nl['max_torque_gap']:.1e}", ">= 1 solved", nl["converged"] > 0))
    rows.append(("failure paths", f"feedback before reset: status {fp['before_reset']}; NaN "
                 f"measurement: status {fp['nan_step']}, torque {fp['nan_torque']:.3g} N m; then "
                 f"status {fp['after']}", "", "documented", fp["passed"]))
    r["passed"] = print_gap_table(f"verify {generated} (design {h[:12]}..., NMPC N = {ocp.N}) "
                                  "against the Python RTI", rows)
    if args.json:
        write_json(r, args.json)
        print(f"wrote {args.json}")
    return 0 if r["passed"] else 1

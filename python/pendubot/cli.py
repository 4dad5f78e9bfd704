"""`pendubot`: the command line of the toolchain.

    pendubot design    [--config F] [--out DIR]            design.json and its key numbers
    pendubot generate  [--config F] [--out DIR]            C code into generated/ (or DIR)
    pendubot build     [--generated DIR] [--sanitize]      CMake: static + shared library, C self-test
    pendubot simulate  [--config F] [--duration S] [--out DIR]   closed loop, CSV, metrics, figures
    pendubot campaign  --scenario F [--runs N] [--workers W | --scheduler A]  imperfect rigs, on Dask
    pendubot campaign  --replay DIR --run I                     one campaign run again, C and Python
    pendubot verify    [--config F] [--generated DIR] [--json F]  C vs Python gap table
    pendubot bench     [--config F] [--generated DIR] [--json F]  C step time, iterations, memory
    pendubot target run [--driver sim|udp] [--duration S] [--out DIR]  the real-time target
    pendubot target run --excite DIR [--driver sim|udp] [--scenario F --run I] --out DIR  an experiment on it
    pendubot pil       [--config F] [--generated DIR] [--json F]  the controller on a Cortex-M7 (QEMU)
    pendubot excite    [--config F] [--kind K] --out DIR          an excitation experiment (simulated rig)
    pendubot excite    [--config F] [--kind K] --emit-c DIR       the same experiment as C data for the target
    pendubot identify  --data CSV... [--config F] --out DIR       the plant's parameters from its data

Exit codes: 0 success, 1 the run failed its success criteria (or a build or a
tool failed: said in full), 2 bad input (configuration, arguments, a design stage
that fails on the configuration, or a generated folder that is damaged, changed since
`pendubot generate` or made from another configuration; one line on stderr names it).
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from pendubot_codegen.config import ConfigError, load_config


def _design(args):
    from pendubot_codegen.design import make_design
    cfg = load_config(args.config)
    return cfg, make_design(cfg)


def cmd_design(args) -> int:
    from pendubot_codegen.contract import design_json
    cfg, d = _design(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    text = design_json(d)
    (out / "design.json").write_text(text, encoding="utf-8")
    eig = np.linalg.eigvals(d.Phi)
    np.set_printoptions(precision=6, suppress=False, linewidth=120)
    print(f"config      {cfg.source}")
    print(f"plant       x* = (-pi/2, 0, pi, 0), T = {cfg.mpc.T} s, N = {d.N}")
    print(f"LQ gain     K_lq = {d.K_lq.ravel()}   (u = K x)")
    print(f"MPC gain    K    = {d.K.ravel()}" + ("   (last: integrator of q1)" if d.integral else ""))
    print("eig(Phi)    " + ", ".join(f"{e.real:.6f}{e.imag:+.6f}j" for e in eig)
          + f"   max |.| = {np.abs(eig).max():.6f}")
    print(f"terminal    {d.W.shape[0]} faces, modes " + ", ".join(
        f"{'pair' if m.sides > 2 else 'real'}({m.sides} sides)" for m in d.terminal_modes)
        + f", alpha_hi = {np.array2string(d.alpha_hi, precision=5)}")
    print(f"QP          {d.N} variables, {d.n_rows} rows "
          f"({d.N} amplitude, {d.Mdu.shape[0]} rate, {d.W.shape[0]} terminal), S = {d.s:.6f} I")
    print(f"wrote       {out / 'design.json'}")
    return 0


def _summary_lines(m: dict) -> list[str]:
    st = m["switch_time_s"]
    return [
        f"switch to balancing at  {st:.2f} s" if st is not None else "never switched to balancing",
        f"balanced to the end     {'yes' if m['balanced'] else 'NO'}",
        "final error (q1,dq1,q2,dq2) " + ", ".join(f"{e:+.2e}" for e in m["final_error"]),
        f"max |u|                 {m['max_abs_u']:.6f} N m",
        f"max |du| balancing      {m['max_abs_du_balancing']:.6f} N m/sample",
        f"QP iterations max       {m['qp_iterations_max']}",
        f"mode switches           {m['mode_switches']}",
    ]


def _check_number(option: str, v: float, lo: float, hi: float, unit: str) -> None:
    if not (math.isfinite(v) and lo <= v <= hi):
        raise ConfigError(f"{option} = {v!r}: must be finite, from {lo:g} to {hi:g} {unit}")


def _check_seed(v: int) -> None:
    if not 0 <= v < 2**32:
        raise ConfigError(f"--seed = {v!r}: must be 0 to 2**32 - 1")


def _generated_lib(d, generated: Path, sanitize: bool = False):
    """(shared library, design hash) of `generated`, built if needed; refused when
    the folder was generated from another design than d."""
    from pendubot.cside.build import build
    have = _generated_hash(d, generated)
    return build(generated, sanitize=sanitize), have


def _generated_hash(d, generated: Path) -> str:
    """The design hash of `generated`; refused (ConfigError) when the folder is damaged
    or was generated from another design than d."""
    from pendubot_codegen.contract import check_generated, content_hash, design_dict
    gen_json = generated / "design.json"
    if not gen_json.is_file():
        raise ConfigError(f"--generated = {str(generated)!r}: no design.json there "
                          "(run `pendubot generate --out DIR` first)")
    # the manifest's digests and design.json's hash over its content (tampering, damage)
    have = check_generated(generated)["hash"]
    want = content_hash(design_dict(d))
    if want != have:
        made_from = "another configuration"
        header = generated / "pdb_data.h"
        if header.is_file():
            for line in header.read_text().splitlines()[:6]:
                if "Configuration:" in line:
                    made_from = line.split("Configuration:", 1)[1].strip()
        raise ConfigError(
            f"--generated = {str(generated)!r}: holds design {have[:12]}... made from {made_from}, "
            f"but the configuration {Path(d.config.source).name} gives {want[:12]}...: pass the "
            f"--config it was made from, or regenerate it (pendubot generate --config ... --out {generated})")
    return have


def _c_controller(d, generated: Path):
    """The generated C controller for design d, built from `generated` if needed."""
    from pendubot.cside.cbinding import CController
    lib, have = _generated_lib(d, generated)
    return CController(lib, have)


def cmd_simulate(args) -> int:
    from pendubot.sim import plots
    from pendubot.reference.controller import Controller
    from pendubot.sim.simulate import initial_state, metrics, simulate, write_csv, write_json
    cfg, d = _design(args)
    duration = args.duration if args.duration is not None else cfg.simulation.duration
    if not duration > 0:
        raise ConfigError(f"--duration = {duration!r}: must be > 0")
    _check_number("--duration", duration, 1e-3, 3600.0, "s of simulated time")
    for name, lim, unit in (("touch_q2", math.pi, "rad"), ("touch_dq2", 100.0, "rad/s")):
        v = getattr(args, name)
        if v is not None:
            _check_number("--" + name.replace("_", "-"), v, -lim, lim, unit)
    if args.controller == "c":
        ctrl = _c_controller(d, Path(args.generated))
    else:
        ctrl = Controller(d)
    traj = simulate(cfg, ctrl, initial_state(cfg, args.touch_q2, args.touch_dq2), duration)
    m = metrics(traj, cfg)
    m["controller"] = args.controller
    m["config"] = cfg.source
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(traj, out / "trajectory.csv")
    write_json(m, out / "metrics.json")
    plots.fig6(traj, out / "fig6_states.png", title=f"pendubot swing-up and MPC balancing ({Path(cfg.source).name})")
    plots.fig5(traj, cfg.plant, out / "fig5_snapshots.png")
    for line in _summary_lines(m):
        print(line)
    print(f"wrote {out}/trajectory.csv, metrics.json, fig6_states.png, fig5_snapshots.png")
    return 0 if m["balanced"] else 1


def cmd_campaign(args) -> int:
    from pendubot.sim import campaign_command as C
    from pendubot.sim.campaign import campaign_exe
    from pendubot.sim.scenario import load_scenario
    from pendubot.sim.campaign_report import markdown_table, table_lines
    if args.replay and args.run is None:
        raise ConfigError("--replay needs --run I (the run's index)")
    if args.run is not None and not args.replay:
        raise ConfigError(f"--run = {args.run!r}: only with --replay DIR")
    if args.replay and args.scenario:
        raise ConfigError("--replay takes the scenario from its folder: drop --scenario")
    if not 0.0 <= args.require <= 1.0:
        raise ConfigError(f"--require = {args.require!r}: must be a rate in [0, 1]")
    if args.table and not Path(args.table).resolve().parent.is_dir():
        raise ConfigError(f"--table = {args.table!r}: its folder does not exist")
    if not args.replay and not args.scenario:
        raise ConfigError("--scenario FILE is needed (the library: configs/campaigns/*.toml)")
    # every scenario and number checked before anything is built or run
    scenarios = [load_scenario(f) for f in (args.scenario or [])]
    if args.workers is not None and not 1 <= args.workers <= 256:
        raise ConfigError(f"--workers = {args.workers!r}: must be in [1, 256]")
    if args.chunk is not None and not 1 <= args.chunk <= 100_000:
        raise ConfigError(f"--chunk = {args.chunk!r}: must be in [1, 100000]")
    if args.runs is not None and not 1 <= args.runs <= 10_000_000:
        raise ConfigError(f"--runs = {args.runs!r}: must be in [1, 10000000]")
    if args.worst < 0:
        raise ConfigError(f"--worst = {args.worst!r}: must be >= 0")
    if len(scenarios) > 1 and args.inject:
        raise ConfigError("--inject works with one --scenario")
    injects = [C.parse_inject(args.inject, args.runs or sc.campaign.runs) for sc in scenarios]
    cfg, d = _design(args)
    generated = Path(args.generated)
    lib, have = _generated_lib(d, generated)
    exe = campaign_exe(lib)
    if args.replay:
        dest = Path(args.out) if args.out else Path(args.replay) / "replay"
        r = C.replay(Path(args.replay), args.run, d, exe, have, dest)
        for line in C.replay_lines(r, dest):
            print(line)
        g = r["gap"]
        return 0 if g["ok"] else 1
    summaries, worst_rate = [], 1.0
    for sc, inject in zip(scenarios, injects):
        runs = args.runs if args.runs is not None else sc.campaign.runs
        base = Path(args.out or "out/campaign")
        out = base if (args.out and len(scenarios) == 1) else base / sc.name
        s = C.run_scenario(sc, d, exe, have, out, runs, args.workers, args.scheduler, args.chunk,
                           inject, args.csv, not args.no_progress, args.worst, generated)
        for line in table_lines(s) + C.written_lines(s, out, args.csv):
            print(line)
        summaries.append(s)
        worst_rate = min(worst_rate, s["success_rate"])
        if s["interrupted"]:
            print("interrupted: the runs that finished are kept", file=sys.stderr)
            return 130
    if len(summaries) > 1 or args.table:
        table = markdown_table(summaries)
        print()
        print("\n".join(table))
        if args.table:
            Path(args.table).write_text("\n".join(table) + "\n", encoding="utf-8")
            print(f"wrote {args.table}")
    return 0 if worst_rate >= args.require else 1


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
    cfg, d = _design(args)
    if args.states < 1:
        raise ConfigError(f"--states = {args.states!r}: must be >= 1")
    _check_seed(args.seed)
    generated = Path(args.generated)
    lib, h = _generated_lib(d, generated)
    traj = V.reference_run(d)
    r = {"generated": str(generated), "design_hash": h, "config": cfg.source}
    r["model"] = V.check_model(lib, d, n=args.states, seed=args.seed)
    r["replay"] = [V.check_replay(lib.parent / "pdb_replay", traj, name="plain")]
    if args.no_sanitizers:
        r["replay"].append(dict(run="ASan/UBSan", skipped="skipped (--no-sanitizers)", passed=None))
    else:
        san_lib, _ = _generated_lib(d, generated, sanitize=True)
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
    san_exe = None if args.no_sanitizers else _generated_lib(d, generated, sanitize=True)[0].with_name("pdb_campaign")
    r["rig"] = V.check_rig(lib.with_name("pdb_campaign"), d, san_exe=san_exe)
    rows = _verify_rows(r)
    r["passed"] = all(row[4] is not False for row in rows)   # None: skipped
    w = max(len(row[0]) for row in rows)
    print(f"verify {generated} (design {h[:12]}...) against the Python reference")
    print(f"{'check':<{w}}  {'value':>8}  {'limit':>8}  result  measure")
    for check, measure, value, limit, ok in rows:
        print(f"{check:<{w}}  {value:>8}  {limit:>8}  {'skip' if ok is None else 'pass' if ok else 'FAIL':<6}  {measure}")
    skipped = sum(row[4] is None for row in rows)
    print(("all checks passed" if r["passed"] else "SOME CHECKS FAILED")
          + (f" ({skipped} skipped)" if skipped else ""))
    if args.json:
        write_json(r, args.json)
        print(f"wrote {args.json}")
    return 0 if r["passed"] else 1


def cmd_bench(args) -> int:
    from pendubot.cside import bench as B
    from pendubot.sim.simulate import write_json
    from pendubot.cside.verify import reference_run
    cfg, d = _design(args)
    for name in ("min_steps", "states"):
        if getattr(args, name) < 1:
            raise ConfigError(f"--{name.replace('_', '-')} = {getattr(args, name)!r}: must be >= 1")
    if args.large_set < 0:
        raise ConfigError(f"--large-set = {args.large_set!r}: must be >= 0")
    _check_seed(args.seed)
    lib, h = _generated_lib(d, Path(args.generated))
    traj = reference_run(d)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    # beside this folder's build, not shared with another folder's bench
    b = B.run_bench(d, lib, h, traj, work_dir=lib.parent.parent / f"{lib.parent.name}-bench",
                    min_steps=args.min_steps, random_n=args.states, big_n=args.large_set, seed=args.seed)
    from pendubot.cside.verify import reference_angle_run
    b["angle_step"] = B.c_angle_step_figures(lib.parent / "pdb_replay", reference_angle_run(d),
                                             cfg.estimator.kind, args.min_steps)
    b["design_hash"] = h
    for line in B.table_lines(b):
        print(line)
    B.plot_steps(b, traj, out / "bench_steps.png")
    for be in b["backends"].values():
        be.pop("step_us_first_run")
    paths = [out / "bench.json"] + ([Path(args.json)] if args.json else [])
    for p in paths:
        write_json(b, p)
    print("wrote " + ", ".join(str(p) for p in paths) + f", {out / 'bench_steps.png'}")
    return 0


def cmd_target_run(args) -> int:
    from pendubot.sim import plots
    from pendubot.sim.simulate import write_csv, write_json
    from pendubot.target.run import plot_timing, run_target
    if args.excite is not None:
        return _target_excite(args)
    for name in ("scenario", "run", "truth_scale", "truth_coulomb", "sanitize"):
        if getattr(args, name) not in (None, False):
            raise ConfigError(f"--{name.replace('_', '-')}: only with --excite DIR (the experiment's plant)")
    if args.duration is None:
        args.duration = 10.0
    cfg, d = _design(args)
    if not args.duration > 0:
        raise ConfigError(f"--duration = {args.duration!r}: must be > 0")
    _check_number("--duration", args.duration, 1e-3, 3600.0, "s of real time")
    if args.plant_arg:
        from pendubot.target.udp_plant import parse_args as plant_options
        if args.driver != "udp":
            raise ConfigError("--plant-arg: only with --driver udp (the sim driver has no plant process)")
        plant_options(["--port", "1", *args.plant_arg], raise_errors=True)   # one line, exit 2
    lib, h = _generated_lib(d, Path(args.generated))
    res, traj = run_target(cfg, lib.parent, Path(args.out), args.driver, args.duration,
                           target_args=args.target_arg or (), plant_args=args.plant_arg or ())
    out = Path(args.out)
    m = res["metrics"]
    m.update(controller="c", runner=f"pendubot_target --driver {args.driver}", config=cfg.source,
             timing=res["timing"], target=res["target_stdout"])
    if "plant" in res:
        m["plant"] = res["plant"]
    write_csv(traj, out / "trajectory.csv")
    write_json(m, out / "metrics.json")
    plots.fig6(traj, out / "fig6_states.png", title=f"pendubot on the real-time target ({args.driver})")
    plots.fig5(traj, cfg.plant, out / "fig5_snapshots.png")
    plot_timing(traj, out / "timing.png", f"pendubot_target --driver {args.driver}: every step")
    for line in _summary_lines(m):
        print(line)
    tm = res["timing"]
    print(f"target                  {res['target_stdout']}")
    print(f"timing                  {tm['overruns']} overruns; execution median {tm['exec_us']['median']:.1f} µs, "
          f"max {tm['exec_us']['max']:.1f} µs; start jitter median {tm['jitter_us']['median']:.1f} µs, "
          f"max {tm['jitter_us']['max']:.1f} µs")
    if res["target_stderr"]:
        print(f"target said             {res['target_stderr']}")
    print(f"wrote {out}/telemetry.csv, trajectory.csv, metrics.json, fig6_states.png, "
          "fig5_snapshots.png, timing.png")
    return 0 if m["balanced"] else 1


def _target_excite(args) -> int:
    """`pendubot target run --excite DIR`: the experiment of DIR on the target."""
    from pendubot.ident import command as I
    from pendubot.ident.excite_c import load
    from pendubot.target import excite as E
    if args.duration is not None:
        raise ConfigError(f"--duration = {args.duration!r}: an experiment's length is its data's "
                          "(pendubot excite --duration): drop it")
    cfg, d = _design(args)
    data = load(Path(args.excite), cfg)
    if args.driver != "sim" and (args.scenario or args.truth_scale is not None or args.truth_coulomb):
        raise ConfigError("--scenario, --truth-scale, --truth-coulomb: the sim driver's plant; "
                          "with --driver udp the plant is the udp plant's")
    if args.plant_arg:
        from pendubot.target.udp_plant import parse_args as plant_options
        if args.driver != "udp":
            raise ConfigError("--plant-arg: only with --driver udp (the sim driver has no plant process)")
        plant_options(["--port", "1", *args.plant_arg], raise_errors=True)   # one line, exit 2
    plant_args, truth, offset, desc = E.sim_plant(
        cfg, args.scenario, args.run, args.truth_scale,
        I.parse_numbers(args.truth_coulomb, 2, "--truth-coulomb"))
    if args.driver != "sim":
        plant_args, truth, offset = [], None, 0.0
    _generated_hash(d, Path(args.generated))
    build_dir = E.build_excite_target(Path(args.generated), data, sanitize=args.sanitize)
    rc, lines, _ = E.play(cfg, build_dir, data, Path(args.out), args.driver,
                          [*plant_args, *(args.target_arg or ())], args.plant_arg or (), truth, offset, desc)
    for line in lines:
        print(line)
    return rc


def cmd_pil(args) -> int:
    from pendubot.target import pil
    from pendubot.sim.simulate import write_json
    from pendubot.cside.verify import TORQUE_GAP, random_cases, reference_run
    cfg, d = _design(args)
    if args.cases < 0:
        raise ConfigError(f"--cases = {args.cases!r}: must be >= 0")
    if not (math.isfinite(args.mhz) and args.mhz > 0):
        raise ConfigError(f"--mhz = {args.mhz!r}: must be a finite number > 0")
    _check_seed(args.seed)
    generated = Path(args.generated)
    _generated_lib(d, generated)          # the hash check, and the host build to compare with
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


def cmd_generate(args) -> int:
    from pendubot_codegen.export import generate
    cfg, d = _design(args)
    res = generate(d, Path(args.out))
    print(f"config      {cfg.source}")
    print(f"design hash {res['hash']}")
    print(f"wrote       {len(res['files'])} files into {args.out}")
    return 0


def cmd_build(args) -> int:
    from pendubot.cside.build import build
    lib = build(Path(args.generated), Path(args.build_dir) if args.build_dir else None,
                sanitize=args.sanitize)
    print(f"built       {lib}")
    return 0


def cmd_excite(args) -> int:
    from pendubot.ident import command as I
    from pendubot.ident.excitation import ExcitationSpec
    cfg = load_config(args.config)
    spec = ExcitationSpec(kind=args.kind, duration=args.duration, amplitude=args.amplitude,
                          kp=args.kp, kd=args.kd, box_q1=args.box_q1, box_dq1=args.box_dq1,
                          box_dq2=args.box_dq2, seed=args.seed)
    spec.check()
    if args.out is None and args.emit_c is None:
        raise ConfigError("--out DIR (the simulated experiment) or --emit-c DIR (the experiment as C "
                          "data for pendubot_target) is needed")
    if args.out is None:
        for name in ("truth_scale", "truth_coulomb", "truth_offset", "scenario", "run", "counts", "noise"):
            if getattr(args, name) is not None:
                raise ConfigError(f"--{name.replace('_', '-')}: the simulated rig's, only with --out "
                                  "(the target's plant: pendubot target run --excite DIR --scenario ...)")
    if args.emit_c is not None:
        for line in I.run_emit(cfg, spec, Path(args.emit_c)):
            print(line)
        if args.out is None:
            return 0
    p, sensor, desc, offset = I.truth_for_excite(
        cfg, args.truth_scale, I.parse_numbers(args.truth_coulomb, 2, "--truth-coulomb"),
        args.scenario, args.run, I.parse_numbers(args.counts, 2, "--counts"),
        I.parse_numbers(args.noise, 2, "--noise"), args.seed, args.truth_offset)
    rc, lines = I.run_excite(cfg, spec, p, sensor, desc, Path(args.out), offset)
    for line in lines:
        print(line)
    return rc


def cmd_identify(args) -> int:
    import json

    from pendubot.ident import command as I
    from pendubot.ident.estimator import Options
    from pendubot.ident.mapping import IDENT_PARAMS
    cfg = load_config(args.config)
    free = tuple(n.strip() for n in args.free.split(",") if n.strip()) if args.free else IDENT_PARAMS
    opts = Options(free=free, interval=args.interval, substeps=args.substeps, holdout=args.holdout,
                   weight_by_resolution=args.weight_by_resolution,
                   counts=I.parse_numbers(args.counts, 2, "--counts") or (8000.0, 8000.0),
                   coulomb_width=args.coulomb_width,
                   coulomb_guess=I.parse_numbers(args.coulomb_guess, 2, "--coulomb-guess") or (0.0, 0.0))
    opts.check()
    masses = I.parse_numbers(args.masses, 2, "--masses")
    if masses is not None and not all(m > 0 for m in masses):
        raise ConfigError(f"--masses = {args.masses!r}: must be > 0")
    truth = None
    if args.truth:
        try:
            truth = json.loads(Path(args.truth).read_text())["identifiable"]
        except (OSError, ValueError, KeyError):
            raise ConfigError(f"--truth = {args.truth!r}: not an experiment.json of pendubot excite") from None
    rc, lines, _ = I.run_identify(cfg, args.data, opts, Path(args.out), masses, truth)
    for line in lines:
        print(line)
    return rc


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pendubot", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    def add_config(sp):
        sp.add_argument("--config", default=None,
                        help="TOML configuration (default: the paper's, configs/paper.toml)")

    sp = sub.add_parser("design", help="design the controller, write design.json")
    add_config(sp)
    sp.add_argument("--out", default="out/design")
    sp.set_defaults(func=cmd_design)

    sp = sub.add_parser("generate", help="generate the C code (model, data, OSQP solver)")
    add_config(sp)
    sp.add_argument("--out", default="generated")
    sp.set_defaults(func=cmd_generate)

    sp = sub.add_parser("build", help="build a generated folder with CMake")
    sp.add_argument("--generated", default="generated")
    sp.add_argument("--build-dir", default=None, help="default: build/<folder name>[-san]")
    sp.add_argument("--sanitize", action="store_true", help="ASan + UBSan build")
    sp.set_defaults(func=cmd_build)

    sp = sub.add_parser("excite", help="an excitation experiment: simulated (--out), or as C data for "
                        "pendubot_target (--emit-c)",
                        description="An excitation experiment (multisine or PRBS torque within the "
                        "configuration's torque and rate bounds, a gentle PD on the arm that is part of the "
                        "recorded torque, a stop on leaving the box). --out DIR: simulate it on a simulated "
                        "rig and write the CSV (t, q1, q2, u) a rig would give. --emit-c DIR: write it as C "
                        "data for pendubot_target (pendubot target run --excite DIR plays it with any "
                        "driver). Exit 1 when the box stopped the simulated experiment.")
    add_config(sp)
    sp.add_argument("--kind", choices=("multisine", "prbs"), default="multisine")
    sp.add_argument("--duration", type=float, default=60.0, help="seconds (default 60)")
    sp.add_argument("--amplitude", type=float, default=0.35,
                    help="signal peak as a fraction of the torque bound (default 0.35)")
    sp.add_argument("--kp", type=float, default=0.25, help="the arm's PD, N m/rad (default 0.25)")
    sp.add_argument("--kd", type=float, default=0.02, help="the arm's PD, N m s/rad (default 0.02)")
    sp.add_argument("--box-q1", type=float, default=1.2, help="stop when |q1 + pi/2| exceeds this, rad")
    sp.add_argument("--box-dq1", type=float, default=15.0, help="stop when |dq1| exceeds this, rad/s")
    sp.add_argument("--box-dq2", type=float, default=40.0, help="stop when |dq2| exceeds this, rad/s")
    sp.add_argument("--seed", type=int, default=0, help="the signal's and the sensor's seed")
    sp.add_argument("--truth-scale", type=float, default=None,
                    help="the rig: the configuration's plant with masses, lengths, inertias times this")
    sp.add_argument("--truth-coulomb", default=None, metavar="C1,C2",
                    help="with --truth-scale: Coulomb friction of the joints, N m")
    sp.add_argument("--truth-offset", type=float, default=None, metavar="NM",
                    help="the rig's actuator offset: the plant gets u + NM (default 0)")
    sp.add_argument("--scenario", default=None,
                    help="the rig: a campaign scenario TOML (configs/campaigns/); with --run I its run I")
    sp.add_argument("--run", type=int, default=None, help="with --scenario: the run index (default 0)")
    sp.add_argument("--counts", default=None, metavar="C1,C2",
                    help="encoder counts/rev (default 8000,8000 or the scenario's; 0: exact angles)")
    sp.add_argument("--noise", default=None, metavar="S1,S2", help="angle noise std, rad (default 0)")
    sp.add_argument("--out", default=None, help="the simulated experiment's folder (experiment.csv)")
    sp.add_argument("--emit-c", default=None, metavar="DIR",
                    help="write the experiment as C data for pendubot_target into DIR "
                    "(then: pendubot target run --excite DIR)")
    sp.set_defaults(func=cmd_excite)

    sp = sub.add_parser("identify", help="the plant's parameters from measured angles and torques; "
                        "writes a configuration for design",
                        description="Gray-box identification: multiple-shooting least squares (IPOPT) on "
                        "eqs. (4)-(5) with viscous and Coulomb friction, from CSVs of t, q1, q2, u. "
                        "Estimates theta1..theta5, b1, b2, c1, c2 and the actuator offset (what the motion determines), with "
                        "standard errors and correlations; writes identified.toml (for pendubot design), "
                        "estimates.json and holdout.png into --out.")
    add_config(sp)
    sp.add_argument("--data", nargs="+", required=True, help="CSV file(s) with columns t, q1, q2, u")
    sp.add_argument("--free", default=None, metavar="NAMES",
                    help="comma-separated subset of theta1..theta5,b1,b2,c1,c2,offset (default: all)")
    sp.add_argument("--holdout", type=float, default=0.25,
                    help="share of each experiment's end kept out of the fit (default 0.25)")
    sp.add_argument("--interval", type=int, default=20, help="samples per shooting interval (default 20)")
    sp.add_argument("--substeps", type=int, default=8, help="RK4 steps per sample (default 8)")
    sp.add_argument("--weight-by-resolution", action="store_true",
                    help="weight each angle by its encoder's resolution (--counts)")
    sp.add_argument("--counts", default=None, metavar="C1,C2",
                    help="the encoders' counts/rev (default 8000,8000)")
    sp.add_argument("--coulomb-width", type=float, default=0.01,
                    help="rad/s of the Coulomb term's smooth sign tanh(dq / width) (default 0.01)")
    sp.add_argument("--coulomb-guess", default=None, metavar="C1,C2",
                    help="initial guess of the Coulomb frictions, N m (default 0,0)")
    sp.add_argument("--masses", default=None, metavar="M1,M2",
                    help="weighed masses for the way back to Table 1 (default: the configuration's)")
    sp.add_argument("--truth", default=None, metavar="JSON",
                    help="experiment.json of pendubot excite: print the true values beside")
    sp.add_argument("--out", required=True)
    sp.set_defaults(func=cmd_identify)

    sp = sub.add_parser("simulate", help="closed-loop simulation with the Python reference controller")
    add_config(sp)
    sp.add_argument("--duration", type=float, default=None, help="seconds (default: the config's)")
    sp.add_argument("--out", default="out/simulate")
    sp.add_argument("--controller", choices=("python", "c"), default="python",
                    help="the Python reference or the generated C (built from --generated)")
    sp.add_argument("--generated", default="generated", help="generated folder for --controller c")
    sp.add_argument("--touch-q2", type=float, default=None, help="initial pendulum offset, rad")
    sp.add_argument("--touch-dq2", type=float, default=None, help="initial pendulum rate, rad/s")
    sp.set_defaults(func=cmd_simulate)

    sp = sub.add_parser("verify", help="the generated C beside the Python reference: gap table")
    add_config(sp)
    sp.add_argument("--generated", default="generated")
    sp.add_argument("--states", type=int, default=1000, help="random states (and model states)")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--no-sanitizers", action="store_true", help="skip the ASan/UBSan and valgrind runs")
    sp.add_argument("--json", default=None, help="write every figure here")
    sp.set_defaults(func=cmd_verify)

    sp = sub.add_parser("bench", help="C step time, iterations and memory of the generated controller")
    add_config(sp)
    sp.add_argument("--generated", default="generated")
    sp.add_argument("--min-steps", type=int, default=10_000,
                    help="repeat the scenario until at least this many steps")
    sp.add_argument("--states", type=int, default=1000, help="random states, each backend")
    sp.add_argument("--large-set", type=int, default=100_000,
                    help="more random states for DAQP's largest iteration count (0: skip)")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--out", default="out/bench", help="bench.json and bench_steps.png go here")
    sp.add_argument("--json", default=None, help="also write the figures here")
    sp.set_defaults(func=cmd_bench)

    sp = sub.add_parser("target", help="the real-time target: run it and collect its telemetry")
    tsub = sp.add_subparsers(dest="target_command", required=True)
    tp = tsub.add_parser("run", help="run pendubot_target with the sim or udp driver")
    add_config(tp)
    tp.add_argument("--generated", default="generated")
    tp.add_argument("--driver", choices=("sim", "udp"), default="sim")
    tp.add_argument("--duration", type=float, default=None,
                    help="seconds of real time (default 10; with --excite: the experiment's)")
    tp.add_argument("--out", default="out/target")
    tp.add_argument("--target-arg", action="append", metavar="ARG",
                    help="passed to pendubot_target (repeat: --target-arg=--noise-angle --target-arg=1e-3)")
    tp.add_argument("--plant-arg", action="append", metavar="ARG",
                    help="passed to the udp plant (e.g. --plant-arg=--drop --plant-arg=0.05)")
    tp.add_argument("--excite", default=None, metavar="DIR",
                    help="play the excitation experiment of DIR (pendubot excite --emit-c DIR) instead of "
                    "the controller: writes experiment.csv for pendubot identify; exit 1 when the box stopped it")
    tp.add_argument("--scenario", default=None,
                    help="with --excite and the sim driver: the plant is this campaign scenario's run --run I")
    tp.add_argument("--run", type=int, default=None, help="with --scenario: the run index (default 0)")
    tp.add_argument("--truth-scale", type=float, default=None,
                    help="with --excite and the sim driver: the plant with masses, lengths, inertias times this")
    tp.add_argument("--truth-coulomb", default=None, metavar="C1,C2",
                    help="with --truth-scale: Coulomb friction of the joints, N m")
    tp.add_argument("--sanitize", action="store_true", help="with --excite: the ASan + UBSan build")
    tp.set_defaults(func=cmd_target_run)

    sp = sub.add_parser("pil", help="processor in the loop: the controller on a Cortex-M7 under QEMU")
    add_config(sp)
    sp.add_argument("--generated", default="generated")
    sp.add_argument("--build-dir", default="build/pil")
    sp.add_argument("--cases", type=int, default=200, help="balancing cases besides the closed loop")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--mhz", type=float, default=480.0,
                    help="processor clock for the time estimates from instruction counts (default 480)")
    sp.add_argument("--json", default=None)
    sp.set_defaults(func=cmd_pil)

    sp = sub.add_parser("campaign", help="the controller on many imperfect rigs (a scenario), "
                        "compiled, on Dask; or --replay one run")
    add_config(sp)
    sp.add_argument("--scenario", nargs="+", default=None,
                    help="scenario TOML file(s) (configs/campaigns/*.toml); several: one table")
    sp.add_argument("--table", default=None, help="write the scenarios' markdown table here")
    sp.add_argument("--generated", default="generated", help="generated folder (built if needed)")
    sp.add_argument("--runs", type=int, default=None, help="runs (default: the scenario's)")
    g = sp.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None,
                   help="local Dask cluster of W worker processes (default: the cores)")
    g.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler")
    sp.add_argument("--chunk", type=int, default=None, help="runs per task (default: about 8 tasks a worker, at most 50)")
    sp.add_argument("--out", default=None, help="output folder (default out/campaign/<scenario>)")
    sp.add_argument("--csv", action="store_true", help="also write runs.csv")
    sp.add_argument("--worst", type=int, default=3, help="Fig. 6 of this many worst runs")
    sp.add_argument("--no-progress", action="store_true", help="no progress bar")
    sp.add_argument("--require", type=float, default=0.0,
                    help="exit 1 when the success rate is below this (default 0: a campaign measures)")
    sp.add_argument("--inject", action="append", metavar="I:KIND",
                    help="make run I crash, hang or go non-finite (to check the tool records it)")
    sp.add_argument("--replay", default=None, metavar="DIR", help="a campaign's output folder")
    sp.add_argument("--run", type=int, default=None, help="with --replay: the run's index")
    sp.set_defaults(func=cmd_campaign)

    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"pendubot: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:   # BuildError, StaleLibraryError: said in full, exit 1
        print(f"pendubot: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("pendubot: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

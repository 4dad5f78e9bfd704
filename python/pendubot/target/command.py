"""`pendubot target run`: the real-time target with the controller, or (--excite DIR) with an
excitation experiment in its place.
"""
from __future__ import annotations

from pathlib import Path

from pendubot_codegen.config import ConfigError

from pendubot.command_common import check_number, generated_hash, generated_lib, load_design
from pendubot.sim.simulate_command import summary_lines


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
    cfg, d = load_design(args)
    if not args.duration > 0:
        raise ConfigError(f"--duration = {args.duration!r}: must be > 0")
    check_number("--duration", args.duration, 1e-3, 3600.0, "s of real time")
    if cfg.controller.kind == "nmpc":
        return _target_route(args, cfg, d)
    for name in ("route", "dwell"):
        if getattr(args, name, None) is not None:
            raise ConfigError(f"--{name}: for controller.kind = \"nmpc\" (the route supervisor's "
                              f"target); {cfg.source} has {cfg.controller.kind!r}")
    if args.plant_arg:
        from pendubot.target.udp_plant import parse_args as plant_options
        if args.driver != "udp":
            raise ConfigError("--plant-arg: only with --driver udp (the sim driver has no plant process)")
        plant_options(["--port", "1", *args.plant_arg], raise_errors=True)   # one line, exit 2
    lib, h = generated_lib(d, Path(args.generated))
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
    plots.fig6(traj, out / "fig6_states.png", d.x_ref,
               title=f"pendubot on the real-time target ({args.driver}, {d.equilibrium})")
    plots.fig5(traj, cfg.plant, out / "fig5_snapshots.png")
    plot_timing(traj, out / "timing.png", f"pendubot_target --driver {args.driver}: every step")
    for line in summary_lines(m):
        print(line)
    _print_target(res, res["timing"])
    print(f"wrote {out}/telemetry.csv, trajectory.csv, metrics.json, fig6_states.png, "
          "fig5_snapshots.png, timing.png")
    return 0 if m["balanced"] else 1


def _print_target(res: dict, tm: dict) -> None:
    """What the target printed, and its timing (run.timing_summary)."""
    print(f"target                  {res['target_stdout']}")
    print(f"timing                  {tm['overruns']} overruns; execution median {tm['exec_us']['median']:.1f} µs, "
          f"max {tm['exec_us']['max']:.1f} µs; start jitter median {tm['jitter_us']['median']:.1f} µs, "
          f"max {tm['jitter_us']['max']:.1f} µs")
    if res["target_stderr"]:
        print(f"target said             {res['target_stderr']}")


def _target_excite(args) -> int:
    """`pendubot target run --excite DIR`: the experiment of DIR on the target."""
    from pendubot.ident import command as I
    from pendubot.ident.excite_c import load
    from pendubot.target import excite as E
    if args.duration is not None:
        raise ConfigError(f"--duration = {args.duration!r}: an experiment's length is its data's "
                          "(pendubot excite --duration): drop it")
    cfg, d = load_design(args)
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
    generated_hash(d, Path(args.generated))
    build_dir = E.build_excite_target(Path(args.generated), data, sanitize=args.sanitize)
    rc, lines, _ = E.play(cfg, build_dir, data, Path(args.out), args.driver,
                          [*plant_args, *(args.target_arg or ())], args.plant_arg or (), truth, offset, desc)
    for line in lines:
        print(line)
    return rc


def _target_route(args, cfg, d) -> int:
    """controller.kind = "nmpc": pendubot_target_route (the route supervisor's C,
    runtime_c/pdb_route.c) flies --route on the driver's plant; its legs are found again from
    the telemetry (the state it acted on) by the Python leg logic, and drawn."""
    import json
    import numpy as np
    from pendubot.nmpc.problem import ocp_from_config
    from pendubot.nmpc.route import (RouteRun, RouteSpec, Sequencer, check_spec, leg_results,
                                     parse_route, route_metrics)
    from pendubot.nmpc.route_controller import MARGIN
    from pendubot.nmpc.route_figure import fig_route
    from pendubot.sim.simulate import write_csv
    from pendubot.target.run import launch, plot_timing, read_telemetry, timing_summary
    from pendubot_codegen.route_export import unsupported
    why = unsupported(cfg)
    if why:
        raise ConfigError(f"target run with {cfg.source}: {why}")
    for a in args.target_arg or ():   # the route's own options: the legs are found again with them
        if a.split("=")[0] in ("--route", "--dwell", "--settle", "--tol-angle", "--tol-rate",
                               "--leg-timeout"):
            raise ConfigError(f"--target-arg={a}: give the route with --route and --dwell (the "
                              "telemetry's legs are found again with the route's tolerances)")
    legs = parse_route(args.route or "down-down,mid,up-up")
    dwell = 2.0 if args.dwell is None else args.dwell
    spec = RouteSpec(legs, dwell=dwell)
    check_spec(spec)
    lib, _ = generated_lib(d, Path(args.generated))
    exe = lib.parent / "pendubot_target_route"
    if not exe.is_file():
        raise ConfigError(f"{exe}: not built (the folder {args.generated} was not generated from "
                          f"this configuration?)")
    out = Path(args.out)
    targs = ["--duration", repr(float(args.duration)), "--route", ",".join(legs),
             "--dwell", repr(float(dwell)), *(args.target_arg or ())]
    if not any(a.split("=")[0] == "--x0" for a in args.target_arg or ()):
        # the sim plant starts at the route's first equilibrium, touched as `simulate` touches
        # hanging (the target's own default is hanging)
        from pendubot_codegen.task import EQUILIBRIA
        s = cfg.simulation
        x0 = np.array(EQUILIBRIA[legs[0]], float) + [0.0, 0.0, s.touch_q2, s.touch_dq2]
        targs += ["--x0", ",".join(repr(float(v)) for v in x0)]
    _, res = launch(cfg, lib.parent, out, args.driver, targs, args.plant_arg or (),
                    args.duration * 3 + 30, exe_name="pendubot_target_route")
    T = cfg.mpc.T
    traj = read_telemetry(res["telemetry"], T)
    x = traj.x[: len(traj.u)]
    seq = Sequencer(RouteSpec(legs, dwell=dwell, tol_angle=MARGIN * spec.tol_angle,
                              tol_rate=MARGIN * spec.tol_rate), T)
    for k in range(len(x)):
        if np.all(np.isfinite(x[k])) and not seq.observe(k, x[k]) and seq.state != "running":
            break
    ocp = ocp_from_config(cfg)
    lr = leg_results(seq, traj.x, traj.u, (ocp.u_min, ocp.u_max), (ocp.du_min, ocp.du_max), len(x))
    ref = np.zeros((len(x), 4))
    for lg in seq.legs:
        ref[lg.k_start:] = lg.ref.x
    run = RouteRun(RouteSpec(legs, dwell=dwell), T, traj.t[: len(x)], x, traj.u, ref, traj.mode, lr)
    m = route_metrics(run)
    e = np.abs(np.array(lr[-1].final_error)) if lr else np.full(4, np.inf)
    held = bool(run.complete and max(e[0], e[2]) < spec.tol_angle and max(e[1], e[3]) < spec.tol_rate)
    m.update(config=cfg.source, runner=f"pendubot_target_route --driver {args.driver}",
             timing=timing_summary(traj), target=res["target_stdout"], held_at_end=held)
    if "plant" in res:
        m["plant"] = res["plant"]
    write_csv(traj, out / "trajectory.csv")
    (out / "metrics.json").write_text(json.dumps(m, indent=1, default=float) + "\n", encoding="utf-8")
    fig_route(run, out / "route.png", (ocp.u_min, ocp.u_max),
              title=f"route {' -> '.join(legs)} on the real-time target ({args.driver}): "
                    f"{'complete' if run.complete else 'INCOMPLETE'}")
    plot_timing(traj, out / "timing.png", f"pendubot_target_route --driver {args.driver}: every step")
    print(f"route {' -> '.join(legs)} on pendubot_target_route ({args.driver}; the route supervisor's C, "
          f"dwell {dwell} s; each leg's time from its own start)")
    for leg in m["legs"]:
        t = leg["time_to_reach_s"]
        print(f"  -> {leg['target']:9s} " + (f"reached in {t:5.2f} s" if t is not None else "NOT reached")
              + f", max |u| {leg['max_abs_u']:.3f} N m")
    import re
    st = re.search(r"route (complete|running|a leg timed out)", res["target_stdout"])
    m["c_state"] = st.group(1) if st else None
    print(("every leg reached" if run.complete else "NOT every leg reached")
          + (f" (the supervisor's route: {m['c_state']}"
             + (", its last dwell not over when the run ended" if m["c_state"] == "running" else "")
             + ")" if m["c_state"] else "")
          + "; at the end " + ", ".join(f"{v:+.2e}" for v in (lr[-1].final_error if lr else ()))
          + f" off {lr[-1].target if lr else '-'} ({'held' if held else 'NOT held'})")
    _print_target(res, m["timing"])
    print(f"wrote {out}/telemetry.csv, trajectory.csv, metrics.json, route.png, timing.png")
    return 0 if held else 1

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

"""`pendubot simulate`: the closed loop with the Python reference or the generated C, its
CSV, metrics and figures; and the summary lines it prints (the target's run prints them too).
"""
from __future__ import annotations

import math
from pathlib import Path

from pendubot_codegen.config import ConfigError

from pendubot.command_common import c_controller, check_number, load_design


def summary_lines(m: dict) -> list[str]:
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


def cmd_simulate(args) -> int:
    from pendubot.sim import plots
    from pendubot.reference.controller import Controller
    from pendubot.sim.simulate import initial_state, metrics, simulate, write_csv, write_json
    if getattr(args, "route", None) is not None:
        from pendubot.nmpc.route_command import cmd_route
        return cmd_route(args)
    from pendubot_codegen.config import load_config
    cfg = load_config(args.config)
    if cfg.controller.kind == "nmpc" and cfg.task.equilibrium == "down-down":
        raise ConfigError(f"controller.kind = \"nmpc\" with task.equilibrium = 'down-down' "
                          f"({cfg.source}): no leg to fly from hanging; name one with --route")
    if cfg.controller.kind == "nmpc":
        # the configuration's controller is the NMPC: its one-leg route from hanging (the
        # linear MPC's swing-up and balancing would be another controller than it asks for)
        import sys
        from pendubot.nmpc.route_command import cmd_route
        args.route = f"down-down,{cfg.task.equilibrium}"
        print(f"note: controller.kind = \"nmpc\": the route {args.route} (--route for another)",
              file=sys.stderr)
        return cmd_route(args)
    if getattr(args, "dwell", None) is not None:
        raise ConfigError("--dwell: only with --route")
    if args.generated is not None and args.controller != "c":
        raise ConfigError("--generated: for --controller c (the Python reference needs no folder)")
    cfg, d = load_design(args)
    duration = args.duration if args.duration is not None else cfg.simulation.duration
    if not duration > 0:
        raise ConfigError(f"--duration = {duration!r}: must be > 0")
    check_number("--duration", duration, 1e-3, 3600.0, "s of simulated time")
    for name, lim, unit in (("touch_q2", math.pi, "rad"), ("touch_dq2", 100.0, "rad/s")):
        v = getattr(args, name)
        if v is not None:
            check_number("--" + name.replace("_", "-"), v, -lim, lim, unit)
    if args.controller == "c":
        ctrl = c_controller(d, Path(args.generated or "generated"))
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
    plots.fig6(traj, out / "fig6_states.png", d.x_ref,
               title=f"pendubot swing-up and MPC balancing ({Path(cfg.source).name}, {d.equilibrium})")
    plots.fig5(traj, cfg.plant, out / "fig5_snapshots.png")
    for line in summary_lines(m):
        print(line)
    print(f"wrote {out}/trajectory.csv, metrics.json, fig6_states.png, fig5_snapshots.png")
    return 0 if m["balanced"] else 1

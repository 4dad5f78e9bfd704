"""`pendubot bench`: the generated controller's step times, iterations and memory.
"""
from __future__ import annotations

from pathlib import Path

from pendubot_codegen.config import ConfigError

from pendubot.command_common import (check_seed, generated_hash, generated_lib, load_design,
                                     linear_mpc_options, route_options)


def cmd_bench(args) -> int:
    from pendubot.cside import bench as B
    from pendubot.sim.simulate import write_json
    from pendubot.cside.verify import reference_run
    cfg, d = load_design(args)
    legs, dwell = route_options(args, cfg)
    linear_mpc_options(args, cfg, {"states": 1000, "large_set": 100_000, "seed": 0})
    for name in ("min_steps",) + (("states",) if cfg.controller.kind != "nmpc" else ()):
        if getattr(args, name) < 1:
            raise ConfigError(f"--{name.replace('_', '-')} = {getattr(args, name)!r}: must be >= 1")
    if cfg.controller.kind == "nmpc":
        return cmd_bench_nmpc(cfg, d, args, legs, dwell)
    if args.large_set < 0:
        raise ConfigError(f"--large-set = {args.large_set!r}: must be >= 0")
    check_seed(args.seed)
    lib, h = generated_lib(d, Path(args.generated))
    traj = reference_run(d)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    # beside this folder's build, not shared with another folder's bench
    b = B.run_bench(d, lib, h, traj, work_dir=lib.parent.parent / f"{lib.parent.name}-bench",
                    min_steps=args.min_steps, random_n=args.states, big_n=args.large_set, seed=args.seed)
    from pendubot.cside.verify import reference_angle_run
    b["angle_step"] = B.c_angle_step_figures(lib.parent / "pdb_replay", reference_angle_run(d),
                                             cfg.estimator.kind, args.min_steps)
    b["recovery"] = B.c_recovery_figures(lib.parent / "pdb_replay", d, args.min_steps)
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


def cmd_bench_nmpc(cfg, d, args, legs: tuple, dwell: float) -> int:
    """The NMPC's sample times along a route (cside/bench_nmpc.py): a table, bench_nmpc.json
    and bench_nmpc.png in --out."""
    from pendubot.cside import bench_nmpc as BN
    from pendubot.sim.simulate import write_json
    generated = Path(args.generated)
    h = generated_hash(d, generated)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    b = BN.run_bench_nmpc(cfg, generated, out / "nmpc_build", legs, dwell, args.min_steps)
    b["design_hash"] = h
    for line in BN.table_lines(b):
        print(line)
    from pendubot.command_common import generated_lib
    from pendubot.nmpc.route_campaign import route_library
    lib, _ = generated_lib(d, generated)
    sv = BN.bench_supervisor(cfg, route_library(lib), b["repeats"])
    if sv is not None:
        b["supervisor"] = sv
        for line in BN.supervisor_lines(sv):
            print(line)
    BN.plot(b, out / "bench_nmpc.png")
    for key in ("t", "leg", "sample_us_all"):
        b.pop(key)
    paths = [out / "bench_nmpc.json"] + ([Path(args.json)] if args.json else [])
    for p in paths:
        write_json(b, p)
    print("wrote " + ", ".join(str(p) for p in paths) + f", {out / 'bench_nmpc.png'}")
    return 0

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
    pendubot import dfki FILE --out F.toml [--torque-limit N] [--drop b,cf,Ir]  DFKI's plant as a configuration

Exit codes: 0 success, 1 the run failed its success criteria (or a build or a
tool failed: said in full), 2 bad input (configuration, arguments, a design stage
that fails on the configuration, or a generated folder that is damaged, changed since
`pendubot generate` or made from another configuration; one line on stderr names it).
"""
from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

import numpy as np

from pendubot_codegen.config import ConfigError

from pendubot.command_common import load_design


def _angle_text(v: float) -> str:
    """An angle as a multiple of pi when it is one (-pi/2, 0, pi), else its value."""
    from fractions import Fraction
    r = Fraction(float(v) / np.pi).limit_denominator(4)
    if abs(float(r) * np.pi - v) > 1e-12:
        return f"{v:.6g}"
    if r == 0:
        return "0"
    num = {1: "pi", -1: "-pi"}.get(r.numerator, f"{r.numerator}pi")
    return num if r.denominator == 1 else f"{num}/{r.denominator}"


def cmd_design(args) -> int:
    from pendubot_codegen.contract import design_json
    cfg, d = load_design(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    text = design_json(d)
    (out / "design.json").write_text(text, encoding="utf-8")
    eig = np.linalg.eigvals(d.Phi)
    np.set_printoptions(precision=6, suppress=False, linewidth=120)
    print(f"config      {cfg.source}")
    print(f"plant       x* = ({', '.join(_angle_text(v) for v in d.x_ref)}) {d.equilibrium}, "
          f"T = {cfg.mpc.T} s, N = {d.N}")
    print(f"LQ gain     K_lq = {d.K_lq.ravel()}   (u = K x)")
    print(f"MPC gain    K    = {d.K.ravel()}" + ("   (last: integrator of q1)" if d.integral else ""))
    print("eig(Phi)    " + ", ".join(f"{e.real:.6f}{e.imag:+.6f}j" for e in eig)
          + f"   max |.| = {np.abs(eig).max():.6f}")
    print(f"terminal    {d.W.shape[0]} faces, modes " + ", ".join(
        f"{'pair' if m.sides > 2 else 'real'}({m.sides} sides)" for m in d.terminal_modes)
        + f", alpha_hi = {np.array2string(d.alpha_hi, precision=5)}")
    print(f"QP          {d.N} variables, {d.n_rows} rows "
          f"({d.N} amplitude, {d.Mdu.shape[0]} rate, {d.W.shape[0]} terminal), S = {d.s:.6f} I")
    if d.plan_length:
        pl, T = cfg.swingup.plan, cfg.mpc.T
        plans = [(r.pendulum_friction, r.torque) for r in pl.alternates.rungs]
        plans.insert(d.plan_start, (pl.pendulum_friction, pl.torque))   # the ladder's order
        print("swing-up    plan " + "; then ".join(
            f"{len(u) * T:.2f} s for b2 = {b2:g} N m s at {tq:g} of the torque"
            + (" (main)" if i == d.plan_start and len(plans) > 1 else "")
            for i, ((b2, tq), (_, u, _)) in enumerate(zip(plans, d.plan_rungs))))
    print(f"wrote       {out / 'design.json'}")
    return 0


def _command(module: str, name: str):
    """The command `name` of `module`, imported when it runs: each command's glue is beside
    its stage, and `pendubot --help` or `pendubot design` need not load Dask, CasADi or
    matplotlib (the commands' own imports, as before, inside main's error handling)."""
    def run(args) -> int:
        return getattr(importlib.import_module(module), name)(args)
    return run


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
    sp.set_defaults(func=_command("pendubot.cside.build_command", "cmd_generate"))

    sp = sub.add_parser("build", help="build a generated folder with CMake")
    sp.add_argument("--generated", default="generated")
    sp.add_argument("--build-dir", default=None, help="default: build/<folder name>[-san]")
    sp.add_argument("--sanitize", action="store_true", help="ASan + UBSan build")
    sp.set_defaults(func=_command("pendubot.cside.build_command", "cmd_build"))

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
    sp.set_defaults(func=_command("pendubot.ident.command", "cmd_excite"))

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
    sp.set_defaults(func=_command("pendubot.ident.command", "cmd_identify"))

    sp = sub.add_parser("simulate", help="closed-loop simulation with the Python reference controller")
    add_config(sp)
    sp.add_argument("--duration", type=float, default=None, help="seconds (default: the config's)")
    sp.add_argument("--out", default="out/simulate")
    sp.add_argument("--controller", choices=("python", "c"), default="python",
                    help="the Python reference or the generated C (built from --generated)")
    sp.add_argument("--generated", default=None, help="generated folder for --controller c (default "
                    "generated; with --route: the NMPC's folder, else its C is generated into --out)")
    sp.add_argument("--touch-q2", type=float, default=None, help="initial pendulum offset, rad")
    sp.add_argument("--touch-dq2", type=float, default=None, help="initial pendulum rate, rad/s")
    sp.add_argument("--route", default=None, metavar="A,B,...",
                    help="equilibria to visit in turn with the NMPC ([nmpc]), e.g. "
                         "down-down,mid,up-up,up-down,mid")
    sp.add_argument("--dwell", type=float, default=None, help="with --route: s held at each (default 2)")
    sp.set_defaults(func=_command("pendubot.sim.simulate_command", "cmd_simulate"))

    sp = sub.add_parser("verify", help="the generated C beside the Python reference: gap table")
    add_config(sp)
    sp.add_argument("--generated", default="generated")
    sp.add_argument("--states", type=int, default=None,
                    help="random states (and model states; default 1000; linear MPC)")
    sp.add_argument("--seed", type=int, default=None, help="of the random states (default 0; linear MPC)")
    sp.add_argument("--no-sanitizers", action="store_true", help="skip the ASan/UBSan and valgrind runs")
    sp.add_argument("--route", default=None, help="controller.kind = \"nmpc\": the route the C and "
                    "the Python RTI fly (default down-down,mid,up-up,up-down,mid)")
    sp.add_argument("--dwell", type=float, default=None, help="NMPC: s held at each equilibrium (default 1)")
    sp.add_argument("--build-dir", default="build/verify_nmpc", help="NMPC: where its libraries are built")
    sp.add_argument("--json", default=None, help="write every figure here")
    sp.set_defaults(func=_command("pendubot.cside.verify_command", "cmd_verify"))

    sp = sub.add_parser("bench", help="C step time, iterations and memory of the generated controller")
    add_config(sp)
    sp.add_argument("--generated", default="generated")
    sp.add_argument("--min-steps", type=int, default=10_000,
                    help="repeat the scenario until at least this many steps")
    sp.add_argument("--states", type=int, default=None,
                    help="random states, each backend (default 1000; linear MPC)")
    sp.add_argument("--large-set", type=int, default=None,
                    help="more random states for DAQP's largest iteration count (default 100000, "
                         "0: skip; linear MPC)")
    sp.add_argument("--seed", type=int, default=None, help="of the random states (default 0; linear MPC)")
    sp.add_argument("--out", default="out/bench", help="bench.json and bench_steps.png go here")
    sp.add_argument("--route", default=None, help="controller.kind = \"nmpc\": the route timed "
                    "(default down-down,mid,up-up,up-down,mid)")
    sp.add_argument("--dwell", type=float, default=None, help="NMPC: s held at each equilibrium (default 1)")
    sp.add_argument("--json", default=None, help="also write the figures here")
    sp.set_defaults(func=_command("pendubot.cside.bench_command", "cmd_bench"))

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
    tp.add_argument("--route", default=None,
                    help='controller.kind = "nmpc": the route flown by the route supervisor\'s C '
                         "(default down-down,mid,up-up)")
    tp.add_argument("--dwell", type=float, default=None,
                    help='controller.kind = "nmpc": s held at each equilibrium (default 2)')
    tp.set_defaults(func=_command("pendubot.target.command", "cmd_target_run"))

    sp = sub.add_parser("pil", help="processor in the loop: the controller on a Cortex-M7 under QEMU")
    add_config(sp)
    sp.add_argument("--generated", default="generated")
    sp.add_argument("--build-dir", default="build/pil")
    sp.add_argument("--cases", type=int, default=None,
                    help="balancing cases besides the closed loop (default 200; linear MPC)")
    sp.add_argument("--seed", type=int, default=None, help="of the cases (default 0; linear MPC)")
    sp.add_argument("--mhz", type=float, default=480.0,
                    help="processor clock for the time estimates from instruction counts (default 480)")
    sp.add_argument("--route", default=None,
                    help="controller.kind = \"nmpc\": the route replayed (default "
                         "down-down,mid,up-up,up-down,mid)")
    sp.add_argument("--dwell", type=float, default=None, help="NMPC: s held at each equilibrium (default 1)")
    sp.add_argument("--supervisor", action="store_true",
                    help='controller.kind = "nmpc": the route supervisor\'s firmware instead (the '
                         "estimator, both controllers, the leg logic), fed a rig's measured angles")
    sp.add_argument("--scenario", default=None,
                    help="with --supervisor: the route scenario whose run is replayed (default "
                         "configs/campaigns/route_rig_top.toml), or a DFKI board without resets "
                         "(configs/campaigns/dfki/robustness_v2.toml): its run through their "
                         "interface, flown by the configuration's regulator")
    sp.add_argument("--run", type=int, default=None,
                    help="with --supervisor: its run (default 0; on robustness_v2 run 111 is one "
                         "where the NMPC takes over, run 0 the linear MPC's throughout)")
    sp.add_argument("--json", default=None)
    sp.set_defaults(func=_command("pendubot.target.pil_command", "cmd_pil"))

    sp = sub.add_parser("campaign", help="the controller on many imperfect rigs (a scenario), "
                        "compiled, on Dask; or --replay one run")
    add_config(sp)
    sp.add_argument("--scenario", nargs="+", default=None,
                    help="scenario TOML file(s) (configs/campaigns/*.toml; configs/campaigns/dfki/*.toml: "
                         "DFKI's RealAIGym boards, docs/dfki.md); several: one table")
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
    sp.add_argument("--worst", type=int, default=None,
                    help="Fig. 6 of this many worst runs (default 3; not for route scenarios)")
    sp.add_argument("--no-progress", action="store_true", help="no progress bar")
    sp.add_argument("--require", type=float, default=0.0,
                    help="exit 1 when the success rate is below this (default 0: a campaign measures)")
    sp.add_argument("--inject", action="append", metavar="I:KIND",
                    help="make run I crash, hang or go non-finite (to check the tool records it)")
    sp.add_argument("--supervisor", choices=("python", "c"), default=None,
                    help="route scenarios and DFKI boards with an NMPC configuration: the "
                         "supervisor flown (default c, runtime_c/pdb_route.c, where the "
                         "configuration has it)")
    sp.add_argument("--replay", default=None, metavar="DIR", help="a campaign's output folder")
    sp.add_argument("--run", type=int, default=None, help="with --replay: the run's index")
    sp.set_defaults(func=_command("pendubot.sim.campaign_command", "cmd_campaign"))

    sp = sub.add_parser("import", help="another project's plant as a configuration of ours")
    isub = sp.add_subparsers(dest="import_command", required=True)
    ip = isub.add_parser("dfki", help="DFKI's double pendulum (model_parameters.yml) as an up-up "
                         "configuration")
    ip.add_argument("file", help="their model_parameters.yml")
    ip.add_argument("--out", required=True, help="the TOML configuration to write")
    ip.add_argument("--torque-limit", type=float, default=None,
                    help="shoulder torque bound, N m (default: the file's tl1)")
    ip.add_argument("--drop", default=None, metavar="NAMES",
                    help="comma-separated terms to set to 0: b, cf, Ir (cf and Ir must be dropped "
                    "when non-zero: our model has neither; the leaderboards drop all three)")
    ip.add_argument("--base", default=None, metavar="FILE",
                    help="the configuration to start from (default: configs/top.toml)")
    ip.set_defaults(func=_command("pendubot.integrations.import_command", "cmd_import_dfki"))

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

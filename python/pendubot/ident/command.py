"""The two commands behind `pendubot excite` and `pendubot identify` (I/O at the edges).

cmd_excite and cmd_identify check the options; run_excite, run_emit and run_identify return
(exit code, printed lines) and the commands print them.
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

from pendubot_codegen.config import Config, ConfigError, load_config

from . import data as D
from . import excitation as X
from . import report as R
from .estimator import Options, estimate, holdout_simulation
from .excitation import ExcitationSpec
from .mapping import IDENT_PARAMS, table1_from_identified


def parse_numbers(text: str | None, n: int, name: str):
    """'a,b' -> (a, b): n finite numbers, or a ConfigError naming the option."""
    if text is None:
        return None
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"{name} = {text!r}: must be {n} comma-separated numbers") from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise ConfigError(f"{name} = {text!r}: must be {n} comma-separated finite numbers")
    return vals


def truth_for_excite(cfg: Config, truth_scale, coulomb, scenario, run, counts, noise, seed, offset=None):
    """(truth parameter vector, sensor, description, actuator offset) from --truth-scale
    [--truth-coulomb, --truth-offset] or --scenario/--run."""
    if scenario is not None:
        from pendubot.sim.rig import draw_run
        from pendubot.sim.scenario import load_scenario
        if truth_scale is not None or offset is not None:
            raise ConfigError("--truth-scale, --truth-offset and --scenario exclude each other")
        sc = load_scenario(scenario)
        spec = draw_run(sc, cfg, 0 if run is None else run)
        m = sc.measurement
        sensor = X.Sensor(counts=tuple(m.counts.v) if m.kind == "encoder" else (0.0, 0.0),
                          noise=(m.noise.v[0], m.noise.v[2]), random_zero=m.random_zero,
                          seed=spec.noise_seed % 2**32)
        if counts is not None:
            sensor = dataclasses.replace(sensor, counts=counts)
        if noise is not None:
            sensor = dataclasses.replace(sensor, noise=noise)
        ignored = [n for n, v in (("deadband", spec.deadband), ("actuator delay", spec.act_delay),
                                  ("measurement delay", spec.meas_delay)) if v]
        desc = f"scenario {sc.name} run {spec.index}" + (f", actuator offset {spec.offset:+.4g} N m" if spec.offset else "") + (
            f" (not simulated here: {', '.join(ignored)})" if ignored else "")
        return list(spec.p), sensor, desc, spec.offset
    if run is not None:
        raise ConfigError("--run needs --scenario")
    f = 1.0 if truth_scale is None else truth_scale
    if not (math.isfinite(f) and f > 0):
        raise ConfigError(f"--truth-scale = {truth_scale!r}: must be > 0")
    plant = cfg.plant.scaled(f)
    c = coulomb or (0.0, 0.0)
    if any(v < 0 for v in c):
        raise ConfigError(f"--truth-coulomb = {coulomb!r}: must be >= 0")
    o = 0.0 if offset is None else offset
    if not (math.isfinite(o) and abs(o) <= max(cfg.mpc.u_max, -cfg.mpc.u_min)):
        raise ConfigError(f"--truth-offset = {offset!r}: must be finite, within the torque bound")
    sensor = X.Sensor(counts=counts or (8000.0, 8000.0), noise=noise or (0.0, 0.0), seed=seed)
    desc = (f"the configuration's plant scaled by {f:g}" + (f", Coulomb {c[0]:g}, {c[1]:g} N m" if any(c) else "")
            + (f", actuator offset {o:+g} N m" if o else ""))
    return list(X.truth_vector(plant, c)), sensor, desc, o


def run_excite(cfg: Config, spec: X.ExcitationSpec, p_truth, sensor: X.Sensor, desc: str, out: Path,
               offset: float = 0.0):
    for v in sensor.counts:
        if v < 0:
            raise ConfigError(f"--counts = {sensor.counts!r}: must be >= 0 (0: exact angles)")
    for v in sensor.noise:
        if not v >= 0:
            raise ConfigError(f"--noise = {sensor.noise!r}: must be >= 0")
    rec = X.simulate_experiment(cfg, spec, p_truth, sensor, cfg.simulation.substeps, offset)
    out.mkdir(parents=True, exist_ok=True)
    X.write_csv(rec, out / "experiment.csv")
    X.write_meta(rec, spec, sensor, p_truth, cfg, out / "experiment.json", desc, offset)
    import numpy as np
    du = np.abs(np.diff(np.concatenate([[0.0], rec.u])))
    lines = [f"experiment  {spec.kind}, {len(rec.u)} samples at T = {cfg.mpc.T:g} s "
             f"({len(rec.u) * cfg.mpc.T:.2f} s), seed {spec.seed}, on the simulated rig",
             f"truth       {desc}",
             f"sensor      counts/rev {', '.join(f'{c:g}' for c in sensor.counts)}; noise std "
             f"{', '.join(f'{v:g}' for v in sensor.noise)} rad",
             f"torque      max |u| {np.abs(rec.u).max():.3f} N m (bounds [{cfg.mpc.u_min:g}, {cfg.mpc.u_max:g}]), "
             f"max |du| {du.max():.3f} N m/sample (bounds [{cfg.mpc.du_min:g}, {cfg.mpc.du_max:g}])",
             f"angles      q1 in [{rec.q[:, 0].min():+.3f}, {rec.q[:, 0].max():+.3f}], "
             f"q2 in [{rec.q[:, 1].min():+.3f}, {rec.q[:, 1].max():+.3f}] rad",
             f"box         {rec.stopped or 'never left'}",
             f"wrote       {out / 'experiment.csv'}, {out / 'experiment.json'}"]
    return (1 if rec.stopped else 0), lines


def run_emit(cfg: Config, spec: X.ExcitationSpec, folder: Path) -> list[str]:
    """`pendubot excite --emit-c DIR`: the experiment as C data for pendubot_target."""
    from .excite_c import C_FILE, JSON_FILE, emit
    meta = emit(cfg, spec, folder)
    m = cfg.mpc
    return [f"experiment  {spec.kind}, {meta['K']} samples at T = {m.T:g} s ({meta['K'] * m.T:.2f} s), "
            f"seed {spec.seed}, as C data for pendubot_target (id {meta['id'][:12]})",
            f"safety      torque [{m.u_min:g}, {m.u_max:g}] N m, rate [{m.du_min:g}, {m.du_max:g}] N m/sample, "
            f"PD kp {spec.kp:g}, kd {spec.kd:g} about q1 = {spec.q1_ref:.4f}; box |q1 - q1_ref| "
            f"{spec.box_q1:g} rad, |dq1| {spec.box_dq1:g}, |dq2| {spec.box_dq2:g} rad/s",
            f"wrote       {folder / C_FILE}, {folder / JSON_FILE}",
            f"next        pendubot target run --excite {folder} [--driver sim|udp] --out DIR"]


def run_identify(cfg: Config, data_paths, opts: Options, out: Path, masses=None, truth=None):
    exps = D.load(data_paths, cfg, opts.counts)
    res = estimate(exps, cfg, opts)
    hold_id = holdout_simulation(res, exps, cfg)
    hold_cfg = holdout_simulation(res, exps, cfg, params=res.initial)
    rms_id, rms_cfg = R.holdout_rms(hold_id), R.holdout_rms(hold_cfg)
    names = [e.name for e in exps]
    plant = table1_from_identified(res.estimate, cfg.plant, *(masses or (None, None)))
    lines = R.table_lines(res, names, rms_id, rms_cfg, truth)
    if cfg.swingup.energy == "paper":
        lines.append("WARNING     swingup.energy = \"paper\" uses m2, l2, I2 directly, which the data "
                     "does not determine (only theta2, theta5): use \"physical\"")
    if plant.l2 != cfg.plant.l2:
        lines.append(f"note        l2 raised to lc2 = {plant.l2:.4g} (l2 is not in the dynamics)")
    lines.append("Table 1     " + ", ".join(f"{k} {getattr(plant, k):.5g}" for k in R.PLANT_KEYS[:-1])
                 + "  (m1, m2, l2 kept)")
    out.mkdir(parents=True, exist_ok=True)
    toml = R.updated_toml(cfg, plant, res, names)
    (out / "identified.toml").write_text(toml, encoding="utf-8")
    R.write_json(R.result_dict(res, names, rms_id, rms_cfg, plant, truth), out / "estimates.json")
    wrote = [str(out / "identified.toml"), str(out / "estimates.json")]
    if R.plot_holdout(hold_id, hold_cfg, names, out / "holdout.png"):
        wrote.append(str(out / "holdout.png"))
    lines.append("wrote       " + ", ".join(wrote))
    lines.append(f"next        pendubot design --config {out / 'identified.toml'}")
    return (0 if res.solver["success"] else 1), lines, res


def cmd_excite(args) -> int:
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
        for line in run_emit(cfg, spec, Path(args.emit_c)):
            print(line)
        if args.out is None:
            return 0
    p, sensor, desc, offset = truth_for_excite(
        cfg, args.truth_scale, parse_numbers(args.truth_coulomb, 2, "--truth-coulomb"),
        args.scenario, args.run, parse_numbers(args.counts, 2, "--counts"),
        parse_numbers(args.noise, 2, "--noise"), args.seed, args.truth_offset)
    rc, lines = run_excite(cfg, spec, p, sensor, desc, Path(args.out), offset)
    for line in lines:
        print(line)
    return rc


def cmd_identify(args) -> int:
    cfg = load_config(args.config)
    free = tuple(n.strip() for n in args.free.split(",") if n.strip()) if args.free else IDENT_PARAMS
    opts = Options(free=free, interval=args.interval, substeps=args.substeps, holdout=args.holdout,
                   weight_by_resolution=args.weight_by_resolution,
                   counts=parse_numbers(args.counts, 2, "--counts") or (8000.0, 8000.0),
                   coulomb_width=args.coulomb_width,
                   coulomb_guess=parse_numbers(args.coulomb_guess, 2, "--coulomb-guess") or (0.0, 0.0))
    opts.check()
    masses = parse_numbers(args.masses, 2, "--masses")
    if masses is not None and not all(m > 0 for m in masses):
        raise ConfigError(f"--masses = {args.masses!r}: must be > 0")
    truth = None
    if args.truth:
        try:
            truth = json.loads(Path(args.truth).read_text())["identifiable"]
        except (OSError, ValueError, KeyError):
            raise ConfigError(f"--truth = {args.truth!r}: not an experiment.json of pendubot excite") from None
    rc, lines, _ = run_identify(cfg, args.data, opts, Path(args.out), masses, truth)
    for line in lines:
        print(line)
    return rc

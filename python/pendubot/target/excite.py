"""`pendubot target run --excite DIR`: an excitation experiment played by pendubot_target.

    build_excite_target(generated, data)    the target built with DIR's experiment compiled in
    sim_plant(cfg, ...)                     the sim driver's plant: a scenario's run, a scaled
                                            plant, or the design's model
    play(cfg, build_dir, data, out, ...)    run it with any driver, check the C law against
                                            excitation.Player on the logged angles, and write
                                            experiment.csv (t, q1, q2, u) and experiment.json

The target logs each step as it logs the controller's (telemetry.csv); in excitation
mode the status column is the experiment's (excitation.PLAYING, ENDED, STOP_*).
experiment.csv's t is k T, the sample clock the sim and udp plants advance by (one
period per command); `pendubot identify` reads it, or telemetry.csv directly when
the run had no overruns.
"""
from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np

from pendubot_codegen.config import Config, ConfigError
from pendubot_codegen.model import EQUILIBRIA

from pendubot.cside.build import build_folder
from pendubot.ident import excitation as X
from pendubot.ident.excite_c import ExcitationData
from pendubot.sim.simulate import json_safe
from pendubot.target.run import IO_TIMEOUT, launch, read_telemetry, timing_summary

#: pendubot_target's exit status when the experiment stopped (the box, no measurement)
EXIT_STOPPED = 4


def build_excite_target(generated: Path, data: ExcitationData, sanitize: bool = False,
                        build_dir: Path | None = None) -> Path:
    """Build pendubot_target for `generated` with the experiment of `data` compiled in;
    the build folder (build/<generated>-excite-<id>-<folder>[-san] by default)."""
    folder = Path(data.folder).resolve()
    tag = hashlib.sha256(str(folder).encode()).hexdigest()[:8]
    return build_folder(generated, build_dir, sanitize, defines=[f"PDB_EXCITE_DIR={folder}"],
                        suffix=f"-excite-{data.id[:8]}-{tag}", target="pendubot_target")


def sim_plant(cfg: Config, scenario=None, run=None, truth_scale=None, coulomb=None):
    """(target arguments, truth parameter vector or None, actuator offset, description) of
    the sim driver's plant: run `run` of a campaign scenario (its truth plant, actuator
    offset, encoder counts and angle noise), the configuration's plant scaled (with
    Coulomb friction), or, with neither, the design's own model."""
    if scenario is not None:
        from pendubot.sim.rig import draw_run
        from pendubot.sim.scenario import load_scenario
        if truth_scale is not None:
            raise ConfigError("--truth-scale and --scenario exclude each other")
        sc = load_scenario(scenario)
        spec = draw_run(sc, cfg, 0 if run is None else run)
        p, offset = list(spec.p), spec.offset
        args = ["--truth-params", ",".join(repr(float(v)) for v in p), "--disturbance", repr(offset)]
        m = sc.measurement
        if m.kind == "encoder":
            if m.counts.v[0] != m.counts.v[1] or m.noise.v[0] != m.noise.v[2]:
                raise ConfigError(f"--scenario = {scenario!r}: its two encoders differ (counts "
                                  f"{list(m.counts.v)}, noise {m.noise.v[0]:g}, {m.noise.v[2]:g}): the sim "
                                  "driver has one --counts-per-rev and one --noise-angle")
            args += ["--counts-per-rev", str(int(m.counts.v[0]))]
            if m.noise.v[0] > 0:
                args += ["--noise-angle", repr(float(m.noise.v[0])), "--seed", str(spec.noise_seed % 2**31)]
        ignored = [n for n, v in (("deadband", spec.deadband), ("actuator delay", spec.act_delay),
                                  ("measurement delay", spec.meas_delay),
                                  ("sensor zero errors", any(spec.angle_offset))) if v]
        desc = (f"scenario {sc.name} run {spec.index} (truth plant, actuator offset {offset:+.4g} N m"
                + (f"; not simulated here: {', '.join(ignored)}" if ignored else "") + ")")
        return args, p, offset, desc
    if run is not None:
        raise ConfigError("--run needs --scenario")
    if truth_scale is None and coulomb is None:
        return [], None, 0.0, "the design's model (pdb_rk4)"
    f = 1.0 if truth_scale is None else truth_scale
    if not (math.isfinite(f) and f > 0):
        raise ConfigError(f"--truth-scale = {truth_scale!r}: must be > 0")
    c = coulomb or (0.0, 0.0)
    if any(v < 0 for v in c):
        raise ConfigError(f"--truth-coulomb = {coulomb!r}: must be >= 0")
    p = list(X.truth_vector(cfg.plant.scaled(f), c))
    return (["--truth-params", ",".join(repr(float(v)) for v in p)], p, 0.0,
            f"the configuration's plant scaled by {f:g}" + (f", Coulomb {c[0]:g}, {c[1]:g} N m" if any(c) else ""))


def law_check(cfg: Config, spec: X.ExcitationSpec, q, u, io, status) -> dict:
    """The Python law (excitation.Player) on the angles the target logged (NaN where the
    driver timed out, as the C saw them): its torques and statuses against the C's."""
    player = X.Player(cfg, spec)
    gap, mismatched, over = 0.0, 0, None
    for k in range(len(u)):
        qk = (math.nan, math.nan) if io[k] & IO_TIMEOUT else q[k]
        uk = player.step(qk)
        if uk is None:
            over = k
            break
        gap = max(gap, abs(uk - u[k]))
        mismatched += int(player.status != status[k])
    return {"samples": len(u), "max_abs_gap": gap if over is None else math.inf,
            "status_mismatches": mismatched, "python_over_at": over, "stopped": player.stopped,
            "status": player.status}


def play(cfg: Config, build_dir: Path, data: ExcitationData, out: Path, driver: str = "sim",
         target_args=(), plant_args=(), truth=None, offset: float = 0.0, plant_desc: str = "") -> tuple:
    """Play the experiment on the target; (exit code, printed lines, result dict)."""
    out = Path(out)
    args = list(target_args)
    if driver == "udp":   # the Python plant starts hanging at rest, as the sim driver does
        plant_args = ["--x0=" + ",".join(repr(float(v)) for v in EQUILIBRIA["down-down"]), *plant_args]
    p, res = launch(cfg, build_dir, out, driver, ["--excite", "1", *args], plant_args,
                    timeout_s=data.K * data.T * 3 + 60, accept=(0, 3, EXIT_STOPPED))
    traj = read_telemetry(res["telemetry"], cfg.mpc.T)
    n = len(traj.u)
    q = traj.x[:n][:, [0, 2]]
    u = traj.u
    io = traj.extra["io_flags"]
    law = law_check(cfg, data.spec, q, u, io, traj.status)
    timing = timing_summary(traj) if n else {"steps": 0, "overruns": 0}
    t = np.arange(n) * cfg.mpc.T
    rec = X.Record(t, q, u, np.full((n, 4), np.nan), law["stopped"], cfg.mpc.T)
    X.write_csv(rec, out / "experiment.csv")
    du = np.abs(np.diff(np.concatenate([[0.0], u]))) if n else np.zeros(1)
    meta = {"config": cfg.source, "T": cfg.mpc.T, "samples": n, "stopped": law["stopped"],
            "spec": {k: getattr(data.spec, k) for k in data.spec.__dataclass_fields__},
            "excitation_id": data.id, "runner": f"pendubot_target --driver {driver}",
            "target_returncode": res["returncode"], "target": res["target_stdout"],
            "truth_source": plant_desc, "law_check": law, "timing": timing,
            "max_abs_u": float(np.abs(u).max()) if n else 0.0, "max_abs_du": float(du.max()),
            "q1_range": [float(q[:, 0].min()), float(q[:, 0].max())] if n else None,
            "q2_range": [float(q[:, 1].min()), float(q[:, 1].max())] if n else None}
    if truth is not None:
        meta.update(X.truth_summary(truth, offset))
    (out / "experiment.json").write_text(json.dumps(json_safe(meta), indent=2) + "\n", encoding="utf-8")
    ok_law = law["max_abs_gap"] <= 1e-12 and law["status_mismatches"] == 0
    m = cfg.mpc
    lines = [f"experiment  {data.spec.kind}, {data.K} samples at T = {m.T:g} s (id {data.id[:12]}), "
             f"on pendubot_target --driver {driver}",
             f"plant       {plant_desc}" if driver == "sim" else "plant       the udp plant (python -m pendubot.target.udp_plant)",
             f"recorded    {n} samples ({n * m.T:.2f} s): the signal's and the ramp back to 0",
             f"torque      max |u| {meta['max_abs_u']:.3f} N m (bounds [{m.u_min:g}, {m.u_max:g}]), "
             f"max |du| {meta['max_abs_du']:.3f} N m/sample (bounds [{m.du_min:g}, {m.du_max:g}])"]
    if n:
        lines.append(f"angles      q1 in [{q[:, 0].min():+.3f}, {q[:, 0].max():+.3f}], "
                     f"q2 in [{q[:, 1].min():+.3f}, {q[:, 1].max():+.3f}] rad (measured)")
    lines += [f"box         {law['stopped'] or 'never left'}",
              f"law check   excitation.Player on the logged angles: max |u_C - u_Py| "
              f"{law['max_abs_gap']:.1e} N m over {n} samples, statuses "
              + ("identical" if law["status_mismatches"] == 0 else f"{law['status_mismatches']} differ")
              + ("" if ok_law else "  FAILED (limit 1e-12)"),
              f"target      {res['target_stdout']}"]
    if timing.get("overruns"):
        lines.append(f"note        {timing['overruns']} overruns: the sim and udp plants advance one period "
                     "per command (experiment.csv's t = k T holds); on a rig an overrun holds the torque "
                     "longer: repeat the experiment")
    if res["target_stderr"]:
        lines.append(f"target said {res['target_stderr']}")
    lines += [f"wrote       {out / 'telemetry.csv'}, {out / 'experiment.csv'}, {out / 'experiment.json'}",
              f"next        pendubot identify --data {out / 'experiment.csv'}"
              + (f" --truth {out / 'experiment.json'}" if truth is not None else "") + " --out DIR"]
    rc = 0 if (res["returncode"] == 0 and ok_law) else 1
    return rc, lines, {**res, "law": law, "traj": traj, "meta": meta}

"""The RealAIGym pendubot leaderboards' benchmarks as campaign scenarios
(configs/campaigns/dfki/*.toml, run by `pendubot campaign --scenario FILE`).

A scenario file has one table, [dfki], of one of three kinds:
    "robustness"   their robustness leaderboard v2: criteria, each a sweep of levels x
                   repetitions of a 10 s swing-up from hanging, success = the final state
                   within epsilon of the goal, scored per criterion by its rule
                   (dfki_scores.criterion_score), overall = the criteria's mean;
    "performance"  their simulation v2 leaderboard: one nominal run, its five criteria
                   and score (dfki_scores.performance_v2); `runs` seeded repeats;
    "resets"       their v3 (ICRA 2025) simulation: 60 s with random resets, score =
                   time up / 60; run 0 draws the resets from their seed, run i from seed + i.
Every run goes through our controller behind their interface (double_pendulum.py) on
their plant and loop (dfki_plant.py, dfki_sim.py). The file holds their numbers (plant,
levels, repetitions) and the published scores to compare with; docs/dfki.md says where
each comes from and where our simulation departs from theirs.
"""
from __future__ import annotations

import math
import multiprocessing as mp
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pendubot_codegen.config import ConfigError, read_toml

from . import dfki_scores as S
from .dfki_plant import FIELDS as PLANT_FIELDS, DfkiPlant
from .dfki_sim import Imperfections, gauss_perturbations, simulate, v3_schedule
from .double_pendulum import HOLDS, MEASURES

KINDS = ("robustness", "performance", "resets")
#: a criterion's kind -> what its level values mean
CRITERION_KINDS = ("model", "meas_noise", "u_noise", "u_responsiveness", "delay", "perturbation")
RULES = ("each", "majority")
#: the model criterion's parameters: their names (m1r1, m2r2: m r with m kept, I about the axis kept)
MODEL_PARAMS = ("Ir", "m1r1", "I1", "b1", "cf1", "m2r2", "m2", "I2", "b2", "cf2")


@dataclass(frozen=True)
class Criterion:
    name: str
    kind: str
    rule: str
    values: tuple = ()                # the levels (model: one sweep per parameter)
    repetitions: int = 1
    parameters: tuple = ()            # model: ((name, mode, lo, hi), ...); mode abs | rel
    mode: str = ""                    # meas_noise: "vel" | "posvel"; delay: "posvel" | "vel"
    pulses_per_joint: int = 3         # perturbation
    min_t_dist: float = 1.0
    sigma_minmax: tuple = (0.05, 0.1)
    amp_minmax: tuple = (0.5, 5.0)

    def levels(self, plant: DfkiPlant) -> list[tuple[str, float]]:
        """(label, value) per level; the model criterion's labels name the parameter."""
        if self.kind == "model":
            out = []
            for name, how, lo, hi in self.parameters:
                nominal = _model_nominal(plant, name)
                vals = np.linspace(lo, hi, len(self.values) or 21)
                if how == "rel":
                    vals = vals * nominal
                out += [(name, float(v)) for v in vals]
            return out
        if self.kind == "perturbation":
            return [("pulses", 0.0)]
        return [(self.kind, float(v)) for v in self.values]


@dataclass(frozen=True)
class DfkiScenario:
    name: str
    source: str
    kind: str
    description: str
    plant: DfkiPlant
    dt: float
    t_final: float
    x0: tuple
    goal: tuple
    epsilon: tuple
    measure: str
    hold: str
    seed: int
    runs: int = 1
    criteria: tuple = ()
    n_disturbances: int = 15
    reset_length: float = 0.2
    reset_plant_tl2: float = 6.0      # v3: the reset PID drives the elbow too
    published: tuple = field(default=())   # ((controller, {score name: value}), ...)

    def specs(self) -> list[tuple]:
        """Every run: (criterion index, level index, repetition); (-1, 0, i) for run i of
        a performance or resets scenario."""
        if self.kind != "robustness":
            return [(-1, 0, i) for i in range(self.runs)]
        out = []
        for ci, c in enumerate(self.criteria):
            for li, _ in enumerate(c.levels(self.plant)):
                out += [(ci, li, r) for r in range(c.repetitions)]
        return out


def _model_nominal(p: DfkiPlant, name: str) -> float:
    return {"m1r1": p.m1 * p.r1, "m2r2": p.m2 * p.r2}.get(name, getattr(p, name, None))


def _model_plant(p: DfkiPlant, name: str, v: float) -> DfkiPlant:
    """Their check_modelpar_robustness: m r changes r (m kept); the rest is set as is."""
    if name == "m1r1":
        return p.with_(r1=v / p.m1)
    if name == "m2r2":
        return p.with_(r2=v / p.m2)
    return p.with_(**{name: v})


# -- loading --------------------------------------------------------------------------
def is_dfki_scenario(path) -> bool:
    """A campaign file with a [dfki] table (read cheaply; errors are load_dfki_scenario's)."""
    try:
        raw = read_toml(Path(path), "the scenario")
    except ConfigError:
        return False
    return "dfki" in raw


def _num(v, key: str, lo=-math.inf, hi=math.inf, integer=False):
    ok = isinstance(v, int) if integer else isinstance(v, (int, float))
    if isinstance(v, bool) or not ok or not math.isfinite(v) or not lo <= v <= hi:
        what = "an integer" if integer else "a finite number"
        raise ConfigError(f"{key} = {v!r}: must be {what} in [{lo:g}, {hi:g}]")
    return v


def _vecn(v, key: str, n: int, lo=-math.inf, hi=math.inf) -> tuple:
    if not isinstance(v, list) or len(v) != n:
        raise ConfigError(f"{key} = {v!r}: must be a list of {n} numbers")
    return tuple(float(_num(x, f"{key}[{i}]", lo, hi)) for i, x in enumerate(v))


def _check_keys(d: dict, known, where: str) -> None:
    if not isinstance(d, dict):
        raise ConfigError(f"{where} = {d!r}: must be a table")
    for k in d:
        if k not in known:
            raise ConfigError(f"{where}.{k}: unknown key (known: {', '.join(known)})")


def _linspace(v, key: str, lo=-math.inf, hi=math.inf) -> tuple:
    _check_keys(v, ("start", "stop", "num"), key)
    for k in ("start", "stop", "num"):
        if k not in v:
            raise ConfigError(f"{key}.{k}: missing")
    a, b = _num(v["start"], key + ".start", lo, hi), _num(v["stop"], key + ".stop", lo, hi)
    n = _num(v["num"], key + ".num", 1, 1000, integer=True)
    return tuple(float(x) for x in np.linspace(a, b, n))


def _criterion(d: dict, i: int) -> Criterion:
    where = f"dfki.criterion[{i}]"
    _check_keys(d, ("name", "kind", "rule", "values", "levels", "repetitions", "parameters", "mode",
                    "pulses_per_joint", "min_t_dist", "sigma_minmax", "amp_minmax"), where)
    kind = d.get("kind")
    if kind not in CRITERION_KINDS:
        raise ConfigError(f"{where}.kind = {kind!r}: must be one of {', '.join(CRITERION_KINDS)}")
    rule = d.get("rule", "each")
    if rule not in RULES:
        raise ConfigError(f"{where}.rule = {rule!r}: must be one of {', '.join(RULES)}")
    name = d.get("name", kind)
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{where}.name = {name!r}: must be a non-empty string")
    reps = _num(d.get("repetitions", 1), where + ".repetitions", 1, 10_000, integer=True)
    kw = {}
    if kind == "model":
        params = d.get("parameters")
        if not isinstance(params, dict) or not params:
            raise ConfigError(f"{where}.parameters = {params!r}: must be a table "
                              "name = [\"abs\" | \"rel\", lo, hi]")
        out = []
        for pname, spec in params.items():
            if pname not in MODEL_PARAMS:
                raise ConfigError(f"{where}.parameters.{pname}: unknown (known: {', '.join(MODEL_PARAMS)})")
            if (not isinstance(spec, list) or len(spec) != 3 or spec[0] not in ("abs", "rel")):
                raise ConfigError(f"{where}.parameters.{pname} = {spec!r}: must be "
                                  "[\"abs\" | \"rel\", lo, hi]")
            lo = _num(spec[1], f"{where}.parameters.{pname}[1]")
            hi = _num(spec[2], f"{where}.parameters.{pname}[2]")
            out.append((pname, spec[0], float(lo), float(hi)))
        kw["parameters"] = tuple(out)
        if "values" in d:
            raise ConfigError(f"{where}.values: not for the model criterion (levels = N: "
                              "N values from lo to hi per parameter)")
        n = _num(d.get("levels", 21), where + ".levels", 1, 1000, integer=True)
        kw["values"] = tuple(range(n))
    elif kind == "perturbation":
        kw["pulses_per_joint"] = _num(d.get("pulses_per_joint", 3), where + ".pulses_per_joint",
                                      1, 100, integer=True)
        kw["min_t_dist"] = float(_num(d.get("min_t_dist", 1.0), where + ".min_t_dist", 0, 1e3))
        kw["sigma_minmax"] = _vecn(d.get("sigma_minmax", [0.05, 0.1]), where + ".sigma_minmax", 2, 1e-6, 1e3)
        kw["amp_minmax"] = _vecn(d.get("amp_minmax", [0.5, 5.0]), where + ".amp_minmax", 2, 0, 1e3)
    else:
        if "levels" in d:
            raise ConfigError(f"{where}.levels: only for the model criterion (here: values)")
        if "values" not in d:
            raise ConfigError(f"{where}.values: missing (a table start, stop, num)")
        lo = {"u_responsiveness": 1e-6}.get(kind, 0.0)
        kw["values"] = _linspace(d["values"], where + ".values", lo, 1e3)
    if kind in ("meas_noise", "delay"):
        mode = d.get("mode", "vel" if kind == "meas_noise" else "posvel")
        if mode not in ("vel", "posvel"):
            raise ConfigError(f"{where}.mode = {mode!r}: must be 'vel' or 'posvel'")
        kw["mode"] = mode
    return Criterion(name=name, kind=kind, rule=rule, repetitions=reps, **kw)


def load_dfki_scenario(path) -> DfkiScenario:
    p = Path(path)
    raw = read_toml(p, "the scenario")
    _check_keys(raw, ("dfki",), "the scenario")
    d = raw["dfki"]
    _check_keys(d, ("kind", "description", "seed", "runs", "plant", "run", "controller",
                    "criterion", "resets", "published"), "dfki")
    kind = d.get("kind")
    if kind not in KINDS:
        raise ConfigError(f"dfki.kind = {kind!r}: must be one of {', '.join(KINDS)}")
    _check_keys(d.get("plant", {}), PLANT_FIELDS, "dfki.plant")
    plant = DfkiPlant.from_parameters({k: _num(v, "dfki.plant." + k) for k, v in d.get("plant", {}).items()})
    run = d.get("run", {})
    _check_keys(run, ("dt", "t_final", "x0", "goal", "epsilon"), "dfki.run")
    dt = float(_num(run.get("dt", 0.002), "dfki.run.dt", 1e-5, 0.1))
    t_final = float(_num(run.get("t_final", 10.0), "dfki.run.t_final", dt, 3600.0))
    ctl = d.get("controller", {})
    _check_keys(ctl, ("measure", "hold"), "dfki.controller")
    measure, hold = ctl.get("measure", "angles"), ctl.get("hold", "zoh")
    if measure not in MEASURES:
        raise ConfigError(f"dfki.controller.measure = {measure!r}: must be one of {', '.join(MEASURES)}")
    if hold not in HOLDS:
        raise ConfigError(f"dfki.controller.hold = {hold!r}: must be one of {', '.join(HOLDS)}")
    crits = d.get("criterion", [])
    if kind == "robustness":
        if not isinstance(crits, list) or not crits:
            raise ConfigError("dfki.criterion: a robustness scenario needs [[dfki.criterion]] tables")
        criteria = tuple(_criterion(c, i) for i, c in enumerate(crits))
        names = [c.name for c in criteria]
        if len(set(names)) != len(names):
            raise ConfigError(f"dfki.criterion names = {names!r}: must be distinct")
    elif crits:
        raise ConfigError(f"dfki.criterion: only for kind = 'robustness', not {kind!r}")
    else:
        criteria = ()
    res = d.get("resets", {})
    if kind != "resets" and res:
        raise ConfigError(f"dfki.resets: only for kind = 'resets', not {kind!r}")
    _check_keys(res, ("n_disturbances", "reset_length", "elbow_torque_limit"), "dfki.resets")
    published = []
    for i, row in enumerate(d.get("published", [])):
        _check_keys(row, ("controller", "scores"), f"dfki.published[{i}]")
        sc = row.get("scores", {})
        if not isinstance(row.get("controller"), str) or not isinstance(sc, dict):
            raise ConfigError(f"dfki.published[{i}] = {row!r}: needs controller = \"...\" and scores = {{...}}")
        published.append((row["controller"], {k: float(_num(v, f"dfki.published[{i}].scores.{k}"))
                                               for k, v in sc.items()}))
    desc = d.get("description", "")
    if not isinstance(desc, str):
        raise ConfigError(f"dfki.description = {desc!r}: must be a string")
    return DfkiScenario(
        name=p.stem, source=str(p), kind=kind, description=desc, plant=plant, dt=dt,
        t_final=t_final,
        x0=_vecn(run.get("x0", [0.0, 0.0, 0.0, 0.0]), "dfki.run.x0", 4),
        goal=_vecn(run.get("goal", [math.pi, 0.0, 0.0, 0.0]), "dfki.run.goal", 4),
        epsilon=_vecn(run.get("epsilon", [0.35, 0.35, 1.0, 1.0]), "dfki.run.epsilon", 4, 0.0),
        measure=measure, hold=hold,
        seed=_num(d.get("seed", 0), "dfki.seed", 0, 2**32 - 1, integer=True),
        runs=_num(d.get("runs", 1), "dfki.runs", 1, 1_000_000, integer=True),
        criteria=criteria,
        n_disturbances=_num(res.get("n_disturbances", 15), "dfki.resets.n_disturbances", 1, 1000,
                            integer=True),
        reset_length=float(_num(res.get("reset_length", 0.2), "dfki.resets.reset_length", 0, 60)),
        reset_plant_tl2=float(_num(res.get("elbow_torque_limit", 6.0),
                                   "dfki.resets.elbow_torque_limit", 0, 1e3)),
        published=tuple(published))


# -- one run --------------------------------------------------------------------------
def run_one(sc: DfkiScenario, spec: tuple, controller) -> dict:
    """One run of the scenario (spec from sc.specs()) with `controller` (their interface)."""
    ci, li, rep = spec
    rng = np.random.default_rng(np.random.SeedSequence([sc.seed, ci + 1, li, rep]))
    plant, imp, resets = sc.plant, Imperfections(), None
    row = {"criterion": "", "label": "", "level": li, "value": math.nan, "rep": rep}
    if ci >= 0:
        c = sc.criteria[ci]
        label, v = c.levels(sc.plant)[li]
        row.update(criterion=c.name, label=label, value=v)
        if c.kind == "model":
            plant = _model_plant(plant, label, v)
        elif c.kind == "meas_noise":
            imp = Imperfections(meas_sigma=(0.0, 0.0, v, v) if c.mode == "vel" else (v,) * 4)
        elif c.kind == "u_noise":
            imp = Imperfections(u_sigma=v)
        elif c.kind == "u_responsiveness":
            imp = Imperfections(u_responsiveness=v)
        elif c.kind == "delay":
            imp = Imperfections(delay=v, delay_mode=c.mode)
        elif c.kind == "perturbation":
            arr, *_ = gauss_perturbations(sc.t_final, sc.dt, rng, c.pulses_per_joint,
                                          c.min_t_dist, c.sigma_minmax, c.amp_minmax)
            imp = Imperfections(perturbation=arr)
    if sc.kind == "resets":
        # their leaderboard's draws for run 0 (np.random.seed(333) before the wrapper)
        resets = v3_schedule(np.random.RandomState(sc.seed + rep), sc.n_disturbances,
                             sc.t_final, sc.reset_length)
        plant = plant.with_(tl2=sc.reset_plant_tl2)
    controller.reset()
    controller.init()
    inner = getattr(controller, "c", None)
    before = inner.totals() if hasattr(inner, "totals") else None
    t0 = time.perf_counter()
    tr = simulate(plant, controller, sc.x0, sc.t_final, sc.dt, imp, rng, resets)
    row["wall_s"] = time.perf_counter() - t0
    row["success"] = S.final_success(tr.X[-1], sc.goal, sc.epsilon)
    row.update({f"x{i}": float(tr.X[-1][i]) for i in range(4)})
    row["restarts"] = getattr(controller, "restarts", 0)
    if before is not None:   # the NMPC's (nmpc/route_controller.py), over the run's every restart
        after = inner.totals()
        row.update({f"nmpc_{k}": after[k] - before[k] for k in after})
    if sc.kind == "performance":
        row.update(S.performance_v2(tr, sc.plant, sc.t_final))
    elif sc.kind == "resets":
        row.update(S.resets_v3(tr, sc.plant, sc.t_final))
    return row


# -- many runs ------------------------------------------------------------------------
_W: dict = {}


def _worker_init(sc, config, generated, nmpc_lib=None, supervisor=None):
    from .double_pendulum import make_controller
    _W["sc"] = sc
    _W["ctl"] = make_controller(config, generated, sc.measure, sc.hold, nmpc_lib=nmpc_lib,
                                supervisor=supervisor)


def _nmpc_lib(config, generated, supervisor=None) -> str | None:
    """controller.kind = "nmpc" on the Python supervisor: its NMPC's library built here, once,
    before the workers load it (the C supervisor's is the folder's libpdb_route.so)."""
    from pendubot.command_common import generated_lib
    from pendubot_codegen.config import load_config
    from pendubot_codegen.design import make_design
    from .double_pendulum import build_nmpc_for, choose_regulator
    cfg = load_config(config)
    if choose_regulator(cfg, supervisor) != "python":
        return None
    lib, _ = generated_lib(make_design(cfg), Path(generated))
    return str(build_nmpc_for(cfg, lib, Path(generated)))


def _worker_run(spec):
    return run_one(_W["sc"], spec, _W["ctl"])


def run_benchmark(sc: DfkiScenario, config, generated, workers: int | None = None,
                  runs: int | None = None, progress: bool = True,
                  supervisor: str | None = None) -> list[dict]:
    """Every run of sc (or its first `runs`), on `workers` processes (default: the cores);
    supervisor: make_controller's (an NMPC configuration's "c" or "python")."""
    specs = sc.specs()
    if runs is not None:
        specs = specs[:runs]
    workers = max(1, min(workers or os.cpu_count() or 1, len(specs)))
    rows, t0 = [], time.perf_counter()
    ctx = mp.get_context("fork")
    nmpc_lib = _nmpc_lib(config, generated, supervisor)
    # a worker's controller made here first: an error in a pool's initializer would restart
    # the worker for ever instead of reaching the user
    init = (sc, str(config), str(generated), nmpc_lib, supervisor)
    _worker_init(*init)
    with ctx.Pool(workers, _worker_init, init) as pool:
        for row in pool.imap(_worker_run, specs, chunksize=1):
            rows.append(row)
            if progress and (len(rows) % 10 == 0 or len(rows) == len(specs)):
                el = time.perf_counter() - t0
                eta = el / len(rows) * (len(specs) - len(rows))
                print(f"\r  {sc.name}: {len(rows)}/{len(specs)} runs, "
                      f"{sum(r['success'] for r in rows)} succeeded, {el:.0f} s, ~{eta:.0f} s left",
                      end="", file=sys.stderr, flush=True)
    if progress:
        print(file=sys.stderr)
    return rows


def summarize(sc: DfkiScenario, rows: list[dict]) -> dict:
    out = {"scenario": sc.name, "kind": sc.kind, "runs": len(rows),
           "successes": int(sum(r["success"] for r in rows))}
    if sc.kind == "robustness":
        crit = {}
        for ci, c in enumerate(sc.criteria):
            levels = c.levels(sc.plant)
            per_level = [[r["success"] for r in rows if r["criterion"] == c.name and r["level"] == li]
                         for li in range(len(levels))]
            if any(not lv for lv in per_level):
                continue   # a --runs cut short: no score for an incomplete criterion
            crit[c.name] = {"score": S.criterion_score(per_level, c.rule), "rule": c.rule,
                            "levels": [{"label": lab, "value": v, "rate": float(np.mean(s))}
                                       for (lab, v), s in zip(levels, per_level)]}
        out["criteria"] = crit
        if len(crit) == len(sc.criteria):
            out["overall"] = float(np.mean([v["score"] for v in crit.values()]))
    elif sc.kind == "performance":
        r0 = rows[0]
        out.update({k: r0[k] for k in ("score", "swingup_time", "energy", "tau_cost",
                                       "tau_smoothness", "velocity_cost")})
        out["score_mean"] = float(np.mean([r["score"] for r in rows]))
    else:
        out["score"] = rows[0]["score"]   # run 0: their seed
        s = np.array([r["score"] for r in rows])
        out["score_mean"], out["score_min"] = float(s.mean()), float(s.min())
        out["uptime"] = rows[0]["uptime"]
    return out


def table_lines(sc: DfkiScenario, s: dict, ours: str = "pendubot-mpc (generated C)") -> list[str]:
    """Their leaderboard's columns, our row first, then the published rows of the file."""
    if sc.kind == "robustness":
        names = [c.name for c in sc.criteria]
        head = ["controller"] + names + ["overall"]
        rows = [[ours] + [f"{s['criteria'][n]['score']:.3f}" if n in s["criteria"] else "-" for n in names]
                + [f"{s['overall']:.3f}" if "overall" in s else "-"]]
        for who, sco in sc.published:
            rows.append([who] + [f"{sco[n]:.3f}" if n in sco else "-" for n in names]
                        + [f"{sco['overall']:.3f}" if "overall" in sco else "-"])
    elif sc.kind == "performance":
        cols = ("swingup_time", "energy", "tau_cost", "tau_smoothness", "velocity_cost", "score")
        head = ["controller"] + list(cols)
        rows = [[ours] + [f"{s[c]:.3f}" for c in cols]]
        for who, sco in sc.published:
            rows.append([who] + [f"{sco[c]:.3f}" if c in sco else "-" for c in cols])
    else:   # run 0 is their seed's, as their board; the mean over the runs beside it
        head = ["controller", "uptime", "score", f"mean score of {s['runs']} runs"]
        rows = [[ours, f"{s['uptime']:.2f}", f"{s['score']:.3f}", f"{s['score_mean']:.3f}"]]
        for who, sco in sc.published:
            rows.append([who] + [f"{sco[c]:.3f}" if c in sco else "-" for c in ("uptime", "score")]
                        + ["-"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines

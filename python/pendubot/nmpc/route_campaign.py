"""Route campaigns (issue 20, item 3): `pendubot campaign --scenario configs/campaigns/route*.toml`.

A route scenario is a campaign scenario (sim/scenario.py) with a [route] table: its truth
(drawn parameters, friction, offsets) and measurement (encoder angles, delays, glitches)
are drawn per run exactly as for the linear MPC's campaigns (sim/rig.draw_run, the same
seeds), the start is the route's first equilibrium touched as [initial] says (or, with
[initial] kind = "anywhere", any state, the first leg flown from there), and each
leg's dwell is drawn from route.dwell (its own stream, so the rigs do not change with it).
The configuration's NMPC (the generated C; [nmpc]) runs behind the estimator of the
configuration's built library (nmpc/route_controller.py), in Python on sim/rig.simulate_rig.

A run *completes* when every leg was reached within route.leg_timeout (judged by the
controller, on its estimate), every commanded torque and rate was within the bounds, and
the true state at each leg's end was within the tolerances of that leg's equilibrium.
Otherwise its class says the first thing that went wrong: "timeout" (a leg not reached),
"off_target" (the estimate said reached, the truth was not there), "out_of_bounds",
"nonfinite" (the truth left the finite numbers).
"""
from __future__ import annotations

import dataclasses
import math
import multiprocessing as mp
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pendubot_codegen.config import Config, ConfigError
from pendubot_codegen.task import EQUILIBRIA

from pendubot.sim.rig import draw_run, drawn_row, simulate_rig
from pendubot.sim.scenario import Scenario

from .problem import Ocp, equilibrium_reference, ocp_from_config
from .route import RouteSpec, leg_results, parse_route, within, wrapped_error
from pendubot.cside.estimator_binding import CEstimator

from .route_controller import RouteController, check_estimator

#: a run's classes, the success first; "error": the run raised (its message in the row)
CLASSES = ("complete", "timeout", "off_target", "out_of_bounds", "nonfinite", "error")
#: the route stream's tag in each run's seed sequence (draw_run uses [seed, index])
_ROUTE_STREAM = 20


@dataclass(frozen=True)
class RouteRunSpec:
    """One run: the rig (sim/rig.RunSpec, started at the route's first equilibrium) and the
    route with its drawn dwells."""
    rig: object
    route: RouteSpec


def route_spec(sc: Scenario, index: int) -> RouteSpec:
    """The route of run `index`: [route]'s rules, each leg's dwell drawn (pure)."""
    r = sc.route
    legs = parse_route(r.legs)
    rng = np.random.default_rng(np.random.SeedSequence([sc.campaign.seed, index, _ROUTE_STREAM]))
    dwells = tuple(float(rng.uniform(r.dwell.lo, r.dwell.hi)) for _ in legs[1:])
    return RouteSpec(legs, dwell=dwells[0], settle=r.settle, tol_angle=r.tol_angle,
                     tol_rate=r.tol_rate, leg_timeout=r.leg_timeout, dwells=dwells)


def draw_route_run(sc: Scenario, cfg: Config, index: int) -> RouteRunSpec:
    """Run `index`: the rig of draw_run, its touch moved to the route's first equilibrium
    (an "anywhere" start stays where draw_run put it), and long enough for every leg's
    timeout and dwell (the run stops when the route does)."""
    rs = route_spec(sc, index)
    rig = draw_run(sc, cfg, index)
    x0 = np.array(rig.x0, float)
    if sc.initial.kind == "touch":
        x0 = np.array(EQUILIBRIA[rs.legs[0]]) + (x0 - np.array(EQUILIBRIA["down-down"]))
    longest = sum(rs.leg_timeout + rs.settle + d for d in rs.dwells) + 1.0
    return RouteRunSpec(dataclasses.replace(rig, x0=tuple(float(v) for v in x0), duration=longest), rs)


def judge(spec: RouteRunSpec, ctl: RouteController, tr, ocp: Ocp) -> dict:
    """A run's row: its class, each leg's times and true errors, the bounds.

    Legs are judged in turn, each on the true state (tr.x) and the commanded torques; the
    first leg that fails names the class: "out_of_bounds" (a torque or rate past its bound
    in the leg), "timeout" (not reached), "off_target" (reached by the estimate, but the
    truth outside the tolerances at a sample of the settle window that counted it as
    reached, or at the leg's end). A run whose truth left the finite numbers is "nonfinite"."""
    seq, T, rs = ctl.seq, ctl.T, spec.route
    n = len(tr.u)
    x_end = np.vstack([tr.x, tr.x[-1:]]) if n else np.zeros((1, 4))
    legs = leg_results(seq, x_end, tr.u, (ocp.u_min, ocp.u_max), (ocp.du_min, ocp.du_max), n) if n else ()
    end = seq.legs[-1].k_end if (seq.legs and seq.legs[-1].k_end is not None) else n
    row = {"index": spec.rig.index, "legs_reached": sum(l.reached for l in legs),
           "duration_s": end * T, "max_abs_u": float(np.max(np.abs(tr.u))) if n else 0.0,
           "restarts": getattr(ctl, "restarts", 0), "qp_failures": getattr(ctl, "qp_failures", 0),
           "no_state": getattr(ctl, "no_state", 0), "hold_switches": getattr(ctl, "hold_switches", 0)}
    du = np.diff(np.concatenate([[0.0], tr.u]))[1:] if n else np.zeros(0)
    row["max_abs_du"] = float(np.max(np.abs(du))) if len(du) else 0.0
    cls, failed = "complete", ""
    for i, (l, ev) in enumerate(zip(legs, seq.legs)):
        row[f"leg{i + 1}_reach_s"] = (l.t_reached - l.t_start) if l.reached else None
        e = np.abs(np.array(l.final_error))
        row[f"leg{i + 1}_err_angle"] = float(max(e[0], e[2]))
        row[f"leg{i + 1}_err_rate"] = float(max(e[1], e[3]))
        true_off = False
        if l.reached:
            win = range(ev.k_reached, min(ev.k_reached + seq.settle_n, len(x_end)))
            true_off = not all(within(rs, x_end[k], ev.ref.x) for k in win)
            true_off = true_off or not (max(e[0], e[2]) < rs.tol_angle and max(e[1], e[3]) < rs.tol_rate)
            hold = x_end[ev.k_reached:min(ev.k_end, len(x_end) - 1) + 1]
            row[f"leg{i + 1}_hold_err_angle"] = float(np.max(np.abs(
                [wrapped_error(x, ev.ref.x)[[0, 2]] for x in hold]))) if len(hold) else 0.0
        if cls == "complete":
            if not l.within_bounds:
                cls = "out_of_bounds"
            elif not l.reached:
                cls = "timeout"
            elif true_off:
                cls = "off_target"
            failed = l.target if cls != "complete" else ""
    if tr.nonfinite:
        cls = "nonfinite"
    elif cls == "complete" and seq.state != "complete":
        cls = "timeout"   # the route stopped before its last leg began (no leg left to blame)
    row["class"] = cls
    row["success"] = cls == "complete"
    row["failed_leg"] = failed
    return row


def run_one(spec: RouteRunSpec, ctl: RouteController, truth_rk4, ocp: Ocp, sc: Scenario) -> dict:
    ctl.spec = spec.route
    t0 = time.perf_counter()
    tr = simulate_rig(spec.rig, ctl, truth_rk4, ctl.T, until=lambda k: ctl.done())
    row = judge(spec, ctl, tr, ocp)
    row["wall_s"] = time.perf_counter() - t0
    row.update({f"dwell{i + 1}_s": d for i, d in enumerate(spec.route.dwells)})
    row.update(drawn_row(spec.rig, sc))
    return row


# -- the workers -------------------------------------------------------------------
_W: dict = {}


def check_lmpc_bounds(cfg: Config, ocp: Ocp | None = None) -> None:
    """With [nmpc] swing_up = "lmpc" the NMPC's torque and rate bounds must be the linear
    MPC's (a leg is judged against one set); a ConfigError naming both."""
    if cfg.nmpc.swing_up != "lmpc":
        return
    o, m = ocp or ocp_from_config(cfg), cfg.mpc
    if (o.u_min, o.u_max, o.du_min, o.du_max) != (m.u_min, m.u_max, m.du_min, m.du_max):
        raise ConfigError(f'nmpc.swing_up = "lmpc": the NMPC\'s torque and rate bounds '
                          f"({o.u_min}, {o.u_max}, {o.du_min}, {o.du_max}) must be the "
                          f"linear MPC's ({m.u_min}, {m.u_max}, {m.du_min}, {m.du_max}): a leg "
                          "is judged against one set")


def make_route_controller(cfg: Config, nmpc_lib, est_lib, controller: str = "c",
                          generated=None) -> tuple:
    """(RouteController, ocp) for cfg's [nmpc] on the estimator of est_lib (the library
    `pendubot build` made of `generated`); nmpc_lib: the C NMPC built for that ocp
    (nmpc_cbinding.build_for), or None for the Python RTI. With [nmpc] swing_up = "lmpc"
    the leg from down-down to the task's equilibrium is the linear MPC's (that library)."""
    from .route import CRti, PythonRti
    ocp = ocp_from_config(cfg)
    check_estimator(cfg)   # the estimator the route flies on
    check_lmpc_bounds(cfg, ocp)
    ref = equilibrium_reference(cfg.task.equilibrium)
    rti = CRti(ocp, ref, lib=nmpc_lib) if controller == "c" else PythonRti(ocp, ref)
    # the route's estimator (both controllers fly on its estimate): with [nmpc.estimator] the
    # NMPC's own, of the generated folder's nmpc_estimator/, else est_lib's
    from pendubot.command_common import nmpc_estimator_lib
    if est_lib is not None and cfg.nmpc.estimator.v and generated is None:
        raise ConfigError("nmpc.estimator: the NMPC's own estimator needs the generated "
                          "folder (its nmpc_estimator/)")
    est = CEstimator(nmpc_estimator_lib(cfg, est_lib, generated)) if est_lib is not None else None
    legs = ("down-down", "mid")   # replaced by each run's route
    bounds = (ocp.u_min, ocp.u_max, ocp.du_min, ocp.du_max)
    lmpc = lmpc_leg = None
    if cfg.nmpc.swing_up == "lmpc":
        from pendubot.cside.cbinding import CController
        if est_lib is None or generated is None:
            raise ConfigError('nmpc.swing_up = "lmpc" needs the linear MPC\'s built library '
                              "and its generated folder")
        lmpc, lmpc_leg = CController(est_lib, generated=generated), ("down-down", cfg.task.equilibrium)
    return RouteController(rti, RouteSpec(legs), cfg.mpc.T, ocp.dt, est, bounds,
                           lmpc=lmpc, lmpc_leg=lmpc_leg, hold=cfg.nmpc.hold_weights,
                           spin=(cfg.nmpc.spin_rate, cfg.nmpc.spin_kd),
                           guess_rate=cfg.nmpc.guess_rate), ocp


#: the supervisors a route campaign flies: the Python one (nmpc/route_controller.py) on the C
#: NMPC, estimator and linear MPC, or all of it in C (runtime_c/pdb_route.c)
SUPERVISORS = ("python", "c")


def choose_supervisor(cfg: Config, supervisor: str | None) -> str:
    """--supervisor: "c" where the folder has the route supervisor's C
    (route_export.unsupported says why not), "python" otherwise; None: that choice."""
    from pendubot_codegen.route_export import unsupported
    why = unsupported(cfg)
    if supervisor is None:
        return "python" if why else "c"
    if supervisor not in SUPERVISORS:
        raise ConfigError(f"--supervisor = {supervisor!r}: {' or '.join(SUPERVISORS)}")
    if supervisor == "c" and why:
        raise ConfigError(f"--supervisor c: {why}")
    return supervisor


def route_library(est_lib) -> Path:
    """libpdb_route.so beside the folder's built libpdb.so."""
    return Path(est_lib).with_name("libpdb_route.so")


def _worker_init(sc, cfg, nmpc_path, est_lib, controller, generated, supervisor="python"):
    from pendubot_codegen.model import truth_functions
    from pendubot.cside.nmpc_cbinding import CNmpcLib
    from pendubot_codegen.nmpc_export import rows_per_stage
    ocp = ocp_from_config(cfg)
    if supervisor == "c":
        from pendubot.cside.route_cbinding import CRoute
        _W["ctl"], _W["ocp"] = CRoute(route_library(est_lib), cfg.mpc.T), ocp
    else:
        lib = (CNmpcLib(nmpc_path, ocp.N, max(max(rows_per_stage(ocp)), 1))
               if controller == "c" else None)
        _W["ctl"], _W["ocp"] = make_route_controller(cfg, lib, est_lib, controller, generated)
    _W["rk4"] = truth_functions(cfg.simulation.substeps)[1]
    _W["sc"], _W["cfg"] = sc, cfg


def _worker_run(index):
    sc, cfg = _W["sc"], _W["cfg"]
    try:
        return run_one(draw_route_run(sc, cfg, index), _W["ctl"], _W["rk4"], _W["ocp"], sc)
    except Exception as exc:   # one run's failure is a row, not the campaign's end
        return {"index": index, "class": "error", "success": False, "failed_leg": "",
                "legs_reached": 0, "duration_s": 0.0, "max_abs_u": 0.0, "max_abs_du": 0.0,
                "error": f"{type(exc).__name__}: {exc}"}


def build_nmpc(cfg: Config, out: Path) -> Path:
    """The C NMPC of cfg's [nmpc] generated and built into out; the library's path."""
    from pendubot.cside.nmpc_cbinding import build_for
    ocp = ocp_from_config(cfg)
    _, path = build_for(ocp, equilibrium_reference(cfg.task.equilibrium), out)
    return path


def run_route_campaign(sc: Scenario, cfg: Config, nmpc_path, est_lib, workers=None, runs=None,
                       progress: bool = True, controller: str = "c", generated=None,
                       supervisor: str = "python") -> list[dict]:
    """Every run of sc (or its first `runs`) on `workers` processes (default: the cores);
    supervisor: "python" or "c" (SUPERVISORS)."""
    n = runs if runs is not None else sc.campaign.runs
    workers = max(1, min(workers or os.cpu_count() or 1, n))
    init = (sc, cfg, str(nmpc_path) if nmpc_path else None, str(est_lib) if est_lib else None,
            controller, str(generated) if generated else None, supervisor)
    # everything a worker builds, built once here first: an error in a pool's initializer
    # would restart the worker forever instead of reaching the user
    _worker_init(*init)
    rows, t0 = [], time.perf_counter()
    ctx = mp.get_context("fork")
    with ctx.Pool(workers, _worker_init, init) as pool:
        for row in pool.imap_unordered(_worker_run, range(n), chunksize=1):
            rows.append(row)
            if progress and (len(rows) % 10 == 0 or len(rows) == n):
                el = time.perf_counter() - t0
                print(f"\r  {sc.name}: {len(rows)}/{n} routes, {sum(r['success'] for r in rows)} "
                      f"complete, {el:.0f} s, ~{el / len(rows) * (n - len(rows)):.0f} s left",
                      end="", file=sys.stderr, flush=True)
    if progress:
        print(file=sys.stderr)
    return sorted(rows, key=lambda r: r["index"])


def summarize(sc: Scenario, rows: list[dict]) -> dict:
    """The campaign's figures: the completion rate (with its 95 % Wilson interval), the
    classes, per leg the reach rate and reach times (median, 95th percentile)."""
    n = len(rows)
    k = sum(r["success"] for r in rows)
    legs = parse_route(sc.route.legs)
    out = {"scenario": sc.name, "source": sc.source, "route": list(legs), "runs": n,
           "complete": k, "success_rate": k / n if n else math.nan,
           "wilson95": list(_wilson(k, n)),
           "classes": {c: sum(r["class"] == c for r in rows) for c in CLASSES},
           "max_abs_u": max((r["max_abs_u"] for r in rows), default=0.0),
           "max_abs_du": max((r["max_abs_du"] for r in rows), default=0.0),
           "route_time_median_s": _pct([r["duration_s"] for r in rows if r["success"]], 50),
           "errors": sorted({r["error"] for r in rows if r["class"] == "error"})[:5],
           "legs": []}
    for i, name in enumerate(legs[1:]):
        t = [r.get(f"leg{i + 1}_reach_s") for r in rows]
        t = [v for v in t if v is not None]
        out["legs"].append({"target": name, "reached": len(t), "reach_median_s": _pct(t, 50),
                            "reach_p95_s": _pct(t, 95)})
    return out


def _pct(v, q):
    return float(np.percentile(v, q)) if len(v) else None


def _wilson(k: int, n: int, z: float = 1.96) -> tuple:
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def table_lines(s: dict) -> list[str]:
    """A markdown table row per scenario (header first)."""
    legs = " / ".join("-" if l["reach_median_s"] is None else f"{l['reach_median_s']:.2f}"
                      for l in s["legs"])
    lo, hi = s["wilson95"]
    fails = ", ".join(f"{c} {v}" for c, v in s["classes"].items() if c != "complete" and v)
    return ["| scenario | runs | routes complete | 95 % interval | median reach per leg (s) | "
            "max \\|u\\| | failures |",
            "|---|---|---|---|---|---|---|",
            f"| `{s['source']}` | {s['runs']} | **{100 * s['success_rate']:.1f} %** | "
            f"{100 * lo:.1f}-{100 * hi:.1f} % | {legs} | {s['max_abs_u']:.3f} | {fails or 'none'} |"]

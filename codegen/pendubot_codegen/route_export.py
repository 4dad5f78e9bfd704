"""pdb_route_data.h/.c: the constants of the route supervisor's C (runtime_c/pdb_route.c,
the port of python/pendubot/nmpc/route_controller.py), generated beside the NMPC's files for
controller.kind = "nmpc".

What the Python supervisor computes as it goes, written once here: the four equilibria of
Fig. 2 (task.EQUILIBRIA, in that order: a route names its legs by their indices), the DARE's
terminal weight of each for the transfer's stage weights (the OCP's Q, R) and for the hold's
([nmpc] hold_Q, hold_R), at the equilibrium as task.py gives it (route.CRti computes its P
there too, whatever turn a leg's reference is at), the NMPC's bounds, its interval in samples,
and the supervisor's constants (route_controller.py, route.py).
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from .config import ConfigError, nmpc_estimator_config
from .nmpc_export import _num, data_files
from .estimator import ekf_covariances
from .export import EST_KIND_CODES
from .task import EQUILIBRIA

FILES = ("pdb_route_data.h", "pdb_route_data.c")


def _macro(v, kind=float) -> str:
    """A macro's value, parenthesized when negative (as an operand it stays one)."""
    t = str(int(v)) if kind is int else _num(v)
    return f"({t})" if t.startswith("-") else t


def _arr(name: str, values, shape: str) -> tuple[str, str]:
    a = np.asarray(values, float)
    if a.ndim == 1:
        body = ", ".join(_num(v) for v in a)
    else:   # one brace per row (-Wmissing-braces)
        body = ",\n    ".join("{ " + ", ".join(_num(v) for v in row.ravel()) + " }" for row in a)
    return f"extern const double {name}{shape};", f"const double {name}{shape} = {{\n    {body} }};"


#: [estimator] keys the NMPC's own estimator ([nmpc.estimator]) may set to other values than the
#: linear MPC's for the C: its noises, delay and gate are data (pdb_route_data's PDB_ROUTE_EST_*,
#: runtime_c/pdb_route_est.c); the others change the generated model or the code's structure
EST_DATA_KEYS = ("delay", "process_noise", "angle_noise", "disturbance_noise",
                 "disturbance_initial", "gate", "gate_rate", "gate_margin", "gate_max_missing",
                 "angle_range")


def _structural(cfg) -> str:
    """Why cfg has no C supervisor at all, route's or regulator's ("" when it has one)."""
    if cfg.controller.kind != "nmpc":
        return f'controller.kind = {cfg.controller.kind!r}: the route supervisor needs "nmpc"'
    from pendubot.nmpc.route_controller import check_estimator
    try:   # the Python supervisor's own refusal, so that neither flies what the other would not
        check_estimator(cfg)
    except ConfigError as exc:
        return str(exc)
    own = nmpc_estimator_config(cfg)
    if own is not None:
        if own.estimator.kind != "ekf" or cfg.estimator.kind != "ekf":
            return ("nmpc.estimator: the route supervisor's C runs an estimator of its own as a "
                    "second \"ekf\" beside the linear MPC's (here "
                    f"{cfg.estimator.kind!r} and {own.estimator.kind!r}): flown by the Python "
                    "supervisor only")
        n = (cfg.estimator.disturbance_noise > 0, own.estimator.disturbance_noise > 0)
        if n[0] != n[1]:
            return ("nmpc.estimator.disturbance_noise: one estimator with the disturbance state and "
                    "the other without it (a model of another size); the route supervisor's C "
                    "needs both alike: flown by the Python supervisor only")
        for key in cfg.nmpc.estimator.as_dict():
            if key not in EST_DATA_KEYS and getattr(own.estimator, key) != getattr(cfg.estimator, key):
                return (f"nmpc.estimator.{key}: the route supervisor's C runs the NMPC's estimator "
                        "on the linear MPC's generated model, so only its data may differ ("
                        f"{', '.join(EST_DATA_KEYS)}): flown by the Python supervisor only")
    return ""


def unsupported(cfg) -> str:
    """Why cfg's routes have no C supervisor ("" when they have one)."""
    why = _structural(cfg)
    if why:
        return why
    from pendubot.nmpc.route_campaign import check_lmpc_bounds
    try:   # the Python route campaigns' own refusal
        check_lmpc_bounds(cfg)
    except ConfigError as exc:
        return str(exc)
    return ""


def regulator_unsupported(cfg) -> str:
    """Why cfg's regulator (DFKI's interface, nmpc/route_controller.regulator) has no C
    supervisor ("" when it has one)."""
    return _structural(cfg)


def generated_for(cfg) -> bool:
    """pdb_route_data is written for cfg (it has a C supervisor of either kind)."""
    return not _structural(cfg)


def route_constants(cfg) -> dict:
    """The supervisor's data for cfg (controller.kind = "nmpc"): names to values."""
    from pendubot.nmpc.dynamics import stage_functions, terminal_weight
    from pendubot.nmpc.problem import equilibrium_reference, ocp_from_config
    from pendubot.nmpc.route import RECENTRE, RESTART_AFTER
    from pendubot.nmpc.route_controller import (D_MAX, D_TAU, DISTURBANCE, MARGIN, decimation)
    why = _structural(cfg)
    if why:
        raise ConfigError(why)
    ocp = ocp_from_config(cfg)
    fns = stage_functions(ocp)
    names = tuple(EQUILIBRIA)
    hold = cfg.nmpc.hold_weights
    Qh, Rh = (np.asarray(hold[0], float), float(hold[1])) if hold is not None else (ocp.Q, ocp.R)
    P_t = [terminal_weight(ocp, fns, equilibrium_reference(n)) for n in names]
    oh = dataclasses.replace(ocp, Q=Qh, R=Rh)
    P_h = P_t if hold is None else [terminal_weight(oh, fns, equilibrium_reference(n)) for n in names]
    lost = cfg.nmpc.lost_weights
    Ql, Rl = (np.asarray(lost[0], float), float(lost[1])) if lost is not None else (ocp.Q, ocp.R)
    ol = dataclasses.replace(ocp, Q=Ql, R=Rl)
    P_l = P_t if lost is None else [terminal_weight(ol, fns, equilibrium_reference(n)) for n in names]
    T = cfg.mpc.T
    lmpc = cfg.nmpc.swing_up == "lmpc"
    own = nmpc_estimator_config(cfg)
    e = (own or cfg).estimator
    Qe, P0e = ekf_covariances(own or cfg)
    return {
        "P_lost": P_l, "lost": int(lost is not None), "Q_lost": Ql, "R_lost": Rl,
        "est": {"own": int(own is not None), "kind": EST_KIND_CODES[e.kind], "delay": e.delay,
                "gate": int(e.gate), "gate_max_missing": e.gate_max_missing,
                "gate_margin": e.gate_margin, "angle_range": e.angle_range,
                "Q": np.ravel(Qe), "R": np.square(e.angle_noise.v), "P0": np.diag(P0e),
                "gate_rate": np.asarray(e.gate_rate.v, float), "n": int(np.shape(Qe)[0])},
        "names": names, "T": T, "every": decimation(ocp.dt, T),
        "eq_x": [np.asarray(EQUILIBRIA[n], float) for n in names],
        "eq_u": [equilibrium_reference(n).u for n in names],
        "P_transfer": P_t, "P_hold": P_h, "hold": int(hold is not None),
        "Q_transfer": np.asarray(ocp.Q, float), "R_transfer": float(ocp.R),
        "Q_hold": Qh, "R_hold": Rh,
        "bounds": (ocp.u_min, ocp.u_max, ocp.du_min, ocp.du_max),
        "margin": MARGIN, "restart_after": RESTART_AFTER, "recentre": RECENTRE,
        "disturbance": DISTURBANCE, "d_a": math.exp(-T / D_TAU) if D_TAU > 0 else 0.0,
        "d_max": D_MAX, "spin_rate": cfg.nmpc.spin_rate, "spin_kd": cfg.nmpc.spin_kd,
        "guess_rate": cfg.nmpc.guess_rate,
        "lmpc_start": names.index("down-down") if lmpc else -1,
        "lmpc_target": names.index(cfg.task.equilibrium) if lmpc else -1,
    }


def render(c: dict) -> tuple[str, str]:
    """(pdb_route_data.h, pdb_route_data.c) as text."""
    n = len(c["names"])
    lo, hi, dlo, dhi = c["bounds"]
    defs = [
        ("PDB_ROUTE_N_EQ", str(n), "equilibria: " + ", ".join(f"{i} {m}" for i, m in enumerate(c["names"]))),
        ("PDB_ROUTE_T", _num(c["T"]), "s, the estimator's (the linear MPC's) sample"),
        ("PDB_ROUTE_EVERY", str(c["every"]), "samples per NMPC interval ([nmpc] dt / T)"),
        ("PDB_ROUTE_U_MIN", _macro(lo), "N m, the NMPC's torque and rate bounds"),
        ("PDB_ROUTE_U_MAX", _macro(hi), ""),
        ("PDB_ROUTE_DU_MIN", _macro(dlo), "N m per NMPC interval"),
        ("PDB_ROUTE_DU_MAX", _macro(dhi), ""),
        ("PDB_ROUTE_HOLD", str(c["hold"]), "[nmpc] hold_Q, hold_R given: switched to once reached"),
        ("PDB_ROUTE_R_TRANSFER", _num(c["R_transfer"]), "the OCP's R"),
        ("PDB_ROUTE_R_HOLD", _num(c["R_hold"]), "hold_R (the OCP's without hold weights)"),
        ("PDB_ROUTE_MARGIN", _num(c["margin"]), "of the tolerances the estimate must meet"),
        ("PDB_ROUTE_RESTART_AFTER", str(c["restart_after"]), "failed NMPC samples in a row: cold start"),
        ("PDB_ROUTE_RECENTRE", _num(c["recentre"]), "turns off the reference before it follows"),
        ("PDB_ROUTE_DISTURBANCE", _num(c["disturbance"]), "rad: the disturbance fed back within this"),
        ("PDB_ROUTE_D_A", _num(c["d_a"]), "its low-pass per sample"),
        ("PDB_ROUTE_D_MAX", _num(c["d_max"]), "N m, its most"),
        ("PDB_ROUTE_SPIN_RATE", _num(c["spin_rate"]), "rad/s ([nmpc] spin_rate; 0: no brake)"),
        ("PDB_ROUTE_SPIN_KD", _num(c["spin_kd"]), "N m s/rad"),
        ("PDB_ROUTE_GUESS_RATE", _num(c["guess_rate"]), "rad/s ([nmpc] guess_rate; 0: no check)"),
        ("PDB_ROUTE_LMPC_START", _macro(c["lmpc_start"], int), "the linear MPC's leg: from (-1: none) ..."),
        ("PDB_ROUTE_LMPC_TARGET", _macro(c["lmpc_target"], int), "... to the task's equilibrium"),
        ("PDB_ROUTE_LOST", str(c["lost"]), "[nmpc] lost_Q, lost_R given (the regulator's, after a flight)"),
        ("PDB_ROUTE_R_LOST", _num(c["R_lost"]), "lost_R (the OCP's without lost weights)"),
        ("PDB_ROUTE_EST_OWN", str(c["est"]["own"]), "[nmpc.estimator]: the NMPC's own (pdb_route_est.c)"),
        ("PDB_ROUTE_EST_KIND", str(c["est"]["kind"]), "its kind (2: ekf; pdb_estimator.h's codes)"),
        ("PDB_ROUTE_EST_DELAY", str(c["est"]["delay"]),
         "the route's estimator's data ([nmpc.estimator], else [estimator])"),
        ("PDB_ROUTE_EST_N", str(c["est"]["n"]), "its state: 4, or 5 with the disturbance"),
        ("PDB_ROUTE_EST_GATE", str(c["est"]["gate"]), ""),
        ("PDB_ROUTE_EST_GATE_MAX_MISSING", str(c["est"]["gate_max_missing"]), ""),
        ("PDB_ROUTE_EST_GATE_MARGIN", _macro(c["est"]["gate_margin"]), ""),
        ("PDB_ROUTE_EST_ANGLE_RANGE", _macro(c["est"]["angle_range"]), ""),
    ]
    ne = c["est"]["n"]
    arrays = [
        _arr("PDB_ROUTE_EQ_X", c["eq_x"], f"[{n}][4]"),
        _arr("PDB_ROUTE_EQ_U", c["eq_u"], f"[{n}]"),
        _arr("PDB_ROUTE_P_TRANSFER", np.reshape(c["P_transfer"], (n, 16)), f"[{n}][16]"),
        _arr("PDB_ROUTE_P_HOLD", np.reshape(c["P_hold"], (n, 16)), f"[{n}][16]"),
        _arr("PDB_ROUTE_Q_TRANSFER", np.ravel(c["Q_transfer"]), "[16]"),
        _arr("PDB_ROUTE_Q_HOLD", np.ravel(c["Q_hold"]), "[16]"),
        _arr("PDB_ROUTE_P_LOST", np.reshape(c["P_lost"], (n, 16)), f"[{n}][16]"),
        _arr("PDB_ROUTE_Q_LOST", np.ravel(c["Q_lost"]), "[16]"),
        _arr("PDB_ROUTE_EST_Q", c["est"]["Q"], f"[{ne * ne}]"),
        _arr("PDB_ROUTE_EST_R", c["est"]["R"], "[2]"),
        _arr("PDB_ROUTE_EST_P0", c["est"]["P0"], f"[{ne}]"),
        _arr("PDB_ROUTE_EST_GATE_RATE", c["est"]["gate_rate"], "[2]"),
    ]
    names = ", ".join(f'"{m}"' for m in c["names"])
    arrays.append((f"extern const char *const PDB_ROUTE_EQ_NAME[{n}];",
                   f"const char *const PDB_ROUTE_EQ_NAME[{n}] = {{ {names} }};"))
    return data_files("pdb_route_data", "pendubot_codegen.route_export",
                      ["/* The route supervisor's constants (runtime_c/pdb_route.c). P_*: the DARE's",
                       " * terminal weight of each equilibrium for the transfer's, the hold's and the",
                       " * lost stage weights, 4 x 4 row-major. EST_*: the route's estimator's data. */"],
                      defs, arrays)


def export_route(cfg, out: Path) -> list[str]:
    """Write pdb_route_data.h/.c for cfg into out; the files' names."""
    h, c = render(route_constants(cfg))
    out = Path(out)
    (out / FILES[0]).write_text(h)
    (out / FILES[1]).write_text(c)
    return list(FILES)

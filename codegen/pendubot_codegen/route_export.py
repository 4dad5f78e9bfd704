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

from .config import ConfigError
from .nmpc_export import _num, data_files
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


def unsupported(cfg) -> str:
    """Why cfg's routes have no C supervisor ("" when they have one)."""
    if cfg.controller.kind != "nmpc":
        return f'controller.kind = {cfg.controller.kind!r}: the route supervisor needs "nmpc"'
    if cfg.nmpc.estimator.v:
        return ("nmpc.estimator: the route supervisor's C (runtime_c/pdb_route.c) runs on the "
                "linear MPC's [estimator] (the folder's pdb_estimator.c); an NMPC with an "
                "estimator of its own is flown by the Python supervisor only")
    # the Python supervisor's own refusals, so that neither flies what the other would not
    from pendubot.nmpc.route_campaign import check_lmpc_bounds
    from pendubot.nmpc.route_controller import check_estimator
    for check in (check_estimator, check_lmpc_bounds):
        try:
            check(cfg)
        except ConfigError as exc:
            return str(exc)
    return ""


def regulator_unsupported(cfg) -> str:
    """Why cfg's regulator (DFKI's interface, nmpc/route_controller.regulator) has no C
    supervisor ("" when it has one): the routes' reasons, and the linear MPC flying each start
    until its first brake, which the C does not fly."""
    if cfg.controller.kind != "nmpc" or cfg.nmpc.swing_up != "lmpc":
        return unsupported(cfg)
    return ('nmpc.swing_up = "lmpc": the regulator\'s linear MPC flies each start until its '
            "first brake (lmpc_until = \"brake\", [nmpc] lost_Q), which the route supervisor's "
            "C (runtime_c/pdb_route.c) does not: flown by the Python supervisor only")


def route_constants(cfg) -> dict:
    """The supervisor's data for cfg (controller.kind = "nmpc"): names to values."""
    from pendubot.nmpc.dynamics import stage_functions, terminal_weight
    from pendubot.nmpc.problem import equilibrium_reference, ocp_from_config
    from pendubot.nmpc.route import RECENTRE, RESTART_AFTER
    from pendubot.nmpc.route_controller import (D_MAX, D_TAU, DISTURBANCE, MARGIN, decimation)
    why = unsupported(cfg)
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
    T = cfg.mpc.T
    lmpc = cfg.nmpc.swing_up == "lmpc"
    return {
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
    ]
    arrays = [
        _arr("PDB_ROUTE_EQ_X", c["eq_x"], f"[{n}][4]"),
        _arr("PDB_ROUTE_EQ_U", c["eq_u"], f"[{n}]"),
        _arr("PDB_ROUTE_P_TRANSFER", np.reshape(c["P_transfer"], (n, 16)), f"[{n}][16]"),
        _arr("PDB_ROUTE_P_HOLD", np.reshape(c["P_hold"], (n, 16)), f"[{n}][16]"),
        _arr("PDB_ROUTE_Q_TRANSFER", np.ravel(c["Q_transfer"]), "[16]"),
        _arr("PDB_ROUTE_Q_HOLD", np.ravel(c["Q_hold"]), "[16]"),
    ]
    names = ", ".join(f'"{m}"' for m in c["names"])
    arrays.append((f"extern const char *const PDB_ROUTE_EQ_NAME[{n}];",
                   f"const char *const PDB_ROUTE_EQ_NAME[{n}] = {{ {names} }};"))
    return data_files("pdb_route_data", "pendubot_codegen.route_export",
                      ["/* The route supervisor's constants (runtime_c/pdb_route.c). P_*: the DARE's terminal",
                       " * weight of each equilibrium for the transfer's and the hold's stage weights, 4 x 4",
                       " * row-major. */"], defs, arrays)


def export_route(cfg, out: Path) -> list[str]:
    """Write pdb_route_data.h/.c for cfg into out; the files' names."""
    h, c = render(route_constants(cfg))
    out = Path(out)
    (out / FILES[0]).write_text(h)
    (out / FILES[1]).write_text(c)
    return list(FILES)

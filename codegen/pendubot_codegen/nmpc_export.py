"""The C side of the NMPC (issue 20, docs/nmpc_c.md): an `Ocp` (python/pendubot/nmpc) and its
reference -> generated files for runtime_c/pdb_nmpc.c.

    pdb_nmpc_model.c/.h   CasADi CodeGenerator: pdb_nmpc_F_jac(x, u) -> (x+, [dF/dx dF/du]
                          row-major 4 x 5), the RK4 shooting map of the configured substeps and
                          its Jacobian by AD (no malloc: the work sizes are rendered below)
    pdb_nmpc_data.h/.c    the OCP's constants: N, dt, Q, R, the terminal P, the bounds, the
                          QP's tolerances, the rows per stage, the CasADi work sizes

Deterministic: the same (Ocp, reference) gives the same bytes (repr floats, no time stamps).
"""
from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np

from pendubot_codegen.model import dynamics_expr, rk4_expr

NX, NZ = 4, 5
#: the IPM's residual tolerance (riccati_ipm.solve's res_tol default)
RES_TOL = 1e-9


def _stage_jacobian(fx, w) -> ca.SX:
    """[f_x f_u] of the continuous model fx(w): CasADi's AD, except that a row of the form
    n / den (model.dynamics_expr's accelerations: both over the same den) is differentiated
    as (dn - (n / den) dden) / den with one reciprocal of den for all its entries: AD spends
    a division per partial derivative (44 of the 56 divisions of the map at 1 RK4 step).
    The reciprocal enters as 0.5 * (x * (2 / den)), exactly x * fl(1 / den): CasADi would
    simplify x * (1 / den) back into x / den."""
    rows, dens = [], []
    for i in range(fx.numel()):
        e = fx[i]
        if e.is_op(ca.OP_DIV):
            n, den = e.dep(0), e.dep(1)
            hit = [r for d, r in dens if ca.is_equal(d, den, 2)]
            if not hit:
                hit = [2.0 / den]
                dens.append((den, hit[0]))
            rows.append(0.5 * ((ca.jacobian(n, w) - e * ca.jacobian(den, w)) * hit[0]))
        else:
            rows.append(ca.jacobian(e, w))
    return ca.vertcat(*rows)


def f_jac_function(ocp) -> ca.Function:
    """(x, u) -> (F(x, u), J = [dF/dx dF/du] row-major, 4 x 5): `substeps` RK4 steps over dt on
    the project's model (F: the same expressions as nmpc.dynamics, model.rk4_expr's
    arithmetic), J by the variational equations of the RK4 stages: each stage's Jacobian
    [f_x f_u] at its point (`_stage_jacobian`), the sensitivities S = dy/d(x, u) carried
    through the stages (S' as a CasADi column-major 5 x 4 is J row by row). At 1 step: 1431
    operations and 56 divisions for reverse-mode AD through the whole map, 992 and 56 for
    the variational equations with AD's stage Jacobians, 1013 and 12 with those of
    `_stage_jacobian`."""
    x, u = ca.SX.sym("x", NX), ca.SX.sym("u")
    w = ca.vertcat(x, u)
    fx = dynamics_expr(ocp.plant, x, u)
    fw = ca.Function("fw", [x, u], [fx, _stage_jacobian(fx, w)], {"cse": True})
    e_u = ca.SX(ca.DM.eye(NZ)[NX:, :])

    def stage(y, Sy):
        fy, Jy = fw(y, u)
        return fy, ca.mtimes(Jy[:, :NX], Sy) + ca.mtimes(Jy[:, NX], e_u)

    dt = ocp.dt / ocp.substeps
    xk, S = x, ca.SX(ca.DM.eye(NZ)[:NX, :])
    for _ in range(ocp.substeps):       # model.rk4_expr's steps, with their sensitivities
        k1, S1 = stage(xk, S)
        k2, S2 = stage(xk + dt / 2 * k1, S + dt / 2 * S1)
        k3, S3 = stage(xk + dt / 2 * k2, S + dt / 2 * S2)
        k4, S4 = stage(xk + dt * k3, S + dt * S3)
        xk = xk + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        S = S + dt / 6 * (S1 + 2 * S2 + 2 * S3 + S4)
    return ca.Function("pdb_nmpc_F_jac", [x, u], [xk, ca.densify(S).T], ["x", "u"],
                       ["xnext", "J_rowmajor"], {"cse": True})


def _num(v: float) -> str:
    v = float(v)
    if not np.isfinite(v):
        raise ValueError(f"non-finite constant {v!r}")
    s = repr(v)
    return s if ("e" in s or "." in s) else s + ".0"


def _arr(name: str, values, ctype: str = "double") -> tuple[str, str]:
    vals = np.asarray(values, float).reshape(-1)
    decl = f"extern const {ctype} {name}[{len(vals)}];"
    if ctype == "int":
        body = ", ".join(str(int(v)) for v in vals)
    else:
        body = ", ".join(_num(v) for v in vals)
    return decl, f"const {ctype} {name}[{len(vals)}] = {{{body}}};"


def rows_per_stage(ocp) -> tuple[int, int, int]:
    """(rows at k = 0, at 0 < k < N, at k = N): torque and rate two-sided (4 rows) for k < N,
    one row per finite side of the state box for k >= 1 (qp.two_sided_rows' rows)."""
    nbox = int(np.sum(np.isfinite(ocp.x_min)) + np.sum(np.isfinite(ocp.x_max)))
    return 4, 4 + nbox, nbox


def render_data(ocp, ref, P, fn: ca.Function) -> tuple[str, str]:
    """(pdb_nmpc_data.h, pdb_nmpc_data.c) as text."""
    m0, mk, mN = rows_per_stage(ocp)
    has_box = int(np.any(np.isfinite(ocp.x_min)) or np.any(np.isfinite(ocp.x_max)))
    defs = [
        ("PDB_NMPC_N", str(ocp.N), "shooting intervals (QP stages 0..N)"),
        ("PDB_NMPC_NX", str(NX), "plant state (q1, dq1, q2, dq2)"),
        ("PDB_NMPC_NZ", str(NZ), "QP stage state z = (x, u_prev)"),
        ("PDB_NMPC_NV", "1", "QP stage input v = u - u_prev"),
        ("PDB_NMPC_M", str(max(m0, mk, mN, 1)), "most inequality rows of one stage"),
        ("PDB_NMPC_M0", str(m0), "rows of stage 0"),
        ("PDB_NMPC_MK", str(mk), "rows of stages 1..N-1"),
        ("PDB_NMPC_MN", str(mN), "rows of stage N"),
        ("PDB_NMPC_HAS_BOX", str(has_box), "a state box on x_1..x_N"),
        ("PDB_NMPC_SUBSTEPS", str(ocp.substeps), "RK4 steps per interval (in pdb_nmpc_model.c)"),
        ("PDB_NMPC_DT", _num(ocp.dt), "s, one interval"),
        ("PDB_NMPC_R", _num(ocp.R), "stage weight of (u - u_ref)^2"),
        ("PDB_NMPC_U_MIN", _num(ocp.u_min), "N m"),
        ("PDB_NMPC_U_MAX", _num(ocp.u_max), "N m"),
        ("PDB_NMPC_U_TIGHTEN", _num(getattr(ocp, "u_tighten", 0.0)),
         "N m off both torque bounds at stages 1..N-1, ramped in (pdb_nmpc.c: tighten)"),
        ("PDB_NMPC_DU_MIN", _num(ocp.du_min), "N m per sample"),
        ("PDB_NMPC_DU_MAX", _num(ocp.du_max), "N m per sample"),
        ("PDB_NMPC_QP_TOL", _num(ocp.qp_tol), "IPM: mean complementarity at the end"),
        ("PDB_NMPC_QP_RES_TOL", _num(RES_TOL), "IPM: largest other KKT residual at the end"),
        ("PDB_NMPC_QP_MAX_ITER", str(int(ocp.qp_max_iter)), "IPM iteration cap"),
        ("PDB_NMPC_CASADI_SZ_ARG", str(fn.sz_arg()), "pdb_nmpc_F_jac's work sizes"),
        ("PDB_NMPC_CASADI_SZ_RES", str(fn.sz_res()), ""),
        ("PDB_NMPC_CASADI_SZ_IW", str(max(fn.sz_iw(), 1)), ""),
        ("PDB_NMPC_CASADI_SZ_W", str(max(fn.sz_w(), 1)), ""),
    ]
    if getattr(ocp, "qp_lam_scale", 0.0):   # pdb_riccati.c defaults to 0 (the multipliers at 1)
        defs.append(("PDB_NMPC_QP_LAM_SCALE", _num(ocp.qp_lam_scale),
                     "IPM: cold-start multipliers max(1, this g) / t, g the largest gradient"))
    if getattr(ocp, "sqp_iterations", 1) != 1:   # pdb_nmpc.h defaults to 1 (the RTI)
        defs.append(("PDB_NMPC_SQP_ITERATIONS", str(int(ocp.sqp_iterations)),
                     "QPs a sample: the preparation's full steps at z_0 first"))
    if getattr(ocp, "feedback", "qp") == "tangent":   # pdb_nmpc.h defaults to the QP's
        defs.append(("PDB_NMPC_FEEDBACK", "1", "the tangent feedback: the QP solved in the preparation"))
    x_min_on = np.isfinite(ocp.x_min).astype(int)
    x_max_on = np.isfinite(ocp.x_max).astype(int)
    arrays = [
        _arr("pdb_nmpc_Q", np.asarray(ocp.Q, float)),
        _arr("pdb_nmpc_P", np.asarray(P, float)),
        _arr("pdb_nmpc_x_ref", np.asarray(ref.x, float)),
        _arr("pdb_nmpc_x_min", np.where(x_min_on, ocp.x_min, 0.0)),
        _arr("pdb_nmpc_x_max", np.where(x_max_on, ocp.x_max, 0.0)),
        _arr("pdb_nmpc_x_min_on", x_min_on, "int"),
        _arr("pdb_nmpc_x_max_on", x_max_on, "int"),
    ]
    defs.append(("PDB_NMPC_U_REF", _num(ref.u), "N m, the reference's torque"))
    return data_files("pdb_nmpc_data", "pendubot_codegen.nmpc_export",
                      ["/* The OCP of docs/nmpc.md: Q, P row-major 4 x 4 (P: the terminal weight at the",
                       " * reference x_ref, u_ref below); x_min/x_max with *_on = 0: that side unbounded. */"],
                      defs, arrays)


def data_files(stem: str, module: str, intro: list, defs: list, arrays: list) -> tuple[str, str]:
    """(stem.h, stem.c) as text: the header's intro comment lines, its #defines (name, value,
    comment), the arrays' extern declarations; the source, their definitions."""
    guard = stem.upper() + "_H"
    h = [f"/* {stem}.h: generated by {module}; do not edit. */", f"#ifndef {guard}",
         f"#define {guard}", "", *intro]
    for name, val, comment in defs:
        h.append(f"#define {name} {val}" + (f"   /* {comment} */" if comment else ""))
    h.append("")
    h += [d for d, _ in arrays]
    h += ["", f"#endif /* {guard} */", ""]
    c = [f"/* {stem}.c: generated by {module}; do not edit. */", f'#include "{stem}.h"', ""] \
        + [b for _, b in arrays] + [""]
    return "\n".join(h), "\n".join(c)


def export_nmpc(ocp, ref, out: Path, P=None) -> dict:
    """Write pdb_nmpc_model.c/.h and pdb_nmpc_data.h/.c for (ocp, ref) into `out`; P: the
    terminal weight (default: nmpc.dynamics.terminal_weight at ref)."""
    from pendubot.nmpc.dynamics import stage_functions, terminal_weight
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if P is None:
        P = terminal_weight(ocp, stage_functions(ocp), ref)
    fn = f_jac_function(ocp)
    cg = ca.CodeGenerator("pdb_nmpc_model.c", {
        "with_header": True, "casadi_int": "int", "casadi_real": "double",
        "with_export": False, "verbose": False, "static_aux": True})
    cg.add(fn)
    cg.generate(str(out) + "/")
    h, c = render_data(ocp, ref, P, fn)
    (out / "pdb_nmpc_data.h").write_text(h)
    (out / "pdb_nmpc_data.c").write_text(c)
    return {"N": ocp.N, "files": ["pdb_nmpc_model.c", "pdb_nmpc_model.h", "pdb_nmpc_data.h",
                                  "pdb_nmpc_data.c"], "P": np.asarray(P)}


def export_from_config(cfg, out: Path, ref=None, **overrides) -> dict:
    """From a configuration (controller.kind = "nmpc" or not: its [nmpc] table), tracking
    `ref` (default: the task's equilibrium, u_ref = 0)."""
    from pendubot.nmpc.problem import equilibrium_reference, ocp_from_config
    ocp = ocp_from_config(cfg, **overrides)
    if ref is None:
        ref = equilibrium_reference(cfg.task.equilibrium)
    return export_nmpc(ocp, ref, out)


def export_from_design(design, out: Path, ref=None, **overrides) -> dict:
    """From a `Design` (design.make_design) whose configuration has controller.kind = "nmpc"."""
    cfg = design.config
    if cfg.controller.kind != "nmpc":
        raise ValueError(f"controller.kind = {cfg.controller.kind!r}: the NMPC's C needs \"nmpc\"")
    if cfg.nmpc.qp_solver != "riccati":
        from .config import ConfigError
        raise ConfigError(f"nmpc.qp_solver = {cfg.nmpc.qp_solver!r}: the generated C solves its QP "
                          "by the Riccati interior-point method only (runtime_c/pdb_riccati.c); "
                          '"daqp" is the Python reference\'s condensed fallback, for measuring '
                          'against: generate with qp_solver = "riccati"')
    return export_from_config(cfg, out, ref=ref, **overrides)

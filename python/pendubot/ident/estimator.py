"""Gray-box estimation: multiple-shooting least squares on eqs. (4)-(5) with friction.

The model is model.dynamics_expr (eqs. 4-5, transcribed once for the toolchain) with
the joint friction phi_i = b_i dq_i + c_i tanh(dq_i / width) of the campaign's truth
plant, parametrized by the identifiable set theta1..theta5, b1, b2, c1, c2 and a
constant actuator offset (the applied torque is u + offset; mapping.py). The measured
torque is held over each sample (zero-order hold); the state is integrated by
`substeps` RK4 steps per sample.

Decision variables: the free parameters (scaled: value / scale), each experiment's two
sensor zero offsets o (measured angle = true angle + o) and the states at its shooting
nodes (every `interval` samples). The problem

    min  1/2 sum_k || W (y_k(x_node, p) + o - ym_k) ||^2
    s.t. x_node,j+1 = F(x_node,j, u, p)              (continuity, every interval)
         theta1 theta2 - theta3^2 > 0                 (a positive definite mass matrix)

is solved by IPOPT (casadi.nlpsol) with the Gauss-Newton Hessian. W = diag(1/sigma_1, 1/sigma_2):
with weighting by encoder resolution sigma_i = (2 pi / counts_i) / sqrt(12), the
quantization's standard deviation; otherwise both are that of 8000 counts/rev.

The covariance is the Gauss-Newton one at the solution: with J = dr/dw and C the
continuity constraints' Jacobian, Cov(w) = s^2 [J'J C'; C 0]^-1 (top-left block),
s^2 = ||r||^2 / (n_residuals - (n_w - n_constraints)) the residual variance.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from pendubot_codegen.config import Config, ConfigError
from pendubot_codegen.model import dynamics_expr, rk4_expr

from .data import Experiment
from .mapping import IDENT_PARAMS, identifiable, pseudo_plant

#: Floors of the parameter scales (a parameter's scale is max(|initial guess|, floor)).
SCALE_FLOOR = {"theta1": 1e-6, "theta2": 1e-6, "theta3": 1e-6, "theta4": 1e-6, "theta5": 1e-6,
               "b1": 1e-2, "b2": 1e-3, "c1": 1e-2, "c2": 1e-3, "offset": 1e-2}
#: Estimated unless --free says otherwise.
DEFAULT_FREE = IDENT_PARAMS


@dataclass(frozen=True)
class Options:
    free: tuple = DEFAULT_FREE
    interval: int = 20              # samples per shooting interval
    substeps: int = 8               # RK4 steps per sample (the Coulomb tanh is stiff: 2 bias b1, c1)
    holdout: float = 0.25           # the last share of each experiment, kept out of the fit
    weight_by_resolution: bool = False
    counts: tuple = (8000.0, 8000.0)
    coulomb_width: float = 0.01     # rad/s, as the campaign's truth plant
    coulomb_guess: tuple = (0.0, 0.0)
    max_iter: int = 200
    tol: float = 1e-10
    print_level: int = 0

    def check(self) -> None:
        unknown = [n for n in self.free if n not in IDENT_PARAMS]
        if unknown:
            raise ConfigError(f"--free: unknown parameter {', '.join(unknown)} (the identifiable ones: "
                              f"{', '.join(IDENT_PARAMS)})")
        if not self.free:
            raise ConfigError("--free: no parameter left to estimate")
        if not self.interval >= 1:
            raise ConfigError(f"--interval = {self.interval!r}: must be >= 1")
        if not self.substeps >= 1:
            raise ConfigError(f"--substeps = {self.substeps!r}: must be >= 1")
        if not 0 <= self.holdout < 0.9:
            raise ConfigError(f"--holdout = {self.holdout!r}: must be in [0, 0.9)")
        if not self.coulomb_width > 0:
            raise ConfigError(f"--coulomb-width = {self.coulomb_width!r}: must be > 0")
        if any(not c > 0 for c in self.counts):
            raise ConfigError(f"--counts = {self.counts!r}: must be > 0")


@dataclass
class Result:
    names: tuple                  # the free parameters
    estimate: dict                # every identifiable parameter (free ones estimated)
    initial: dict
    se: dict                      # standard errors of the free ones
    corr: np.ndarray              # correlation of the free ones
    offsets: list                 # per experiment (o1, o2), rad
    offsets_se: list
    sigma: float                  # residual std, in units of W's sigma (1: at the quantization)
    rms: list                     # per experiment: fit RMS of (q1, q2), rad
    warnings: list
    at_bound: list
    solver: dict
    nodes: list                   # per experiment: (node sample indices, node states)
    fit_samples: list             # per experiment: samples in the fit
    options: Options
    info_eig: np.ndarray = field(default_factory=lambda: np.zeros(0))


# --- the model (pure, symbolic) -------------------------------------------------------

def step_function(substeps: int, width: float, g: float) -> ca.Function:
    """(x, u, p, T) -> x after T with u held: eqs. (4)-(5) with viscous and Coulomb
    friction and the torque u + offset, p = IDENT_PARAMS values."""
    n = len(IDENT_PARAMS)
    x, u, p, T = ca.SX.sym("x", 4), ca.SX.sym("u"), ca.SX.sym("p", n), ca.SX.sym("T")
    plant = pseudo_plant([p[i] for i in range(5)], g, p[5], p[6])
    fr = (p[5] * x[1] + p[7] * ca.tanh(x[1] / width), p[6] * x[3] + p[8] * ca.tanh(x[3] / width))
    f = ca.Function("f_ident", [x, u, p], [dynamics_expr(plant, x, u + p[9], fr)])
    xn = rk4_expr(lambda xx, uu: f(xx, uu, p), x, u, T, substeps)
    return ca.Function("step_ident", [x, u, p, T], [xn], ["x", "u", "p", "T"], ["xnext"])


def simulate(step: ca.Function, x0, u, p9, T: float) -> np.ndarray:
    """States at every sample (K x 4) from x0 under the held torques u (K)."""
    K = len(u)
    acc = step.mapaccum("acc", K)
    X = np.asarray(acc(np.asarray(x0, float), np.asarray(u, float).reshape(1, -1),
                       np.asarray(p9, float), T))
    return np.vstack([np.asarray(x0, float).reshape(1, 4), X[:, :-1].T])


def initial_states(exp: Experiment, idx: np.ndarray) -> np.ndarray:
    """Node states from the data: angles as measured, rates by smoothed central differences."""
    T = exp.T
    q = exp.q
    dq = np.gradient(q, T, axis=0)
    w = 5
    ker = np.ones(2 * w + 1) / (2 * w + 1)
    dq = np.column_stack([np.convolve(np.pad(dq[:, i], w, mode="edge"), ker, mode="valid")
                          for i in range(2)])
    return np.column_stack([q[idx, 0], dq[idx, 0], q[idx, 1], dq[idx, 1]])


def split(exp: Experiment, opts: Options) -> tuple[int, int]:
    """(J, fit_end): J shooting intervals over samples 0..J*interval (the fit);
    the held-out part is samples fit_end = J*interval .. K-1."""
    K = len(exp.u)
    K_fit = int(round((1.0 - opts.holdout) * K))
    J = (K_fit - 1) // opts.interval
    if J < 1:
        raise ConfigError(f"{exp.name}: {K_fit} samples to fit: fewer than one shooting interval "
                          f"of {opts.interval}")
    return J, J * opts.interval


# --- the estimation -------------------------------------------------------------------

def estimate(exps: list[Experiment], cfg: Config, opts: Options = Options()) -> Result:
    """Identify the free parameters of IDENT_PARAMS from the experiments (see module doc)."""
    opts.check()
    g = cfg.plant.g
    init = identifiable(cfg.plant, opts.coulomb_guess)
    scale = {n: max(abs(init[n]), SCALE_FLOOR[n]) for n in IDENT_PARAMS}
    free = tuple(n for n in IDENT_PARAMS if n in opts.free)
    nf = len(free)
    T = exps[0].T
    step = step_function(opts.substeps, opts.coulomb_width, g)
    res_q = 2 * math.pi / np.array(opts.counts if opts.weight_by_resolution else (8000.0, 8000.0))
    sig = res_q / math.sqrt(12.0)

    ps = ca.MX.sym("ps", nf)
    p_full = []
    for n in IDENT_PARAMS:
        p_full.append(ps[free.index(n)] * scale[n] if n in free else ca.DM(init[n]))
    P = ca.vertcat(*p_full)

    M = opts.interval
    xs, uu = ca.MX.sym("x0", 4), ca.MX.sym("u", 1, M)
    pp = ca.MX.sym("p", len(IDENT_PARAMS))
    X = step.mapaccum("acc", M)(xs, uu, pp, T)                     # 4 x M: samples 1..M
    Yint = ca.horzcat(xs[[0, 2]], X[[0, 2], :M - 1])               # 2 x M: samples 0..M-1
    F_int = ca.Function("interval", [xs, uu, pp], [X[:, M - 1], Yint])

    w_blocks, w0, lbw, ubw = [ps], [], [], []
    for n in free:
        w0.append(init[n] / scale[n])
        lbw.append(1e-3 * init[n] / scale[n] if n.startswith("theta")
                   else -math.inf if n == "offset" else 0.0)
        ubw.append(math.inf)
    res_list, gaps = [], []
    layout = []     # per experiment: (offset slice start, node start, J, fit_end)
    nw = nf
    for e in exps:
        J, fit_end = split(e, opts)
        idx = np.arange(J + 1) * M
        o = ca.MX.sym(f"o_{len(layout)}", 2)
        Xn = ca.MX.sym(f"X_{len(layout)}", 4, J + 1)
        w_blocks += [o, ca.vec(Xn)]
        w0 += [0.0, 0.0] + list(initial_states(e, idx).ravel())
        lbw += [-math.inf] * (2 + 4 * (J + 1))
        ubw += [math.inf] * (2 + 4 * (J + 1))
        layout.append((nw, nw + 2, J, fit_end))
        nw += 2 + 4 * (J + 1)
        U = ca.reshape(ca.DM(e.u[:fit_end]), M, J)
        Xend, Y = F_int.map(J, "serial")(Xn[:, :J], ca.reshape(U, 1, M * J), ca.repmat(P, 1, J))
        gaps.append(ca.vec(Xn[:, 1:] - Xend))
        Ym = ca.DM(e.q[:fit_end].T)                               # 2 x fit_end
        Yp = Y + ca.repmat(o, 1, fit_end)
        r = (Yp - Ym) / ca.DM(sig)
        # the last node is measured too
        r_last = (Xn[[0, 2], J] + o - ca.DM(e.q[fit_end])) / ca.DM(sig)
        res_list += [ca.vec(r), r_last]
    w = ca.vertcat(*w_blocks)
    r = ca.vertcat(*res_list)
    geq = ca.vertcat(*gaps)
    th = [P[i] for i in range(5)]
    gpd = (th[0] * th[1] - th[2] ** 2) / (init["theta1"] * init["theta2"])
    nlp = {"x": w, "f": 0.5 * ca.sumsqr(r), "g": ca.vertcat(geq, gpd)}
    ng = geq.shape[0]
    # The Gauss-Newton Hessian lam_f J'J (constraint curvature left out): the exact
    # Hessian of the many RK4 steps costs ten times more, for the same iterates near a
    # small-residual solution.
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", ng + 1)
    Jr_sym = ca.jacobian(r, w)
    hess = ca.Function("hess_gn", [w, ca.MX.sym("p", 0), lam_f, lam_g],
                       [ca.triu(lam_f * ca.mtimes(Jr_sym.T, Jr_sym))])
    solver = ca.nlpsol("s", "ipopt", nlp, {"hess_lag": hess,
        "ipopt.print_level": opts.print_level, "print_time": False, "ipopt.sb": "yes",
        "ipopt.max_iter": opts.max_iter, "ipopt.tol": opts.tol,
        "ipopt.acceptable_tol": 1e-8, "ipopt.mu_strategy": "adaptive"})
    t0 = time.perf_counter()
    sol = solver(x0=np.array(w0), lbx=np.array(lbw), ubx=np.array(ubw),
                 lbg=np.concatenate([np.zeros(ng), [1e-6]]), ubg=np.concatenate([np.zeros(ng), [math.inf]]))
    wall = time.perf_counter() - t0
    st = solver.stats()
    wsol = np.asarray(sol["x"]).ravel()

    # --- Gauss-Newton covariance at the solution
    fr = ca.Function("r", [w], [r, ca.jacobian(r, w), ca.jacobian(geq, w)])
    rv, Jr, Cg = (v for v in fr(wsol))
    rv = np.asarray(rv).ravel()
    Jr, Cg = _to_scipy(Jr), _to_scipy(Cg)
    n_r, n_c = len(rv), Cg.shape[0]
    dof = n_r - (nw - n_c)
    s2 = float(rv @ rv) / max(dof, 1)
    # covariance of the free parameters and offsets: the first rows of the KKT inverse
    sel = list(range(nf)) + [i for (a, _, _, _) in layout for i in (a, a + 1)]
    H = (Jr.T @ Jr).tocsc()
    KKT = sp.bmat([[H, Cg.T], [Cg, None]], format="csc")
    E = np.zeros((nw + n_c, len(sel)))
    E[sel, np.arange(len(sel))] = 1.0
    warnings = []
    try:
        lu = spla.splu(KKT)
        Z = lu.solve(E)
        cov_sel = s2 * Z[sel, :]
        if not np.all(np.isfinite(cov_sel)):
            raise RuntimeError("non-finite")
    except (RuntimeError, ValueError):
        cov_sel = np.full((len(sel), len(sel)), np.inf)
        warnings.append("the information matrix is singular: the data does not determine the "
                        "free parameters together (fix some with --free)")
    cov_sel = 0.5 * (cov_sel + cov_sel.T)
    D = np.array([scale[n] for n in free] + [1.0] * (len(sel) - nf))
    cov = cov_sel * np.outer(D, D)
    est = dict(init)
    for i, n in enumerate(free):
        est[n] = float(wsol[i] * scale[n])
    var = np.diag(cov)[:nf]
    se = {n: float(math.sqrt(v)) if v >= 0 and math.isfinite(v) else math.inf for n, v in zip(free, var)}
    with np.errstate(invalid="ignore", divide="ignore"):
        sd = np.sqrt(np.abs(np.diag(cov)))
        corr = cov[:nf, :nf] / np.outer(sd[:nf], sd[:nf])
    offsets = [(float(wsol[a]), float(wsol[a + 1])) for (a, _, _, _) in layout]
    offsets_se = [(float(sd[nf + 2 * i]), float(sd[nf + 2 * i + 1])) for i in range(len(layout))]
    at_bound = [n for i, n in enumerate(free) if n[0] in "bc" and wsol[i] <= 1e-6]
    info_eig = np.zeros(0)
    if np.all(np.isfinite(cov[:nf, :nf])):
        warnings += excitation_warnings(free, est, scale, cov[:nf, :nf], at_bound)
        rel = [_rel(n, est[n], scale[n]) for n in free]
        info_eig = np.linalg.eigvalsh(cov[:nf, :nf] / np.outer(rel, rel))
    for n in at_bound:
        warnings.append(f"{n} is at its bound 0: its standard error assumes it is free")
    nodes, rms = [], []
    for (a, nstart, J, fit_end), e in zip(layout, exps):
        Xn = wsol[nstart:nstart + 4 * (J + 1)].reshape(J + 1, 4)
        nodes.append((np.arange(J + 1) * M, Xn))
    rr = rv.reshape(-1)
    pos = 0
    for (a, nstart, J, fit_end) in layout:
        block = rr[pos:pos + 2 * fit_end].reshape(fit_end, 2) * sig
        pos += 2 * fit_end + 2
        rms.append([float(np.sqrt(np.mean(block[:, i] ** 2))) for i in range(2)])
    solver_info = {"status": st["return_status"], "success": bool(st["success"]),
                   "iterations": int(st["iter_count"]), "wall_s": wall, "variables": nw,
                   "constraints": n_c, "residuals": n_r, "cost": float(sol["f"])}
    if not st["success"]:
        warnings.append(f"IPOPT did not converge ({st['return_status']}): the estimates are its last iterate")
    return Result(free, est, init, se, corr, offsets, offsets_se, math.sqrt(s2), rms, warnings,
                  at_bound, solver_info, nodes, [l[3] for l in layout], opts, info_eig)


def _rel(name: str, v: float, scale: float) -> float:
    """The magnitude a parameter's uncertainty is judged against: its value, or for the
    offset (often near 0) at least its scale (1e-2 N m)."""
    return max(abs(v), scale if name == "offset" else 1e-3 * scale)


def excitation_warnings(free, est, scale, cov, at_bound, rel_limit: float = 0.2) -> list[str]:
    """Near-singular information, named: a parameter whose relative standard error
    exceeds rel_limit, and a combination (the eigenvector of the relative covariance
    with the largest eigenvalue) the data leaves that uncertain."""
    out = []
    rel = np.array([_rel(n, est[n], scale[n]) for n in free])
    C = cov / np.outer(rel, rel)
    for i, n in enumerate(free):
        if n in at_bound:
            continue
        r = math.sqrt(max(C[i, i], 0.0))
        if r > rel_limit:
            out.append(f"the data hardly excites {n}: relative standard error {100 * r:.0f} %")
    ev, V = np.linalg.eigh(C)
    if ev[-1] > rel_limit**2:
        v = V[:, -1]
        names = [free[i] for i in np.argsort(-np.abs(v)) if abs(v[i]) > 0.3]
        if len(names) > 1:
            out.append("near-singular information: the combination of " + ", ".join(names)
                       + f" is known only to +-{100 * math.sqrt(ev[-1]):.0f} % (relative)")
    return out


def _to_scipy(M) -> sp.csc_matrix:
    M = ca.DM(M)
    rows, cols = M.sparsity().get_triplet()
    return sp.csc_matrix((np.asarray(M.nonzeros()), (rows, cols)), shape=M.shape)


def holdout_simulation(res: Result, exps: list[Experiment], cfg: Config, params: dict | None = None):
    """Per experiment: (t, measured q, simulated q) over the held-out part, simulated from
    the last fitted node with the parameters `params` (default the estimates), plus
    the offsets; None where there is no held-out part."""
    step = step_function(res.options.substeps, res.options.coulomb_width, cfg.plant.g)
    p = params or res.estimate
    p9 = np.array([p.get(n, 0.0) for n in IDENT_PARAMS])
    out = []
    for e, (idx, Xn), fit_end, o in zip(exps, res.nodes, res.fit_samples, res.offsets):
        K = len(e.u)
        if K - fit_end < 2:
            out.append(None)
            continue
        Xs = simulate(step, Xn[-1], e.u[fit_end:], p9, e.T)
        out.append((e.t[fit_end:], e.q[fit_end:], Xs[:, [0, 2]] + np.array(o)))
    return out

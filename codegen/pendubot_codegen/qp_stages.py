"""The balancing QP in stage form, for the structured (Riccati) backend.

The condensed QP of Algorithm 1, min s f'f s.t. l <= Aqp f <= u, has bounds l, u that
already hold the dependence on the measured state x and on u(k-1) (Design.qp_bounds).
What is left of the prediction is the response to f alone, from a zero state:

    z_0 = 0,   z_{k+1} = A z_k + B f_k        k = 0..N-1
    z_k = (xi_k, w_k):  xi_{k+1} = Phi xi_k + B_mpc f_k   (the MPC's prediction model, n states)
                        w_{k+1}  = K xi_k + f_k           (the f-part of u(k+i), for the rate rows)

so A = [[Phi, 0], [K, 0]], B = [B_mpc; 1] (nz = n + 1). Each condensed row i is one stage's
    g_i' z_{k_i} + d_i f_{k_i}   in [l_i, u_i]:
    amplitude i (i < N)   stage i, g = [K, 0],  d = 1    (u(k+i) = K x(k+i) + f_i)
    rate i (i < N)        stage i, g = [K, -1], d = 1    (u(k+i) - u(k+i-1); at i = 0, z_0 = 0
                                                          and u(k-1) is in the bounds)
    rate N (junction)     stage N, g = [K, -1], d = 0    (u(k+N) = K x(k+N))
    terminal j            stage N, g = [W_j, 0], d = 0

condense() multiplies this out again; tests/test_qp_riccati.py checks it reproduces Aqp.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .design import Design

# The method's constants, shared by the Python reference (pendubot.reference.qp_riccati)
# and the generated C (PDB_RIC_*, runtime_c/pdb_qp_riccati.c)
TAU = 0.995
MU_TOL = 1e-12          # relative: mean complementarity / mu_0 at which the IPM alone stops
POLISH_MU = 1e-6        # relative mu at which the first polish is tried
POLISH_ITERS = 8        # multiplier updates of one polish
# What a polish that fails costs against max_iter, in interior-point iterations: a
# factorization and up to POLISH_ITERS multiplier steps, about three iterations' work (PIL:
# docs/qp_riccati.md). Counted, so that a solve's work is bounded by max_iter + POLISH_COST
# iterations whatever the number of polishes (the last, successful or not, may start at the cap)
POLISH_COST = 3
RHO = 1e6               # the polish's weight on the active rows (relative to 2 s)
FEAS_TOL = 1e-12        # a polished row's allowed violation (absolute, rows are O(1))
EQ_TOL = 1e-13          # the polish has converged when the active rows hold to this
STAT_TOL = 1e-9         # and the Lagrangian's gradient is this small (relative to max(1, |2 s f|))
DUAL_TOL = 1e-9         # a multiplier's allowed wrong sign (relative to max |y|)
T0 = 0.1               # the cold start's least slack
L0 = 1.0               # and its multipliers
FARKAS_TOL = 1e-9       # |A'y| / max lam at which a negative gap proves infeasibility


@dataclass(frozen=True)
class StageQp:
    A: np.ndarray       # nz x nz
    B: np.ndarray       # nz
    stage: np.ndarray   # n_rows, int: the stage of each condensed row
    G: np.ndarray       # n_rows x nz
    d: np.ndarray       # n_rows: the coefficient of f at that stage (0 at stage N)
    N: int

    @property
    def nz(self) -> int:
        return self.A.shape[0]


def modal_basis(Phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, Lambda): Phi = T Lambda T^-1 with Lambda real block-diagonal (1 x 1 for a real
    eigenvalue, 2 x 2 for a complex pair, from the eigenvector's real and imaginary parts),
    T's columns of unit length, entries of Lambda outside its blocks exactly zero."""
    lam, V = np.linalg.eig(Phi)
    n = Phi.shape[0]
    order = sorted(range(n), key=lambda i: (round(float(-abs(lam[i])), 12), -lam[i].imag))
    cols, blocks, done = [], [], set()
    for i in order:
        if i in done:
            continue
        if abs(lam[i].imag) <= 1e-12 * max(1.0, abs(lam[i])):
            blocks.append(1)
            cols.append(V[:, i].real)
            done.add(i)
        else:
            j = min((j for j in range(n) if j not in done and j != i),
                    key=lambda j: abs(lam[j] - lam[i].conjugate()))
            v = V[:, i] if lam[i].imag > 0 else V[:, j]
            blocks.append(2)
            cols += [v.real, v.imag]
            done |= {i, j}
    T = np.column_stack(cols)
    T = T / np.linalg.norm(T, axis=0)
    L = np.linalg.solve(T, Phi @ T)
    mask = np.zeros((n, n), bool)
    at = 0
    for b in blocks:
        mask[at:at + b, at:at + b] = True
        at += b
    return T, np.where(mask, L, 0.0)


def stage_form(design: Design, modal: bool = False) -> StageQp:
    """The stage form; modal: in the coordinates xi = T xi_m of modal_basis (Phi's
    blocks), the same QP in f with a sparse A."""
    n, N = design.n, design.N
    T = np.eye(n)
    Phi = design.Phi
    if modal:
        T, Phi = modal_basis(design.Phi)
    k = design.K.reshape(n) @ T
    nz = n + 1
    A = np.zeros((nz, nz))
    A[:n, :n] = Phi
    A[n, :n] = k
    B = np.concatenate([np.linalg.solve(T, design.B_mpc.reshape(n)), [1.0]])
    nr = design.Mdu.shape[0]
    nt = design.W.shape[0]
    rows = N + nr + nt
    stage = np.zeros(rows, dtype=int)
    G = np.zeros((rows, nz))
    dd = np.zeros(rows)
    for i in range(N):                       # amplitude
        stage[i] = i
        G[i, :n] = k
        dd[i] = 1.0
    for i in range(nr):                      # rate (and the junction row at N)
        r = N + i
        stage[r] = i
        G[r, :n] = k
        G[r, n] = -1.0
        dd[r] = 1.0 if i < N else 0.0
    for j in range(nt):                      # terminal
        r = N + nr + j
        stage[r] = N
        G[r, :n] = design.W[j] @ T
    return StageQp(A=A, B=B, stage=stage, G=G, d=dd, N=N)


def condense(sq: StageQp) -> np.ndarray:
    """The condensed rows of the stage form: row i = d_i e_{k_i}' + g_i' dz_{k_i}/df."""
    N, nz = sq.N, sq.nz
    # Z[k] = dz_k / df (nz x N)
    Z = [np.zeros((nz, N))]
    for kk in range(N):
        nxt = sq.A @ Z[-1]
        nxt[:, kk] += sq.B
        Z.append(nxt)
    out = np.zeros((len(sq.stage), N))
    for i, kk in enumerate(sq.stage):
        out[i] = sq.G[i] @ Z[kk]
        if kk < N:
            out[i, kk] += sq.d[i]
    return out


def stage_order(sq: StageQp) -> np.ndarray:
    """The condensed rows sorted by stage (stable: within a stage, in condensed order)."""
    return np.argsort(sq.stage, kind="stable")


def riccati_data(design: Design) -> dict:
    """What the generated C of the structured backend needs (export.data_context):
    the stage form's A, B, the rows' G and D in stage order, the condensed index of
    each (PDB_RIC_ROW), each stage's first row (PDB_RIC_START, N + 2 entries) and
    the method's constants."""
    sq = stage_form(design, modal=True)
    order = stage_order(sq)
    start = np.searchsorted(sq.stage[order], np.arange(sq.N + 2), side="left")
    na = int(np.max(np.flatnonzero(np.any(sq.A != 0.0, axis=0)))) + 1
    return {
        "nz": sq.nz, "na": na,
        "A": sq.A, "B": sq.B, "G": sq.G[order], "D": sq.d[order],
        "row": order.astype(int), "start": start.astype(int),
        "scalars": [("RIC_TAU", TAU), ("RIC_MU_TOL", MU_TOL), ("RIC_POLISH_MU", POLISH_MU),
                    ("RIC_RHO", RHO), ("RIC_FEAS_TOL", FEAS_TOL), ("RIC_EQ_TOL", EQ_TOL), ("RIC_STAT_TOL", STAT_TOL),
                    ("RIC_DUAL_TOL", DUAL_TOL), ("RIC_T0", T0), ("RIC_L0", L0),
                    ("RIC_FARKAS_TOL", FARKAS_TOL)],
        "ints": [("RIC_NZ", sq.nz), ("RIC_NA", na), ("RIC_POLISH_ITERS", POLISH_ITERS),
                 ("RIC_POLISH_COST", POLISH_COST)],
    }


def riccati_functions(design: Design, prefix: str = "pdb_") -> list:
    """The per-stage kernels of the recursion for the stages k < N, whose rows are the same
    two (amplitude, rate) at every stage, as CasADi functions of the stage form's constants
    (zeros and ones folded away by SX): generated into pdb_ric.c (riccati backend only).
    P is packed, its upper triangle row by row (nz (nz + 1) / 2 entries).

    ric_factor(Pn, w)             -> (P, K, Re)   Re = 2 s + w.d^2 + B'Pn B, Se = w d G + B'Pn A,
                                                  K = -Se / Re, P = G'wG + A'Pn A + Se'K
    ric_back(pn, K, Re, lin, gr)  -> (p, kff)     kff = -(lin + d.gr + B'pn) / Re,
                                                  p = G'gr + A'pn - K' Re kff
    ric_fwd(z, f)                 -> (zn, r)      zn = A z + B f, r = G z + d f
    ric_adj(cn, y, f)             -> (c, grad)    c = G'y + A'cn, grad = 2 s f + d.y + B'cn
    """
    import casadi as ca
    sq = stage_form(design, modal=True)
    order = stage_order(sq)
    N, nz = sq.N, sq.nz
    st = sq.stage[order]
    Gs, ds = sq.G[order], sq.d[order]
    first = np.flatnonzero(st == 0)
    if len(first) != 2:
        raise ValueError("the structured backend expects two rows a stage below N")
    G0, d0 = Gs[first], ds[first]
    for k in range(1, N):
        rows = np.flatnonzero(st == k)
        if len(rows) != 2 or not (np.array_equal(Gs[rows], G0) and np.array_equal(ds[rows], d0)):
            raise ValueError(f"stage {k}'s rows differ from stage 0's")
    A = ca.DM(sq.A)
    B = ca.DM(sq.B)
    G = ca.DM(G0)
    dv = ca.DM(d0)
    iu = [(i, j) for i in range(nz) for j in range(i, nz)]

    def unpack(v):
        M = ca.SX.zeros(nz, nz)
        for t, (i, j) in enumerate(iu):
            M[i, j] = v[t]
            M[j, i] = v[t]
        return M

    def pack(M):
        return ca.vertcat(*[M[i, j] for (i, j) in iu])

    two_s = 2.0 * design.s
    Pn = ca.SX.sym("Pn", len(iu))
    w = ca.SX.sym("w", 2)
    P = unpack(Pn)
    W = ca.diag(w)
    Re = two_s + ca.dot(w, dv * dv) + ca.mtimes([B.T, P, B])
    Se = ca.mtimes((w * dv).T, G) + ca.mtimes([B.T, P, A])
    K = -Se / Re
    Pk = ca.mtimes([G.T, W, G]) + ca.mtimes([A.T, P, A]) + ca.mtimes(Se.T, K)
    factor = ca.Function(prefix + "ric_factor", [Pn, w], [pack(Pk), K.T, Re],
                         ["Pn", "w"], ["P", "K", "Re"])
    pn = ca.SX.sym("pn", nz)
    Kk = ca.SX.sym("K", nz)
    Rk = ca.SX.sym("Re")
    lin = ca.SX.sym("lin")
    gr = ca.SX.sym("gr", 2)
    kff = -(lin + ca.dot(dv, gr) + ca.dot(B, pn)) / Rk
    p = ca.mtimes(G.T, gr) + ca.mtimes(A.T, pn) - Kk * Rk * kff
    back = ca.Function(prefix + "ric_back", [pn, Kk, Rk, lin, gr], [p, kff],
                       ["pn", "K", "Re", "lin", "gr"], ["p", "kff"])
    z = ca.SX.sym("z", nz)
    fk = ca.SX.sym("f")
    fwd = ca.Function(prefix + "ric_fwd", [z, fk], [ca.mtimes(A, z) + B * fk, ca.mtimes(G, z) + dv * fk],
                      ["z", "f"], ["zn", "r"])
    cn = ca.SX.sym("cn", nz)
    y = ca.SX.sym("y", 2)
    adj = ca.Function(prefix + "ric_adj", [cn, y, fk],
                      [ca.mtimes(G.T, y) + ca.mtimes(A.T, cn), two_s * fk + ca.dot(dv, y) + ca.dot(B, cn)],
                      ["cn", "y", "f"], ["c", "grad"])
    return [factor, back, fwd, adj]

"""A primal-dual interior-point method for the stage-structured QP (qp.OcpQp), each Newton
system solved by a Riccati recursion over the stages: O(N) work per iteration (the idea of
HPIPM's IPM; written here).

With slacks t >= 0 and multipliers lam >= 0 of G w + t = h, pi_{k+1} of the dynamics, the
KKT conditions are (per stage; z_0 fixed, no pi_0)

    r_v = R v + S z + r + B' pi_{k+1} + Gv' lam                       = 0
    r_z = Q z + S' v + q + A' pi_{k+1} - pi_k + Gz' lam   (k = 1..N)  = 0   (no v, A at N)
    r_e = A z + B v + b - z_{k+1}                                      = 0
    r_i = Gz z + Gv v + t - h                                          = 0
    r_c = lam t - sigma mu                                             = 0

Eliminating dt = -r_i - G dw and dlam = W G dw + (lam r_i - r_c) / t, W = lam / t, leaves the
equality-constrained LQ problem with Q + Gz'W Gz, S + Gv'W Gz, R + Gv'W Gv, linear terms
r_z + Gz' g, r_v + Gv' g (g = (lam r_i - r_c) / t), offsets r_e, dz_0 = 0; its Riccati
recursion (backward)

    Re = R + B'P B,  Se = S + B'P A,  K = -Re^-1 Se,  k = -Re^-1 (r + B'(P b + p))
    P <- Q + A'P A + Se' K,           p <- q + A'(P b + p) + Se' k

and forward pass dv = K dz + k, dz+ = A dz + B dv + b, dpi = P dz + p give the step. Mehrotra's
predictor-corrector: one factorization (Re, K, P) per iteration, two right-hand sides.
"""
from __future__ import annotations

import numpy as np

from .qp import OcpQp, QpSolution

TAU = 0.995           # fraction to the boundary


def _residuals(qp: OcpQp, z, v, pi, lam, t):
    N = qp.N
    rv, rz, re, ri = [], [None], [None], []
    for k in range(N + 1):
        w_rows = qp.Gz[k] @ z[k] + (qp.Gv[k] @ v[k] if k < N else 0.0)
        ri.append(w_rows + t[k] - qp.h[k])
        if k < N:
            rv.append(qp.R[k] @ v[k] + qp.S[k] @ z[k] + qp.r[k] + qp.B[k].T @ pi[k + 1]
                      + qp.Gv[k].T @ lam[k])
            re.append(qp.A[k] @ z[k] + qp.B[k] @ v[k] + qp.b[k] - z[k + 1])
        if k >= 1:
            g = qp.Q[k] @ z[k] + qp.q[k] - pi[k] + qp.Gz[k].T @ lam[k]
            if k < N:
                g = g + qp.S[k].T @ v[k] + qp.A[k].T @ pi[k + 1]
            rz.append(g)
    return rv, rz, re, ri


def _factor(qp: OcpQp, W):
    """The backward recursion's matrices for the barrier weights W: per stage (Re's Cholesky
    factor, Se, P_k), with P_N = Q_N + Gz_N' W_N Gz_N."""
    N = qp.N
    P = [None] * (N + 1)
    Gz, Gv = qp.Gz, qp.Gv
    P[N] = qp.Q[N] + Gz[N].T @ (W[N][:, None] * Gz[N])
    L, Se_l, K = [None] * N, [None] * N, [None] * N
    for k in range(N - 1, -1, -1):
        WGz = W[k][:, None] * Gz[k]
        Qt = qp.Q[k] + Gz[k].T @ WGz
        St = qp.S[k] + Gv[k].T @ WGz
        Rt = qp.R[k] + Gv[k].T @ (W[k][:, None] * Gv[k])
        PA = P[k + 1] @ qp.A[k]
        PB = P[k + 1] @ qp.B[k]
        Re = Rt + qp.B[k].T @ PB
        Se = St + qp.B[k].T @ PA
        Lk = np.linalg.cholesky(Re)
        Kk = -np.linalg.solve(Lk.T, np.linalg.solve(Lk, Se))
        Pk = Qt + qp.A[k].T @ PA + Se.T @ Kk
        P[k] = 0.5 * (Pk + Pk.T)
        L[k], Se_l[k], K[k] = Lk, Se, Kk
    return P, L, Se_l, K


def _solve_rhs(qp: OcpQp, P, L, Se, K, qt, rt, bt):
    """Backward p, k and the forward pass for the linear terms qt (N+1), rt (N), offsets bt
    (bt[k+1] the offset of the row defining z_{k+1}); dz_0 = 0."""
    N = qp.N
    p = [None] * (N + 1)
    kff = [None] * N
    p[N] = qt[N]
    for k in range(N - 1, -1, -1):
        Pb = P[k + 1] @ bt[k + 1] + p[k + 1]
        re = rt[k] + qp.B[k].T @ Pb
        kk = -np.linalg.solve(L[k].T, np.linalg.solve(L[k], re))
        kff[k] = kk
        if k >= 1:
            p[k] = qt[k] + qp.A[k].T @ Pb + Se[k].T @ kk
    dz = np.zeros((N + 1, qp.nz))
    dv = np.zeros((N, qp.nv))
    dpi = np.zeros((N + 1, qp.nz))
    for k in range(N):
        dv[k] = K[k] @ dz[k] + kff[k]
        dz[k + 1] = qp.A[k] @ dz[k] + qp.B[k] @ dv[k] + bt[k + 1]
        dpi[k + 1] = P[k + 1] @ dz[k + 1] + p[k + 1]
    return dz, dv, dpi


def _direction(qp, W, t, lam, rv, rz, re, ri, rc, fac):
    """(dz, dv, dpi, dlam, dt) of the Newton system with complementarity residual rc."""
    N = qp.N
    g = [(lam[k] * ri[k] - rc[k]) / t[k] for k in range(N + 1)]
    qt = [None] + [rz[k] + qp.Gz[k].T @ g[k] for k in range(1, N + 1)]
    rt = [rv[k] + qp.Gv[k].T @ g[k] for k in range(N)]
    dz, dv, dpi = _solve_rhs(qp, *fac, qt, rt, re)
    dlam, dt = [], []
    for k in range(N + 1):
        Gdw = qp.Gz[k] @ dz[k] + (qp.Gv[k] @ dv[k] if k < N else 0.0)
        dlam.append(W[k] * Gdw + g[k])
        dt.append(-ri[k] - Gdw)
    return dz, dv, dpi, dlam, dt


def _max_step(x, dx):
    """The largest a > 0 with x + a dx >= 0 over every stage's vector (inf: any)."""
    a = np.inf
    for xi, di in zip(x, dx):
        neg = di < 0
        if np.any(neg):
            a = min(a, float(np.min(-xi[neg] / di[neg])))
    return a


def solve(qp: OcpQp, z0, tol: float = 1e-10, res_tol: float = 1e-9,
          max_iter: int = 50) -> QpSolution:
    """The QP's solution from a cold start (v = 0, z = 0 but z_0, t = max(h - G w, 1), lam = 1).

    Stops when the mean complementarity lam't / m is <= tol and every other KKT residual's
    largest entry <= res_tol (rounding keeps those near 1e-12 times the data as the barrier
    weights grow, so they get their own, looser tolerance). status 3: the iterates diverge
    (mu above 1e12 times its start: an infeasible QP)."""
    N, nz, nv = qp.N, qp.nz, qp.nv
    z = np.zeros((N + 1, nz))
    z[0] = z0
    v = np.zeros((N, nv))
    pi = np.zeros((N + 1, nz))
    t, lam = [], []
    for k in range(N + 1):
        s = qp.h[k] - qp.Gz[k] @ z[k]
        t.append(np.maximum(s, 1.0))
        lam.append(np.ones_like(s))
    m = sum(len(x) for x in t)
    status, it = 1, 0
    for it in range(max_iter + 1):
        rv, rz, re, ri = _residuals(qp, z, v, pi, lam, t)
        mu = sum(float(lam[k] @ t[k]) for k in range(N + 1)) / max(m, 1)
        res = max([0.0] + [float(np.abs(x).max()) for x in rv + rz[1:] + re[1:] + ri if x.size])
        if it == 0:
            mu0 = max(mu, 1.0)
        if res <= res_tol and mu <= tol:
            status = 0
            break
        if mu > 1e12 * mu0:
            status = 3
            break
        if it == max_iter:
            break
        W = [lam[k] / t[k] for k in range(N + 1)]
        try:
            fac = _factor(qp, W)
        except np.linalg.LinAlgError:
            status = 2
            break
        # predictor: sigma = 0
        rc = [lam[k] * t[k] for k in range(N + 1)]
        dz, dv, dpi, dlam, dt = _direction(qp, W, t, lam, rv, rz, re, ri, rc, fac)
        a_aff = min(1.0, _max_step(t, dt), _max_step(lam, dlam))
        if m:
            mu_aff = sum(float((lam[k] + a_aff * dlam[k]) @ (t[k] + a_aff * dt[k]))
                         for k in range(N + 1)) / m
            sigma = (mu_aff / mu) ** 3 if mu > 0 else 0.0
            # corrector: the second-order term and the centring
            rc = [lam[k] * t[k] + dlam[k] * dt[k] - sigma * mu for k in range(N + 1)]
            dz, dv, dpi, dlam, dt = _direction(qp, W, t, lam, rv, rz, re, ri, rc, fac)
        a = min(1.0, TAU * _max_step(t, dt), TAU * _max_step(lam, dlam)) if m else 1.0
        z, v, pi = z + a * dz, v + a * dv, pi + a * dpi
        t = [t[k] + a * dt[k] for k in range(N + 1)]
        lam = [lam[k] + a * dlam[k] for k in range(N + 1)]
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(v))):
            status = 2
            break
    return QpSolution(z, v, pi, lam, it, status)

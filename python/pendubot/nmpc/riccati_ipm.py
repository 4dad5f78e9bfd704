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

Internally the stages are stacked into arrays (stage N gets a dummy input v_N with R = I,
no rows, so it stays 0; every stage is padded to the most rows with masked rows: lam = 0,
t = 1, no complementarity), so that everything but the two recursions is one batched
numpy operation over the stages.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .qp import OcpQp, QpSolution

TAU = 0.995           # fraction to the boundary


@dataclass(frozen=True)
class _Stacked:
    Q: np.ndarray      # K x nz x nz   (K = N + 1 stages)
    q: np.ndarray      # K x nz
    R: np.ndarray      # K x nv x nv   (R_N = I: the dummy v_N)
    S: np.ndarray      # K x nv x nz
    r: np.ndarray      # K x nv
    A: np.ndarray      # N x nz x nz
    B: np.ndarray      # N x nz x nv
    Gz: np.ndarray     # K x m x nz
    Gv: np.ndarray     # K x m x nv
    h: np.ndarray      # K x m
    mask: np.ndarray   # K x m: a real row
    rows: tuple        # each stage's number of rows


def _stack(qp: OcpQp) -> _Stacked:
    N, nz, nv = qp.N, qp.nz, qp.nv
    K = N + 1
    rows = tuple(len(h) for h in qp.h)
    m = max(rows) if rows else 0
    Gz, Gv = np.zeros((K, m, nz)), np.zeros((K, m, nv))
    h, mask = np.ones((K, m)), np.zeros((K, m), bool)
    for k in range(K):
        n = rows[k]
        Gz[k, :n] = qp.Gz[k]
        if k < N:
            Gv[k, :n] = qp.Gv[k]
        h[k, :n] = qp.h[k]
        mask[k, :n] = True
    R = np.concatenate([np.array(qp.R), np.eye(nv)[None]])
    S = np.concatenate([np.array(qp.S), np.zeros((1, nv, nz))])
    r = np.concatenate([np.array(qp.r), np.zeros((1, nv))])
    return _Stacked(np.array(qp.Q), np.array(qp.q), R, S, r, np.array(qp.A), np.array(qp.B),
                    Gz, Gv, h, mask, rows)


def _mv(M, x):
    """Stage-wise M_k x_k."""
    return np.einsum("kij,kj->ki", M, x)


def _mtv(M, x):
    """Stage-wise M_k' x_k."""
    return np.einsum("kji,kj->ki", M, x)


def _residuals(st: _Stacked, b, z, v, pi, lam, t):
    Gw = _mv(st.Gz, z) + _mv(st.Gv, v)
    ri = Gw + t - st.h
    rv = _mv(st.R, v) + _mv(st.S, z) + st.r + _mtv(st.Gv, lam)
    rv[:-1] += _mtv(st.B, pi[1:])
    rz = _mv(st.Q, z) + _mtv(st.S, v) + st.q - pi + _mtv(st.Gz, lam)
    rz[:-1] += _mtv(st.A, pi[1:])
    rz[0] = 0.0                                   # z_0 is given
    re = np.zeros_like(z)
    re[1:] = _mv(st.A, z[:-1]) + _mv(st.B, v[:-1]) + b - z[1:]
    return rv, rz, re, ri


def _factor(st: _Stacked, W):
    """The backward recursion's matrices for the barrier weights W: P_k, Re_k^-1, Se_k, K_k."""
    N = len(st.A)
    WGz = W[:, :, None] * st.Gz
    Qt = st.Q + np.einsum("kmi,kmj->kij", st.Gz, WGz)
    St = st.S + np.einsum("kmi,kmj->kij", st.Gv, WGz)
    Rt = st.R + np.einsum("kmi,kmj->kij", st.Gv, W[:, :, None] * st.Gv)
    nz, nv = st.B.shape[1], st.B.shape[2]
    P = np.empty((N + 1, nz, nz))
    Rinv = np.empty((N, nv, nv))
    Se = np.empty((N, nv, nz))
    K = np.empty((N, nv, nz))
    P[N] = Qt[N]
    At, Bt = st.A.transpose(0, 2, 1), st.B.transpose(0, 2, 1)
    for k in range(N - 1, -1, -1):
        PA = P[k + 1] @ st.A[k]
        PB = P[k + 1] @ st.B[k]
        Re = Rt[k] + Bt[k] @ PB
        if nv == 1:
            if not Re[0, 0] > 0:
                raise np.linalg.LinAlgError("Re not positive")
            Ri = 1.0 / Re
        else:
            Li = np.linalg.inv(np.linalg.cholesky(Re))
            Ri = Li.T @ Li
        Sek = St[k] + Bt[k] @ PA
        Kk = -Ri @ Sek
        Pk = Qt[k] + At[k] @ PA + Sek.T @ Kk
        P[k] = 0.5 * (Pk + Pk.T)
        Rinv[k], Se[k], K[k] = Ri, Sek, Kk
    return P, Rinv, Se, K, At, Bt


def _solve_rhs(st: _Stacked, fac, qt, rt, bt):
    """Backward p, k and the forward pass for the linear terms qt, rt and the offsets bt
    (bt[k+1] the offset of the row defining z_{k+1}); dz_0 = 0."""
    P, Rinv, Se, K, At, Bt = fac
    N = len(st.A)
    p = np.empty_like(qt)
    kff = np.empty((N, rt.shape[1]))
    p[N] = qt[N]
    for k in range(N - 1, -1, -1):
        Pb = P[k + 1] @ bt[k + 1] + p[k + 1]
        kk = -Rinv[k] @ (rt[k] + Bt[k] @ Pb)
        kff[k] = kk
        p[k] = qt[k] + At[k] @ Pb + Se[k].T @ kk
    dz = np.zeros_like(qt)
    dv = np.zeros_like(rt)
    for k in range(N):
        dv[k] = K[k] @ dz[k] + kff[k]
        dz[k + 1] = st.A[k] @ dz[k] + st.B[k] @ dv[k] + bt[k + 1]
    dpi = np.zeros_like(qt)
    dpi[1:] = _mv(P[1:], dz[1:]) + p[1:]
    return dz, dv, dpi


def _direction(st, fac, W, t, lam, rv, rz, re, ri, rc):
    """(dz, dv, dpi, dlam, dt) of the Newton system with complementarity residual rc."""
    g = (lam * ri - rc) / t
    qt = rz + _mtv(st.Gz, g)
    rt = rv + _mtv(st.Gv, g)
    dz, dv, dpi = _solve_rhs(st, fac, qt, rt, re)
    Gdw = _mv(st.Gz, dz) + _mv(st.Gv, dv)
    return dz, dv, dpi, W * Gdw + g, -ri - Gdw


def _max_step(x, dx):
    """The largest a > 0 with x + a dx >= 0 (inf: any)."""
    neg = dx < 0
    return float(np.min(-x[neg] / dx[neg])) if np.any(neg) else np.inf


#: Complementarity below TOL_FLOOR times the starting multipliers' scale lam0 is rounding: the
#: tolerance is at least that (solve's docstring).
TOL_FLOOR = 1e-14

#: Past mean complementarity MU_FLOOR * tol the barrier weights lam / t grow past 1e13 and the
#: iterations only amplify rounding (measured: residuals from 1e-9 to 8 within 10 iterations,
#: the returned iterate then far off, or a Riccati pivot lost two iterations on): the solve
#: stops there with status 1 (the iteration cap's), the iterate returned.
MU_FLOOR = 1e-3


def solve(qp: OcpQp, z0, tol: float = 1e-10, res_tol: float = 1e-9,
          max_iter: int = 50, lam_scale: float = 0.0) -> QpSolution:
    """The QP's solution from a cold start (v = 0, z = 0 but z_0, t = max(h - G w, 1), lam = 1;
    with lam_scale > 0, [nmpc] qp_lam_scale, lam = lam0 / t, lam0 = max(1, lam_scale g),
    g = max(1, max |q|, max |r|)).

    A QP's multipliers scale with its cost: from lam = 1 a QP whose gradients are 1e5 (the
    NMPC's angle weights on a state half a turn off) spent 150 iterations at steps of 1e-4
    before its barrier weights caught up. Measured (lam_scale 0 / 0.01 / 1):
    configs/dfki_plan_nmpc.toml's 100 cold samples median 24 / 12 / 12 iterations, p90 69 / 21 /
    19, the most 175 / 90 / 44; route.toml's route of warm samples 5.81 / 5.78 / 6.59 a sample
    (their multipliers well below g), its cold samples at the cap of 13: 73 / 46 / 30 of 100.
    Which is best is the problem's: a campaign decides (the DFKI files take 1).
    The complementarity tolerance is at least TOL_FLOOR lam0, lam0 = max(1, lam_scale g), for the
    same reason (an absolute 1e-10 with multipliers of 1e6 asks the slacks of the active rows for
    1e-16, past rounding: a Riccati pivot was lost); at lam_scale 0 (lam0 = 1) it is tol.

    Stops when the mean complementarity lam't / m is <= max(tol, TOL_FLOOR lam0) and every other KKT residual's
    largest entry <= res_tol times the first iterate's (at least 1; rounding keeps those near
    1e-12 times the data as the barrier weights grow, so they get their own, looser and
    relative tolerance: an absolute one at the rounding floor is met or missed by rounding
    alone, and the C and this part). status 3: the iterates diverge
    (mu above 1e12 times its start: an infeasible QP)."""
    st = _stack(qp)
    N, nz, nv = qp.N, qp.nz, qp.nv
    b = np.array(qp.b)
    mask = st.mask
    m = int(mask.sum())
    z = np.zeros((N + 1, nz))
    z[0] = z0
    v = np.zeros((N + 1, nv))
    pi = np.zeros((N + 1, nz))
    t = np.where(mask, np.maximum(st.h - _mv(st.Gz, z), 1.0), 1.0)
    g = max([1.0] + [float(np.abs(x).max()) for x in list(qp.q) + list(qp.r) if np.size(x)]) \
        if lam_scale > 0 else 1.0
    lam0 = max(1.0, lam_scale * g)
    lam = np.where(mask, lam0 / t if lam_scale > 0 else 1.0, 0.0)
    tol = max(tol, TOL_FLOOR * lam0)
    status, it, mu0, fac = 1, 0, 1.0, None
    for it in range(max_iter + 1):
        rv, rz, re, ri = _residuals(st, b, z, v, pi, lam, t)
        mu = float(np.sum(lam * t)) / max(m, 1)
        res = max(float(np.abs(rv).max()), float(np.abs(rz).max()), float(np.abs(re).max()),
                  float(np.abs(ri).max()) if ri.size else 0.0)
        if it == 0:
            mu0, rscale = max(mu, 1.0), max(res, 1.0)
        if res <= res_tol * rscale and mu <= tol:
            status = 0
            break
        if m and mu < MU_FLOOR * tol:   # past the rounding floor (see MU_FLOOR): status 1
            break
        if mu > 1e12 * mu0:
            status = 3
            break
        if it == max_iter:
            break
        W = lam / t
        try:
            fac = _factor(st, W)
        except np.linalg.LinAlgError:
            status = 2
            break
        # predictor: sigma = 0
        dz, dv, dpi, dlam, dt = _direction(st, fac, W, t, lam, rv, rz, re, ri, lam * t)
        if m:
            a_aff = min(1.0, _max_step(t, dt), _max_step(lam, dlam))
            mu_aff = float(np.sum((lam + a_aff * dlam) * (t + a_aff * dt))) / m
            sigma = (mu_aff / mu) ** 3 if mu > 0 else 0.0
            # corrector: the second-order term and the centring (not on the padded rows)
            rc = (lam * t + dlam * dt - sigma * mu) * mask
            dz, dv, dpi, dlam, dt = _direction(st, fac, W, t, lam, rv, rz, re, ri, rc)
            a = min(1.0, TAU * _max_step(t, dt), TAU * _max_step(lam, dlam))
        else:
            a = 1.0
        z, v, pi = z + a * dz, v + a * dv, pi + a * dpi
        t, lam = t + a * dt, lam + a * dlam
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(v))):
            status = 2
            break
    lam_out = [lam[k, :n].copy() for k, n in enumerate(st.rows)]
    return QpSolution(z, v[:N].copy(), pi, lam_out, it, status,
                      None if fac is None else fac[3].copy())

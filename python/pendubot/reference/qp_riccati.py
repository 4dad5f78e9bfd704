"""The structured backend's method in Python: a Mehrotra primal-dual interior-point method
on the balancing QP, finished by an active-set polish (docs/qp_riccati.md).

    min s f'f  s.t.  lo <= A f <= hi

The generated C (runtime_c/pdb_qp_riccati.c) runs the same iterations on the stage form
(pendubot_codegen.qp_stages), each Newton system solved by a Riccati recursion over the
stages; this reference solves the same Newton systems condensed, with numpy's dense
Cholesky: a second implementation of one algorithm, equal to rounding.

Iteration (two slacks and multipliers per row, t_hi = hi - A f, t_lo = A f - lo):
    W = lam_hi / t_hi + lam_lo / t_lo,   y = lam_hi - lam_lo
    (2 s I + A' W A) df = -A' g
(the dual residual 2 s f + A'y is zero at the cold start and a step scales it by 1 - alpha;
the rows A f are carried along the steps). Polish, once mu <= POLISH_MU mu_0: the active
sides (lam > t) held at their bounds, the equality-constrained QP solved by the method of
multipliers on one factorization (weight RHO on the active rows) until the rows hold to
EQ_TOL and the Lagrangian's gradient is below STAT_TOL, accepted if it converged, every
row holds to FEAS_TOL and every multiplier has its side's sign; otherwise the IPM goes on
and tries again at mu / 100.
Infeasible: a Farkas certificate (lam_hi, lam_lo >= 0 with |A'y| small against
hi'lam_hi - lo'lam_lo < 0).
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from pendubot.reference.status import Status

from pendubot_codegen.qp_stages import (DUAL_TOL, EQ_TOL, FARKAS_TOL, FEAS_TOL, L0, MU_TOL,
                                        POLISH_COST, POLISH_ITERS, POLISH_MU, RHO, STAT_TOL, T0,
                                        TAU)


class RiccatiIpm:
    """solve(lo, hi) -> (status, f, iterations); cold start every solve."""

    def __init__(self, s: float, A: np.ndarray, max_iter: int = 50):
        self.s = float(s)
        self.A = np.asarray(A, float)
        self.max_iter = int(max_iter)
        self.last = {}

    def _polish(self, f, lam_hi, t_hi, lam_lo, t_lo, lo, hi):
        A, h = self.A, 2.0 * self.s
        up = lam_hi > t_hi
        dn = lam_lo > t_lo
        act = up | dn
        if np.any(up & dn):
            return None
        b = np.where(up, hi, lo)
        rho = RHO * h
        Wd = np.where(act, rho, 0.0)
        y = np.where(act, lam_hi - lam_lo, 0.0)
        H = h * np.eye(len(f)) + A.T @ (Wd[:, None] * A)
        L = cho_factor(H)
        f = f.copy()
        converged = False
        r = A @ f                # then carried along the steps
        for it in range(POLISH_ITERS):
            e = np.where(act, r - b, 0.0)
            # the gradient of the augmented Lagrangian s f'f + y'e + rho/2 |e|^2
            g = h * f + A.T @ (y + Wd * e)
            if (np.abs(e).max(initial=0.0) <= EQ_TOL
                    and np.abs(g).max() <= STAT_TOL * max(1.0, h * np.abs(f).max())):
                converged = True
                break
            # its Newton step (exact on a quadratic, to rounding), then y += rho e
            df = -cho_solve(L, g)
            f = f + df
            r = r + A @ df
            e = np.where(act, r - b, 0.0)
            y = y + Wd * e
        r = A @ f
        viol = max((r - hi).max(), (lo - r).max())
        ymax = max(np.abs(y).max(initial=0.0), 1.0)
        dual_bad = max((-y[up]).max(initial=0.0), (y[dn]).max(initial=0.0))
        e = np.where(act, r - b, 0.0)
        stat = np.abs(h * f + A.T @ y).max()
        self.last = dict(viol=viol, dual_bad=dual_bad, eq=np.abs(e).max(initial=0.0), stat=stat,
                         active=int(act.sum()), iterations=it, converged=converged)
        if (converged and viol <= FEAS_TOL and dual_bad <= DUAL_TOL * ymax
                and np.all(np.isfinite(f))):
            return f
        return None

    def solve(self, lo, hi):
        A, h = self.A, 2.0 * self.s
        m, n = A.shape
        lo = np.asarray(lo, float)
        hi = np.asarray(hi, float)
        f = np.zeros(n)
        t_hi = np.maximum(hi, T0)
        t_lo = np.maximum(-lo, T0)
        lam_hi = np.full(m, L0)
        lam_lo = np.full(m, L0)
        mu0 = (lam_hi @ t_hi + lam_lo @ t_lo) / (2 * m)
        polish_at = POLISH_MU * mu0
        it = spent = 0           # spent: the iterations' budget, with each failed polish's cost
        r = np.zeros(m)          # A f, updated with the steps (recomputed after a polish)
        while True:
            rp_hi = r + t_hi - hi
            rp_lo = r - t_lo - lo
            y = lam_hi - lam_lo
            mu = (lam_hi @ t_hi + lam_lo @ t_lo) / (2 * m)
            if not (np.isfinite(mu) and np.all(np.isfinite(f))):
                return Status.QP_NONFINITE, f, it
            # a Farkas certificate: lam >= 0, A'(lam_hi - lam_lo) ~ 0, hi'lam_hi - lo'lam_lo < 0;
            # A'y = -2 s f along the iterates (below), checked exactly before it is believed
            lmax = max(lam_hi.max(), lam_lo.max())
            gap = hi @ lam_hi - lo @ lam_lo
            if (h * np.abs(f).max() <= FARKAS_TOL * lmax and gap < -1e-6 * lmax
                    and np.abs(A.T @ y).max() <= FARKAS_TOL * lmax):
                return Status.QP_INFEASIBLE, f, it
            if mu <= polish_at:
                fp = self._polish(f, lam_hi, t_hi, lam_lo, t_lo, lo, hi)
                if fp is not None:
                    return Status.OK, fp, it
                polish_at = mu * 1e-2
                spent += POLISH_COST
                r = A @ f
                rp_hi = r + t_hi - hi
                rp_lo = r - t_lo - lo
            if mu <= MU_TOL * mu0:
                return Status.QP_FAILED, f, it
            if it + spent >= self.max_iter:
                return Status.QP_MAX_ITER, f, it
            it += 1
            W = lam_hi / t_hi + lam_lo / t_lo
            H = h * np.eye(n) + A.T @ (W[:, None] * A)
            L = cho_factor(H)

            def direction(rc_hi, rc_lo):
                g = (-rc_hi + lam_hi * rp_hi) / t_hi - (-rc_lo - lam_lo * rp_lo) / t_lo
                # the dual residual 2 s f + A'y is zero at the start (f = 0, y = 0) and a
                # Newton step scales it by 1 - alpha: it stays zero (to rounding)
                rhs = -(A.T @ g)
                df = cho_solve(L, rhs)
                dr = A @ df
                dt_hi = -rp_hi - dr
                dt_lo = rp_lo + dr
                dl_hi = (-rc_hi - lam_hi * dt_hi) / t_hi
                dl_lo = (-rc_lo - lam_lo * dt_lo) / t_lo
                return df, dt_hi, dt_lo, dl_hi, dl_lo, dr

            def step(v, dv):
                neg = dv < 0
                return np.min(-v[neg] / dv[neg], initial=np.inf)

            df, dth, dtl, dlh, dll, _ = direction(lam_hi * t_hi, lam_lo * t_lo)
            a = min(1.0, step(t_hi, dth), step(t_lo, dtl), step(lam_hi, dlh), step(lam_lo, dll))
            mu_aff = ((lam_hi + a * dlh) @ (t_hi + a * dth) + (lam_lo + a * dll) @ (t_lo + a * dtl)) / (2 * m)
            sigma = (mu_aff / mu) ** 3
            df, dth2, dtl2, dlh2, dll2, dr = direction(lam_hi * t_hi + dlh * dth - sigma * mu,
                                                   lam_lo * t_lo + dll * dtl - sigma * mu)
            a = min(1.0, TAU * min(step(t_hi, dth2), step(t_lo, dtl2), step(lam_hi, dlh2),
                                   step(lam_lo, dll2)))
            f = f + a * df
            r = r + a * dr
            t_hi = t_hi + a * dth2
            t_lo = t_lo + a * dtl2
            lam_hi = lam_hi + a * dlh2
            lam_lo = lam_lo + a * dll2

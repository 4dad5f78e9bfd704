"""Independent truths for the balancing QP: a dual active-set solve (quadprog,
Goldfarb-Idnani) and a KKT certificate that needs no solver at all."""
from __future__ import annotations

import numpy as np
import quadprog


def exact_solve(s: float, A: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """argmin s f'f s.t. lo <= A f <= hi, by quadprog (exact to rounding)."""
    n = A.shape[1]
    G = 2.0 * s * np.eye(n)
    C = np.vstack([A, -A]).T
    b = np.concatenate([lo, -hi])
    return quadprog.solve_qp(G, np.zeros(n), C, b, 0)[0]


def kkt_residuals(s, A, lo, hi, f, active_tol=1e-7):
    """Residuals of the KKT conditions at f, with multipliers from the active rows.

    Returns (primal violation, stationarity residual, most negative multiplier
    sign error, set of active row kinds). Multipliers come from a least-squares
    fit of 2 s f = -A_act' y on the active rows, sign-checked per side.
    """
    r = A @ f
    viol = float(max(0.0, (lo - r).max(), (r - hi).max()))
    act_lo = np.flatnonzero(r - lo <= active_tol * (1 + np.abs(lo)))
    act_hi = np.flatnonzero(hi - r <= active_tol * (1 + np.abs(hi)))
    act = np.concatenate([act_lo, act_hi])
    if act.size == 0:
        return viol, float(np.abs(2 * s * f).max()), 0.0, act
    Aa = A[act]
    # 2 s f + A_act' y = 0: y >= 0 on upper-active rows, y <= 0 on lower-active rows
    y, *_ = np.linalg.lstsq(Aa.T, -2 * s * f, rcond=None)
    stat = float(np.abs(2 * s * f + Aa.T @ y).max())
    sign_err = float(max(0.0, (-y[len(act_lo):]).max(initial=0.0), y[: len(act_lo)].max(initial=0.0)))
    return viol, stat, sign_err, act

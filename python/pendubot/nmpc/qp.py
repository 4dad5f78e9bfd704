"""The QP of one SQP iteration, kept in its stage structure (the HPIPM "OCP QP" form).

    min  sum_{k=0}^{N} 1/2 z_k' Q_k z_k + q_k' z_k
       + sum_{k=0}^{N-1} 1/2 v_k' R_k v_k + v_k' S_k z_k + r_k' v_k
    s.t. z_{k+1} = A_k z_k + B_k v_k + b_k          k = 0..N-1
         Gz_k z_k + Gv_k v_k <= h_k                 k = 0..N  (Gv_N = 0: no v_N)
         z_0 given

Only one-sided rows: a two-sided bound is two rows, an infinite side none. Q_0, q_0 are
kept for the form but do not matter (z_0 is fixed).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class OcpQp:
    """Stage lists: Q, q, Gz, Gv, h have N + 1 entries; R, S, r, A, B, b have N."""
    Q: list
    q: list
    R: list
    S: list
    r: list
    A: list
    B: list
    b: list
    Gz: list
    Gv: list
    h: list

    @property
    def N(self) -> int:
        return len(self.A)

    @property
    def nz(self) -> int:
        return self.Q[0].shape[0]

    @property
    def nv(self) -> int:
        return self.R[0].shape[0]


@dataclass(frozen=True)
class QpSolution:
    """z (N+1 x nz, z[0] the given z_0), v (N x nv), pi (N+1 x nz: pi[k] multiplies the
    dynamics row that defines z_k; pi[0] unused), lam[k] the rows' multipliers (>= 0),
    status 0 = solved to tolerance, 1 = iteration cap, 2 = numerical failure, 3 = diverged
    or infeasible."""
    z: np.ndarray
    v: np.ndarray
    pi: np.ndarray
    lam: list
    iterations: int
    status: int
    # the closed-loop gains dv_k = K_k dz_k (N x nv x nz) of the solver's last Newton system
    # (riccati_ipm: its barrier weights' Riccati; None: no factorization, or another solver)
    K: np.ndarray | None = None


def two_sided_rows(Cz, Cv, lo, hi):
    """(Gz, Gv, h) of lo <= Cz z + Cv v <= hi, one row a finite side."""
    up, dn = np.isfinite(hi), np.isfinite(lo)
    Gz = np.vstack([Cz[up], -Cz[dn]])
    Gv = np.vstack([Cv[up], -Cv[dn]])
    return Gz, Gv, np.concatenate([hi[up], -lo[dn]])

"""The stage QP condensed to a dense QP in the inputs alone, solved by DAQP (the fallback,
and the dense truth the Riccati IPM is measured against).

With z_0 given, z_k = M_k [v; 1] by the dynamics (M_0 = [0 | z_0],
M_{k+1} = A_k M_k + [B_k at v_k's columns | b_k]); substituting into the stage cost and
rows gives  min 1/2 v' H v + f' v  s.t.  G v <= h,  built in O(N^2) memory and O(N^3) work.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .qp import OcpQp, QpSolution


@dataclass(frozen=True)
class DenseQp:
    H: np.ndarray
    f: np.ndarray
    G: np.ndarray
    h: np.ndarray
    M: list            # z_k = M_k [v; 1]


def condense(qp: OcpQp, z0) -> DenseQp:
    N, nz, nv = qp.N, qp.nz, qp.nv
    n = N * nv
    M = [np.zeros((nz, n + 1))]
    M[0][:, n] = z0
    for k in range(N):
        Mk = qp.A[k] @ M[k]
        Mk[:, k * nv:(k + 1) * nv] += qp.B[k]
        Mk[:, n] += qp.b[k]
        M.append(Mk)
    H = np.zeros((n + 1, n + 1))          # the quadratic form of [v; 1]
    rows_G, rows_h = [], []
    for k in range(N + 1):
        Mz = M[k]
        Hk = Mz.T @ qp.Q[k] @ Mz
        Hk[:, n] += Mz.T @ qp.q[k]        # q'z as the [v; 1]-form 1/2 (e' q'M + M'q e')
        Hk[n, :] += Mz.T @ qp.q[k]
        Gk = qp.Gz[k] @ Mz
        if k < N:
            E = np.zeros((nv, n + 1))
            E[:, k * nv:(k + 1) * nv] = np.eye(nv)
            SM = E.T @ qp.S[k] @ Mz
            Hk += E.T @ qp.R[k] @ E + SM + SM.T
            Hk[:, n] += E.T @ qp.r[k]
            Hk[n, :] += E.T @ qp.r[k]
            Gk = Gk + qp.Gv[k] @ E
        H += Hk
        rows_G.append(Gk[:, :n])
        rows_h.append(qp.h[k] - Gk[:, n])
    return DenseQp(0.5 * (H[:n, :n] + H[:n, :n].T), H[:n, n].copy(), np.vstack(rows_G),
                   np.concatenate(rows_h), M)


def solve(qp: OcpQp, z0, primal_tol: float = 1e-12, iter_limit: int = 1000) -> QpSolution:
    """The condensed QP by DAQP (dual active set, exact), expanded back to the stages.
    pi and lam are not recovered (zeros); status 0 solved, 1 cap, 2 otherwise."""
    import daqp
    d = condense(qp, z0)
    N, nz, nv = qp.N, qp.nz, qp.nv
    lo = np.full(d.h.shape, -1e30)
    x, _f, flag, info = daqp.solve(d.H, d.f, np.ascontiguousarray(d.G), d.h.copy(), lo,
                                   np.zeros(len(d.h), dtype=np.intc), primal_tol=primal_tol,
                                   iter_limit=iter_limit)
    v = np.asarray(x, float).reshape(N, nv)
    w1 = np.append(v.reshape(-1), 1.0)
    z = np.array([Mk @ w1 for Mk in d.M])
    status = 0 if flag == 1 else (1 if flag == -4 else 2)
    lam = [np.zeros(len(h)) for h in qp.h]
    return QpSolution(z, v, np.zeros((N + 1, nz)), lam, int(info["iterations"]), status)

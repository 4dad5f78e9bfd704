"""Dual-mode prediction matrices in the perturbations f (eqs. 18-24).

With u(k+i) = K x(k+i) + f_i for i < N and u = K x afterwards (eq. 18), the
closed loop x+ = Phi x + B f gives, for the stacked inputs, rates and terminal state,
    u  = M  x + Nu  f                 (eq. 21)
    du = Mdu x + Ndu f + u0           (eq. 22, u0 = [-u(k-1), 0, ...])
    xN = G x + H f                    (eq. 24, G = Phi^N, H = [Phi^{N-1}B ... B]).
The rate rows optionally include the junction row u(k+N) - u(k+N-1), with
u(k+N) = K x_N: it keeps the shifted tail feasible.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Predictions:
    M: np.ndarray      # N x n
    Nu: np.ndarray     # N x N, lower triangular with unit diagonal
    Mdu: np.ndarray    # (N or N+1) x n
    Ndu: np.ndarray    # (N or N+1) x N
    G: np.ndarray      # n x n
    H: np.ndarray      # n x N
    s: float           # S = s I_N (eq. 19): s = B'PB + r


def predictions(Phi, B, K, P, r: float, N: int, junction: bool = True) -> Predictions:
    n = Phi.shape[0]
    b = B.reshape(n)
    k = K.reshape(n)
    # powers[i] = Phi^i
    powers = [np.eye(n)]
    for _ in range(N):
        powers.append(Phi @ powers[-1])
    M = np.array([k @ powers[i] for i in range(N + 1)])           # rows 0..N (N: junction)
    # impulse response of u to f_j: u_i = K Phi^{i-j-1} B f_j for i > j, f_i itself at i = j
    h = np.array([k @ powers[i] @ b for i in range(N)])            # K Phi^i B
    Nu_ext = np.zeros((N + 1, N))
    for i in range(N + 1):
        for j in range(min(i, N)):
            Nu_ext[i, j] = h[i - j - 1]
        if i < N:
            Nu_ext[i, i] = 1.0
    rows = N + 1 if junction else N
    D = np.eye(rows, N + 1) - np.eye(rows, N + 1, -1)   # du_i = u_i - u_{i-1}, u_{-1} via u0
    Mdu = D @ M[: N + 1]
    Ndu = D @ Nu_ext
    G = powers[N]
    H = np.column_stack([powers[N - 1 - j] @ b for j in range(N)])
    s = float(b @ P @ b + r)
    return Predictions(M=M[:N], Nu=Nu_ext[:N], Mdu=Mdu, Ndu=Ndu, G=G, H=H, s=s)

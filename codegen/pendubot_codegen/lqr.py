"""Discrete LQ design (eqs. 12-15) and the integral-action augmentation (eq. 27).

Sign convention, used everywhere in this project: u = K x, so
K = -(B'PB + r)^{-1} B'PA is the negative of eq. (14), and Phi = A + B K.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are


def dlqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, r: float):
    """Return K, P, closed-loop eigenvalues for u = K x (python-control's order)."""
    R = np.array([[float(r)]])
    P = solve_discrete_are(A, B, Q, R)
    P = 0.5 * (P + P.T)
    K = -np.linalg.solve(B.T @ P @ B + R, B.T @ P @ A)
    eig = np.linalg.eigvals(A + B @ K)
    return K, P, eig


def dare_residual(A, B, Q, r, P) -> float:
    """Relative residual of eq. (15) at P (the independent check of a DARE solution)."""
    R = np.array([[float(r)]])
    rhs = Q + A.T @ (P - P @ B @ np.linalg.solve(B.T @ P @ B + R, B.T @ P)) @ A
    return float(np.abs(rhs - P).max() / max(1.0, np.abs(P).max()))


def augment_integrator(Ad: np.ndarray, Bd: np.ndarray, C_int: np.ndarray):
    """Eq. (27) with the integrator eps_{k+1} = eps_k + C_int x_k on the chosen output.

    C_int has one row per integrator; with one input, only one integrator can be
    brought to rest (paper-notes), so the caller passes the row of q1.
    """
    n, m = Bd.shape
    ni = C_int.shape[0]
    A_aug = np.block([[Ad, np.zeros((n, ni))], [C_int, np.eye(ni)]])
    B_aug = np.vstack([Bd, np.zeros((ni, m))])
    return A_aug, B_aug


def pbh_rank_at_one(A: np.ndarray, B: np.ndarray) -> int:
    """rank [A - I, B]: below n means the mode z = 1 cannot be stabilized."""
    n = A.shape[0]
    return int(np.linalg.matrix_rank(np.hstack([A - np.eye(n), B])))

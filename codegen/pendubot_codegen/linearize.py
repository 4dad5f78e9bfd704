"""Linearization at an equilibrium and exact zero-order-hold discretization (eqs. 7-8)."""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from .model import Model


def linearize(model: Model, x_eq, u_eq: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A = df/dx, B = df/du at (x_eq, u_eq), by CasADi's AD (eq. 7)."""
    A, B = model.jac(np.asarray(x_eq, float), u_eq)
    return np.array(A, dtype=float), np.array(B, dtype=float).reshape(-1, 1)


def zoh(A: np.ndarray, B: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH: A_d = e^{AT}, B_d = int_0^T e^{As} ds B (eq. 8, which the paper calls Euler).

    One block exponential expm([[A, B], [0, 0]] T) gives both without inverting A.
    """
    n, m = B.shape
    blk = np.zeros((n + m, n + m))
    blk[:n, :n] = A
    blk[:n, n:] = B
    E = expm(blk * T)
    return E[:n, :n], E[:n, n:]

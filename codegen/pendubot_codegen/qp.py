"""The balancing QP in OSQP's form, shared by the Python reference and the generator.

OSQP minimizes 1/2 f'Pf + q'f s.t. l <= A f <= u; ours is s f'f, so P = 2 s I, q = 0.
Both sides use the same settings; adaptive_rho is off because embedded OSQP
cannot adapt rho, and polishing is off because the embedded build has none.
"""
from __future__ import annotations

import scipy.sparse as sp

from .design import Design


def osqp_settings(design: Design) -> dict:
    """OSQP settings shared by the Python reference and the generated solver."""
    s = design.config.solver
    return dict(eps_abs=s.eps_abs, eps_rel=s.eps_rel, max_iter=s.max_iter, rho=s.rho,
                sigma=s.sigma, alpha=s.alpha, scaling=s.scaling,
                check_termination=s.check_termination, adaptive_rho=False,
                polishing=False, warm_starting=True, verbose=False,
                eps_prim_inf=1e-6, eps_dual_inf=1e-6)


def qp_matrices(design: Design):
    """P (upper triangle, CSC) and A (CSC) of the QP in OSQP's form 1/2 f'Pf."""
    N = design.N
    P = sp.csc_matrix(sp.eye(N) * (2.0 * design.s))
    A = sp.csc_matrix(design.Aqp)
    return sp.triu(P, format="csc"), A



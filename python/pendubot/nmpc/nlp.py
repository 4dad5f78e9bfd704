"""The same OCP (problem.py) solved to convergence by IPOPT (casadi.nlpsol), in the plain
variables (x_0..x_N, u_0..u_{N-1}) with the rate bounds as linear rows: an independent
transcription, the truth for the RTI's gap."""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .dynamics import NX, StageFunctions, stage_functions, terminal_weight
from .problem import Ocp, Reference
from .rti import plan_margin


@dataclass(frozen=True)
class NlpSolution:
    x: np.ndarray       # N+1 x 4
    u: np.ndarray       # N
    cost: float
    status: str         # IPOPT's return status


def ocp_cost(ocp: Ocp, P: np.ndarray, ref: Reference, x: np.ndarray, u: np.ndarray) -> float:
    """sum_k (x_k - x_r)'Q(x_k - x_r) + R (u_k - u_r)^2 + (x_N - x_r)'P(x_N - x_r)."""
    e = x - ref.x
    return float(np.einsum("ki,ij,kj->", e[:-1], ocp.Q, e[:-1]) + ocp.R * np.sum((u - ref.u) ** 2)
                 + e[-1] @ P @ e[-1])


def solve_nlp(ocp: Ocp, ref: Reference, x0, u_prev: float, guess=None,
              fns: StageFunctions | None = None, tol: float = 1e-12) -> NlpSolution:
    """min the OCP's cost s.t. x_0 = x0, x_{k+1} = F(x_k, u_k), the torque, rate (u_{-1} =
    u_prev) and state bounds; guess = (x [N+1 x 4], u [N]) or x0 held with u = u_prev."""
    fns = fns or stage_functions(ocp)
    N = ocp.N
    P = terminal_weight(ocp, fns, ref)
    X = ca.SX.sym("X", NX, N + 1)
    U = ca.SX.sym("U", 1, N)
    Q, xr = ca.DM(ocp.Q), ca.DM(ref.x)
    J = 0
    g, lbg, ubg = [X[:, 0] - ca.DM(x0)], [0.0] * NX, [0.0] * NX
    Fk = fns.F.map(N)(X[:, :N], U)
    g.append(ca.vec(Fk - X[:, 1:]))
    lbg += [0.0] * (NX * N)
    ubg += [0.0] * (NX * N)
    du = U - ca.horzcat(u_prev, U[:, :N - 1])
    g.append(du.T)
    lbg += [ocp.du_min] * N
    ubg += [ocp.du_max] * N
    for k in range(N):
        e = X[:, k] - xr
        J += ca.bilin(Q, e, e) + ocp.R * (U[0, k] - ref.u) ** 2
    eN = X[:, N] - xr
    J += ca.bilin(ca.DM(P), eN, eN)
    w = ca.veccat(X, U)
    # u_0 within the bounds, u_1..u_N-1 within them less the plan's margin (rti.plan_margin)
    t = np.array([plan_margin(ocp, k) for k in range(N)])
    lbx = np.concatenate([np.tile(np.where(np.isfinite(ocp.x_min), ocp.x_min, -np.inf), N + 1),
                          ocp.u_min + t])
    ubx = np.concatenate([np.tile(np.where(np.isfinite(ocp.x_max), ocp.x_max, np.inf), N + 1),
                          ocp.u_max - t])
    lbx[:NX], ubx[:NX] = -np.inf, np.inf      # x_0 is fixed by its row, not boxed
    solver = ca.nlpsol("nmpc_nlp", "ipopt", {"x": w, "f": J, "g": ca.vertcat(*g)},
                       {"ipopt.tol": tol, "ipopt.print_level": 0, "print_time": False,
                        "ipopt.max_iter": 3000})
    if guess is None:
        xg = np.tile(np.asarray(x0, float), (N + 1, 1))
        ug = np.full(N, u_prev)
    else:
        xg, ug = guess
    w0 = np.concatenate([np.asarray(xg, float).reshape(-1), np.asarray(ug, float).reshape(-1)])
    res = solver(x0=w0, lbx=lbx, ubx=ubx, lbg=np.array(lbg), ubg=np.array(ubg))
    wopt = np.array(res["x"]).reshape(-1)
    x = wopt[:NX * (N + 1)].reshape(N + 1, NX)
    u = wopt[NX * (N + 1):]
    return NlpSolution(x, u, float(res["f"]), solver.stats()["return_status"])

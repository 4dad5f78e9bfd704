"""The shooting map and its Jacobians, on the project's CasADi model (eqs. 4-5).

The rate bounds du_min <= u_k - u_{k-1} <= du_max couple neighbouring inputs. They are made
stage-wise exactly by augmenting the state with the previous input:

    z_k = (x_k, u_{k-1}),   v_k = u_k - u_{k-1},   u_k = z_k[4] + v_k
    z_{k+1} = Fa(z_k, v_k) = (F(x_k, z_k[4] + v_k), z_k[4] + v_k)

so a rate bound is a bound on the input v_k, a torque bound is a row on (z_k, v_k), and
z_0 = (x(t), u applied last) is known. Each QP stage is then 5 states and 1 input.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from pendubot_codegen.lqr import dlqr
from pendubot_codegen.model import dynamics_expr, rk4_expr

from .problem import Ocp, Reference

NX, NZ, NV = 4, 5, 1


@dataclass(frozen=True)
class StageFunctions:
    """CasADi functions of one Ocp's dynamics (dense column vectors in and out)."""
    F: ca.Function          # (x[4], u) -> x after dt
    F_jac: ca.Function      # (x[4], u) -> (dF/dx [4x4], dF/du [4x1])
    stage: ca.Function      # (z[5], v) -> (Fa [5], A [5x5], B [5x1])
    stages: ca.Function     # stage mapped over N: (z[5xN], v[1xN]) -> (Fa [5xN], A [5x5N], B [5xN])


def stage_functions(ocp: Ocp) -> StageFunctions:
    """F = `substeps` classical RK4 steps of total length dt with u held (model.rk4_expr on
    model.dynamics_expr), its Jacobians by AD, and the augmented Fa with its Jacobians."""
    x, u = ca.SX.sym("x", NX), ca.SX.sym("u")
    f = ca.Function("f", [x, u], [dynamics_expr(ocp.plant, x, u)])
    xn = rk4_expr(f, x, u, ocp.dt, ocp.substeps)
    F = ca.Function("nmpc_F", [x, u], [xn], ["x", "u"], ["xnext"])
    F_jac = ca.Function("nmpc_F_jac", [x, u], [ca.jacobian(xn, x), ca.jacobian(xn, u)],
                        ["x", "u"], ["A", "B"])
    z, v = ca.SX.sym("z", NZ), ca.SX.sym("v", NV)
    uk = z[NX] + v
    zn = ca.vertcat(F(z[:NX], uk), uk)
    stage = ca.Function("nmpc_stage", [z, v], [zn, ca.jacobian(zn, z), ca.jacobian(zn, v)],
                        ["z", "v"], ["znext", "A", "B"])
    return StageFunctions(F, F_jac, stage, stage.map(ocp.N))


def terminal_weight(ocp: Ocp, fns: StageFunctions, ref: Reference) -> np.ndarray:
    """P of the terminal cost: the given matrix, or for "dare" the solution of

        P = Q + A'PA - A'PB (R + B'PB)^-1 B'PA,   A, B = dF/dx, dF/du at (x_r, u_r)

    (lqr.dlqr; the OCP's own discrete map, so x'Px is the LQ cost-to-go of the QP's model)."""
    if not (isinstance(ocp.terminal, str) and ocp.terminal == "dare"):
        return np.asarray(ocp.terminal, float)
    A, B = fns.F_jac(ref.x, ref.u)
    _K, P, _eig = dlqr(np.array(A), np.array(B).reshape(NX, 1), ocp.Q, ocp.R)
    return P

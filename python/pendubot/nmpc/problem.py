"""The optimal control problem as data, and the references it tracks.

    min  sum_{k=0}^{N-1} (x_k - x_r)' Q (x_k - x_r) + R (u_k - u_r)^2 + (x_N - x_r)' P (x_N - x_r)
    s.t. x_0 = x(t),  x_{k+1} = F(x_k, u_k)          (F: `substeps` RK4 steps over dt, u held)
         u_min <= u_k <= u_max,  du_min <= u_k - u_{k-1} <= du_max   (u_{-1}: the last applied)
         x_min <= x_k <= x_max,  k = 1..N            (only the finite sides)

P is the DARE's solution for (A, B, Q, R) with A, B the Jacobians of F at the reference
(config `nmpc.terminal = "dare"`, re-computed when the reference changes) or a given matrix.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pendubot_codegen.config import NMPC_NO_BOUND, Config, Plant
from pendubot_codegen.model import thetas
from pendubot_codegen.task import EQUILIBRIA


@dataclass(frozen=True)
class Ocp:
    """Everything of the OCP but the reference and the measured state."""
    plant: Plant
    N: int
    dt: float
    substeps: int
    Q: np.ndarray            # 4 x 4
    R: float
    terminal: object         # "dare" or a 4 x 4 array
    u_min: float
    u_max: float
    du_min: float
    du_max: float
    x_min: np.ndarray        # 4, -inf where unbounded
    x_max: np.ndarray        # 4, +inf where unbounded
    qp_solver: str = "riccati"
    qp_tol: float = 1e-10
    qp_max_iter: int = 50
    u_tighten: float = 0.0   # N m off both torque bounds at stages 1..N-1 (u_0 keeps them)
    feedback: str = "qp"     # "qp" or "tangent" (rti.py: the advanced step)
    qp_lam_scale: float = 0.0   # the IPM's cold-start multipliers (riccati_ipm.solve's lam_scale)
    sqp_iterations: int = 1  # QPs a sample (rti.Rti.prepare: K - 1 full steps at z_0 first)


def ocp_from_config(cfg: Config, **overrides) -> Ocp:
    """The [nmpc] table with [mpc]'s defaults resolved (`overrides` replace fields, e.g. N)."""
    nm = cfg.nmpc.resolved(cfg.mpc)
    # |bound| >= NMPC_NO_BOUND means no bound (the configuration cannot hold an infinity)
    x_min = np.array([-np.inf if v <= -NMPC_NO_BOUND else v for v in nm.x_min.v])
    x_max = np.array([np.inf if v >= NMPC_NO_BOUND else v for v in nm.x_max.v])
    terminal = "dare" if nm.terminal.is_dare else np.array(nm.terminal.v, float)
    fields = dict(plant=cfg.plant, N=nm.N, dt=nm.dt, substeps=nm.substeps, Q=nm.Q_array,
                  R=nm.R, terminal=terminal, u_min=nm.u_min, u_max=nm.u_max,
                  du_min=nm.du_min, du_max=nm.du_max, x_min=x_min, x_max=x_max,
                  qp_solver=nm.qp_solver, qp_tol=nm.qp_tol, qp_max_iter=nm.qp_max_iter,
                  u_tighten=nm.u_tighten, feedback=nm.feedback, qp_lam_scale=nm.qp_lam_scale,
                  sqp_iterations=nm.sqp_iterations)
    fields.update(overrides)
    return Ocp(**fields)


@dataclass(frozen=True)
class Reference:
    """The point tracked: a state x_r and the torque u_r that holds it (f(x_r, u_r) = 0)."""
    x: np.ndarray
    u: float


def equilibrium_reference(name: str) -> Reference:
    """One of the four unforced equilibria of Fig. 2 (u_r = 0)."""
    return Reference(np.array(EQUILIBRIA[name], float), 0.0)


def forced_reference(plant: Plant, q1: float, pendulum_up: bool = True) -> Reference:
    """The arm held at q1 (from the horizontal) with the pendulum vertical (up or down).

    At rest eqs. (4)-(5) need the pendulum's gravity torque theta5 g cos(q1 + q2) = 0, so
    q1 + q2 = +-pi/2, and then the shoulder torque balances the arm's: u_r = theta4 g cos q1.
    """
    _, _, _, th4, _ = thetas(plant)
    q2 = (np.pi / 2 if pendulum_up else -np.pi / 2) - q1
    return Reference(np.array([q1, 0.0, q2, 0.0]), float(th4 * plant.g * np.cos(q1)))

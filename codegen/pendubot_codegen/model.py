"""The pendubot's nonlinear model as CasADi functions (eqs. 3-5, 10-11).

State x = (q1, dq1, q2, dq2): q1 the arm angle from the horizontal, q2 the
pendulum angle relative to the arm; input u = tau1, the shoulder torque.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .config import Plant
from .task import EQUILIBRIA  # noqa: F401  (the four of Fig. 2, kept importable here)

X_MID = np.array(EQUILIBRIA["mid"])   # the default task's x* (tests and tools)


def thetas(p: Plant) -> tuple[float, float, float, float, float]:
    """The lumped parameters theta1..theta5 under eq. (3)."""
    th1 = p.m1 * p.lc1**2 + p.m2 * p.l1**2 + p.I1
    th2 = p.m2 * p.lc2**2 + p.I2
    th3 = p.m2 * p.l1 * p.lc2
    th4 = p.m1 * p.lc1 + p.m2 * p.l1
    th5 = p.m2 * p.lc2
    return th1, th2, th3, th4, th5


def dynamics_expr(p: Plant, x, u, friction=None):
    """xdot = f(x) + F(x) u as an expression, transcribed from eqs. (4)-(5).

    friction: the two joints' friction torques (phi1, phi2) in place of eq. (3)'s
    viscous (b1 dq1, b2 dq2), e.g. with Coulomb terms for a simulated rig. Without
    it the expression is exactly the paper's (so the generated model is unchanged).
    """
    th1, th2, th3, th4, th5 = thetas(p)
    g, b1, b2 = p.g, p.b1, p.b2
    q1, dq1, q2, dq2 = x[0], x[1], x[2], x[3]
    c2, s2 = ca.cos(q2), ca.sin(q2)
    c1, c12 = ca.cos(q1), ca.cos(q1 + q2)
    den = th1 * th2 - th3**2 * c2**2
    if friction is None:
        fr1_a, fr2_a = th2 * b1 * dq1, (th2 + th3 * c2) * b2 * dq2
        fr1_b, fr2_b = (th2 + th3 * c2) * b1 * dq1, (th1 + th2 + 2 * th3 * c2) * b2 * dq2
    else:
        phi1, phi2 = friction
        fr1_a, fr2_a = th2 * phi1, (th2 + th3 * c2) * phi2
        fr1_b, fr2_b = (th2 + th3 * c2) * phi1, (th1 + th2 + 2 * th3 * c2) * phi2
    ddq1 = (th2 * th3 * s2 * (dq1 + dq2) ** 2 + th3**2 * c2 * s2 * dq1**2
            - th2 * th4 * g * c1 + th3 * th5 * g * c2 * c12
            + th2 * u - fr1_a + fr2_a) / den
    ddq2 = (-th3 * (th2 + th3 * c2) * s2 * (dq1 + dq2) ** 2
            - (th1 + th3 * c2) * th3 * s2 * dq1**2
            + (th2 + th3 * c2) * (th4 * g * c1 - u)
            - (th1 + th3 * c2) * th5 * g * c12
            + fr1_b
            - fr2_b) / den
    return ca.vertcat(dq1, ddq1, dq2, ddq2)


#: The truth plant's parameter vector p of `truth_functions`, in this order: the
#: physical parameters of Table 1 and g, then the joints' Coulomb friction torques
#: (N m) and the velocity width (rad/s) of their smooth sign tanh(dq / width).
TRUTH_PARAMS = ("m1", "l1", "lc1", "I1", "b1", "m2", "l2", "lc2", "I2", "b2", "g",
                "coulomb1", "coulomb2", "coulomb_width")


def truth_functions(substeps: int, prefix: str = "") -> tuple[ca.Function, ca.Function]:
    """A simulated rig's plant with its parameters as an input: (f(x, u, p), rk4(x, u, p, h)).

    Eqs. (4)-(5) with joint friction phi_i = b_i dq_i + c_i tanh(dq_i / width):
    viscous as in eq. (3), plus a smooth Coulomb term. p is TRUTH_PARAMS. One
    compiled function serves every drawn rig of a campaign: nothing is regenerated
    per run. rk4 takes `substeps` RK4 steps over h with u held (zero-order hold).
    """
    x, u, p = ca.SX.sym("x", 4), ca.SX.sym("u"), ca.SX.sym("p", len(TRUTH_PARAMS))
    par = dict(zip(TRUTH_PARAMS, (p[i] for i in range(len(TRUTH_PARAMS)))))
    plant = Plant(**{k: par[k] for k in TRUTH_PARAMS[:11]})
    w = par["coulomb_width"]
    friction = (par["b1"] * x[1] + par["coulomb1"] * ca.tanh(x[1] / w),
                par["b2"] * x[3] + par["coulomb2"] * ca.tanh(x[3] / w))
    f = ca.Function(prefix + "truth_f", [x, u, p], [dynamics_expr(plant, x, u, friction)],
                    ["x", "u", "p"], ["xdot"])
    X, U, P, H = ca.MX.sym("x", 4), ca.MX.sym("u"), ca.MX.sym("p", len(TRUTH_PARAMS)), ca.MX.sym("h")
    xk = rk4_expr(lambda xx, uu: f(xx, uu, P), X, U, H, substeps)
    rk4 = ca.Function(prefix + "truth_rk4", [X, U, P, H], [xk], ["x", "u", "p", "h"], ["xnext"])
    return f, rk4


def total_energy_expr(p: Plant, x):
    """Kinetic plus potential energy of both links (zero potential at q1 = q1 + q2 = 0)."""
    th1, th2, th3, th4, th5 = thetas(p)
    q1, dq1, q2, dq2 = x[0], x[1], x[2], x[3]
    c2 = ca.cos(q2)
    kin = 0.5 * ((th1 + th2 + 2 * th3 * c2) * dq1**2
                 + 2 * (th2 + th3 * c2) * dq1 * dq2 + th2 * dq2**2)
    pot = p.g * (th4 * ca.sin(q1) + th5 * ca.sin(q1 + q2))
    return kin + pot


def pendulum_energy_expr(p: Plant, x, variant: str = "physical"):
    """The pendulum's energy with zero at upright, as used by the swing-up law.

    theta_2a = q1 + q2 - pi/2 is the pendulum's absolute angle from upright.
    "paper": eqs. (10)-(11) literally, E = m2 g l2 (1/2 (w/w0)^2 + cos theta_2a - 1),
    w0^2 = m2 g l2 / I2. "physical": the energy of link 2 swinging about a fixed
    elbow, theta2/2 w^2 + theta5 g (cos theta_2a - 1).
    """
    _, th2, _, _, th5 = thetas(p)
    cos_th = ca.sin(x[0] + x[2])          # cos(q1 + q2 - pi/2)
    w = x[1] + x[3]
    if variant == "paper":
        w0_sq = p.m2 * p.g * p.l2 / p.I2
        return p.m2 * p.g * p.l2 * (0.5 * w**2 / w0_sq + cos_th - 1)
    if variant == "physical":
        return 0.5 * th2 * w**2 + th5 * p.g * (cos_th - 1)
    raise ValueError(f"energy variant {variant!r}: must be 'physical' or 'paper'")


@dataclass(frozen=True)
class Model:
    """CasADi functions of one plant. All take and return dense column vectors."""
    plant: Plant
    f: ca.Function          # (x[4], u) -> xdot[4]
    jac: ca.Function        # (x[4], u) -> (A[4x4], B[4x1]) = df/dx, df/du
    rk4: ca.Function        # (x[4], u, h) -> x after time h (`substeps` RK4 steps, u held)
    substeps: int
    energy_total: ca.Function     # x -> E
    energy_pendulum: ca.Function  # x -> E of the swing-up law (variant below)
    energy_variant: str

    def step(self, x, u, h: float) -> np.ndarray:
        """Numpy convenience: integrate the plant over h with u held (zero-order hold)."""
        return np.asarray(self.rk4(x, u, h)).reshape(4)


def rk4_expr(fx, x, u, h, substeps: int):
    """`substeps` classical Runge-Kutta steps of total length h, input held."""
    dt = h / substeps
    for _ in range(substeps):
        k1 = fx(x, u)
        k2 = fx(x + dt / 2 * k1, u)
        k3 = fx(x + dt / 2 * k2, u)
        k4 = fx(x + dt * k3, u)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def build_model(p: Plant, substeps: int = 20, energy_variant: str = "physical") -> Model:
    """The CasADi functions of eqs. (4)-(5) for plant `p`, with Jacobians by AD."""
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u")
    h = ca.SX.sym("h")
    xdot = dynamics_expr(p, x, u)
    f = ca.Function("f", [x, u], [xdot], ["x", "u"], ["xdot"])
    jac = ca.Function("jacobian", [x, u], [ca.jacobian(xdot, x), ca.jacobian(xdot, u)],
                      ["x", "u"], ["A", "B"])
    rk4 = ca.Function("rk4", [x, u, h], [rk4_expr(f, x, u, h, substeps)],
                      ["x", "u", "h"], ["xnext"])
    e_tot = ca.Function("energy_total", [x], [total_energy_expr(p, x)], ["x"], ["E"])
    e_pend = ca.Function("energy_pendulum", [x], [pendulum_energy_expr(p, x, energy_variant)],
                         ["x"], ["E"])
    return Model(p, f, jac, rk4, substeps, e_tot, e_pend, energy_variant)


def estimator_step_function(p: Plant, T: float, substeps: int, prefix: str = "") -> ca.Function:
    """The EKF's model step: (x, u) -> (x after T, its Jacobian d x_next / d x, row-major,
    and d x_next / d u).

    `substeps` RK4 steps of eqs. (4)-(5) with u held, and the Jacobians of that map by
    AD: the discrete-time F of the filter's covariance prediction, and G, the column of
    a torque disturbance state (estimator.disturbance_noise > 0)."""
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u")
    xdot = dynamics_expr(p, x, u)
    f = ca.Function("f", [x, u], [xdot])
    xn = rk4_expr(f, x, u, T, substeps)
    return ca.Function(prefix + "est_predict", [x, u],
                       [xn, ca.densify(ca.jacobian(xn, x).T), ca.densify(ca.jacobian(xn, u))],
                       ["x", "u"], ["xnext", "F_rowmajor", "G"])

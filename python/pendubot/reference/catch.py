"""The predictive catch check (switching.catch_steps > 0).

The enter box and the LQ-cost test are static: they admit states from which the
balancing law cannot hold the nonlinear plant (the falls 0.1-0.5 s after a catch,
campaign issue). Before a hand-over the check therefore simulates what would
happen: catch_steps samples of the *nominal nonlinear model* (eqs. 4-5, RK4 with
catch_substeps steps per sample, u held) under the balancing controller's
unconstrained law u = K (x - x*, eps), clipped to catch_torque times the torque
bounds (the rest is a reserve for the model's error) and rate-limited
from the last torque (the MPC's own fallback, and the MPC's answer wherever f = 0 is
feasible), the integrator started at 0 as at a hand-over. The catch is allowed when
every predicted state stays inside the exit box, shrunk by catch_box, and, if catch_cost > 0, the last
one's LQ cost x'Px is below catch_cost. A fixed number of model steps: the C step
(runtime_c/pdb_controller.c, catch_ok) stays bounded in time; it calls the generated
pdb_f, this file a numpy twin of it (tested against CasADi).
"""
from __future__ import annotations

import math

import numpy as np

from pendubot_codegen.config import Plant
from pendubot_codegen.design import Design
from pendubot_codegen.model import thetas

from pendubot.reference import supervisor
from pendubot.reference.angles import wrap_scalar


def model_f(x, u: float, p: Plant) -> list[float]:
    """xdot of the nominal model (model.dynamics_expr, viscous friction), in floats."""
    th1, th2, th3, th4, th5 = thetas(p)
    g, b1, b2 = p.g, p.b1, p.b2
    q1, dq1, q2, dq2 = x
    c2, s2 = math.cos(q2), math.sin(q2)
    c1, c12 = math.cos(q1), math.cos(q1 + q2)
    den = th1 * th2 - th3**2 * c2**2
    fr1_a, fr2_a = th2 * b1 * dq1, (th2 + th3 * c2) * b2 * dq2
    fr1_b, fr2_b = (th2 + th3 * c2) * b1 * dq1, (th1 + th2 + 2 * th3 * c2) * b2 * dq2
    w2 = (dq1 + dq2) ** 2
    ddq1 = (th2 * th3 * s2 * w2 + th3**2 * c2 * s2 * dq1**2
            - th2 * th4 * g * c1 + th3 * th5 * g * c2 * c12
            + th2 * u - fr1_a + fr2_a) / den
    ddq2 = (-th3 * (th2 + th3 * c2) * s2 * w2
            - (th1 + th3 * c2) * th3 * s2 * dq1**2
            + (th2 + th3 * c2) * (th4 * g * c1 - u)
            - (th1 + th3 * c2) * th5 * g * c12
            + fr1_b - fr2_b) / den
    return [dq1, ddq1, dq2, ddq2]


def rk4(x, u: float, p: Plant, h: float, substeps: int) -> list[float]:
    """substeps RK4 steps of model_f over h (the same arithmetic as catch_ok in C)."""
    z = list(x)
    dt = h / substeps
    for _ in range(substeps):
        k1 = model_f(z, u, p)
        k2 = model_f([z[i] + 0.5 * dt * k1[i] for i in range(4)], u, p)
        k3 = model_f([z[i] + 0.5 * dt * k2[i] for i in range(4)], u, p)
        k4 = model_f([z[i] + dt * k3[i] for i in range(4)], u, p)
        z = [z[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) for i in range(4)]
    return z


def predict(x, u_prev: float, design: Design) -> tuple[list[list[float]], list[float]]:
    """The predicted states (catch_steps + 1, from x) and torques of the check."""
    d = design
    cfg = d.config
    m, sw = cfg.mpc, cfg.switching
    K = np.asarray(d.K, float).ravel()
    lim = m.integral.limit
    z = [float(v) for v in x]
    eps = 0.0
    xs, us = [z], []
    for _ in range(sw.catch_steps):
        e = [wrap_scalar(z[0] - d.x_ref[0]), z[1], wrap_scalar(z[2] - d.x_ref[2]), z[3]]
        kx = 0.0
        for i in range(4):
            kx += K[i] * e[i]
        if d.integral:
            kx += K[4] * eps
            eps = min(lim, max(-lim, eps + e[0]))
        u = min(max(kx, sw.catch_torque * m.u_min), sw.catch_torque * m.u_max)
        u = min(max(u, u_prev + m.du_min), u_prev + m.du_max)
        u_prev = u
        z = rk4(z, u, cfg.plant, m.T, sw.catch_substeps)
        xs.append(z)
        us.append(u)
    return xs, us


def catch_ok(x, u_prev: float, design: Design) -> bool:
    """True when the predicted catch holds (always True with catch_steps = 0)."""
    sw = design.config.switching
    if sw.catch_steps <= 0:
        return True
    xs, _ = predict(x, u_prev, design)
    for z in xs[1:]:
        if not all(math.isfinite(v) for v in z):
            return False
        a, pd, w = supervisor.region(z, design.x_ref)
        b = sw.catch_box
        if not (a < b * sw.exit_q1 and pd < b * sw.exit_pendulum and w < b * sw.exit_dpendulum):
            return False
    if sw.catch_cost > 0:
        return supervisor.lq_cost(xs[-1], design.P[:4, :4], design.x_ref) < sw.catch_cost
    return True

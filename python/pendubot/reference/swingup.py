"""The energy swing-up law (eqs. 9-11) with the arm-swing limit.

u = sat_n(k_s (E0 + dE - E) sign(w c) - kp phi - kd dq1) with w = dq1 + dq2 the
pendulum's absolute rate, c the geometric factor of the energy rate, phi the arm's
deflection and dE = SwingUp.energy_target: a small surplus over the upright's energy,
so that the pendulum passes the top at a finite rate (about sqrt(2 dE / theta2))
instead of creeping towards it and falling short through the arm's friction.
Why E0 - E and not the paper's E - E0: for link 2 on the moving elbow, dE/dt = -theta3 cos(q2) w ddq1 + ...
(row 2 of eq. 3), and ddq1 grows with u; the paper's sign drains energy instead.
"relative" geometry uses c = -cos q2 = cos(theta_2a - phi), exact for that rate;
"paper" uses c = cos(theta_2a), equal only for a small arm deflection phi.
"""
from __future__ import annotations

import math

from pendubot_codegen.config import Plant, SwingUp
from pendubot_codegen.model import thetas

from pendubot.reference.angles import wrap_scalar

E0 = 0.0  # the upright pendulum has zero energy (eq. 10); see SwingUp.energy_target


def pendulum_energy(x, p: Plant, variant: str) -> float:
    """Numpy twin of model.pendulum_energy_expr (tested against it)."""
    _, th2, _, _, th5 = thetas(p)
    cos_th = math.sin(x[0] + x[2])
    w = x[1] + x[3]
    if variant == "paper":
        w0_sq = p.m2 * p.g * p.l2 / p.I2
        return p.m2 * p.g * p.l2 * (0.5 * w * w / w0_sq + cos_th - 1.0)
    return 0.5 * th2 * w * w + th5 * p.g * (cos_th - 1.0)


def _sign(v: float) -> float:
    return 1.0 if v > 0 else (-1.0 if v < 0 else 0.0)


def _sat(v: float, n: float) -> float:
    return max(-n, min(n, v))


def swingup_torque(x, p: Plant, s: SwingUp, q1_ref: float) -> float:
    """Torque of the swing-up law at measured state x = (q1, dq1, q2, dq2)."""
    E = pendulum_energy(x, p, s.energy)
    w = x[1] + x[3]
    if s.geometry == "relative":
        c = -math.cos(x[2])
    else:
        c = math.cos(x[0] + x[2] - math.pi / 2)
    phi = wrap_scalar(x[0] - q1_ref)
    u = _sat(s.k_s * (E0 + s.energy_target - E) * _sign(w * c)
             - s.arm_kp * phi - s.arm_kd * x[1], s.u_sat)
    # arm-swing limit: beyond it the law may only bring the arm back
    excess = abs(phi) - s.arm_limit
    if excess > 0 and u * phi >= 0:
        u = -_sign(phi) * min(s.u_sat, s.arm_gain * excess)
    return u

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

swingup.law = "regulated" keeps that energy feedback and adds (SurplusState):
  * an adaptive surplus s in [surplus_min, surplus_max], E_ref = energy_target + s.
    The energy E is the *model's*: on a rig with other parameters or more friction
    the pendulum stalls short of upright with E = E_ref (the model's energy at the
    top, 1/2 theta2 w^2, does not depend on the parameters, but its value along the
    swing does, and the friction drains what the law thinks is there). So s is
    learnt from what the pendulum does: at each turning point of its absolute rate
    w in the upper half but short of the enter box, s += surplus_step; at each pass
    through upright (the signed deflection changes sign) with |w| above the enter
    box's rate, s -= surplus_step (the energy is too high to catch: it would spin
    over the top). s is kept through balancing, so a re-catch after a fall starts
    from what was learnt; pdb_reset / Controller.reset zero it.
  * k_pump: the gain while E < E_ref (pumping in), k_s above it (braking): under
    friction the sign law settles where pumping and losses balance, short of
    E_ref by about the losses / k, and a saturated pump reaches E_ref sooner.
  * approach: within this deflection of upright the pump stops and an arm PD
    (approach_kp, approach_kd) brings the arm toward the centre for the catch.
  * centring_yield: the arm centring -kp phi - kd dq1 is scaled by
    1 - min(1, |pump| / u_sat): it acts only with the torque the pumping leaves.
"""
from __future__ import annotations

import math

from pendubot_codegen.config import Plant, SwingUp, Switching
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


class SurplusState:
    """The regulated law's memory: surplus (J), and the last step's pendulum rate
    and signed deflection from upright (valid after the first swing-up step)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.surplus = 0.0
        self.w_prev = 0.0
        self.d_prev = 0.0
        self.valid = False

    def update(self, x, s: SwingUp, sw: Switching, p: Plant, x_ref) -> float:
        """One swing-up step's adaptation (before the torque); returns the surplus."""
        w = x[1] + x[3]
        d = wrap_scalar(x[0] + x[2] - (x_ref[0] + x_ref[2]))   # signed pendulum deflection
        if self.valid:
            if self.w_prev * w < 0 and sw.enter_pendulum <= abs(d) < s.surplus_window:
                inc = s.surplus_step
                if s.surplus_gain > 0:
                    missing = (s.energy_target + self.surplus) - pendulum_energy(x, p, s.energy)
                    inc += s.surplus_gain * max(0.0, missing)
                self.surplus = min(s.surplus_max, self.surplus + inc)
            elif (self.d_prev * d < 0 and abs(d) < math.pi / 2
                  and abs(w) >= sw.enter_dpendulum):
                self.surplus = max(s.surplus_min, self.surplus - s.surplus_step)
        self.w_prev, self.d_prev, self.valid = w, d, True
        return self.surplus


def swingup_torque(x, p: Plant, s: SwingUp, x_ref, surplus: float = 0.0) -> float:
    """Torque of the swing-up law at measured state x = (q1, dq1, q2, dq2);
    surplus: the regulated law's learnt surplus (ignored by the paper's law)."""
    E = pendulum_energy(x, p, s.energy)
    w = x[1] + x[3]
    if s.geometry == "relative":
        c = -math.cos(x[2])
    else:
        c = math.cos(x[0] + x[2] - (x_ref[0] + x_ref[2]))
    phi = wrap_scalar(x[0] - x_ref[0])
    if s.law == "paper":   # exactly today's expression (its rounding too)
        u = _sat(s.k_s * (E0 + s.energy_target - E) * _sign(w * c)
                 - s.arm_kp * phi - s.arm_kd * x[1], s.u_sat)
    else:
        centring = -s.arm_kp * phi - s.arm_kd * x[1]
        err = E0 + s.energy_target + surplus - E
        k = s.k_pump if (s.k_pump > 0 and err > 0) else s.k_s
        pump = k * err * _sign(w * c)
        if s.centring_yield:
            centring *= 1.0 - min(1.0, abs(pump) / s.u_sat)
        u = _sat(pump + centring, s.u_sat)
        if s.approach > 0 and abs(wrap_scalar(x[0] + x[2] - (x_ref[0] + x_ref[2]))) < s.approach:
            u = _sat(-s.approach_kp * phi - s.approach_kd * x[1], s.u_sat)
    # arm-swing limit: beyond it the law may only bring the arm back
    excess = abs(phi) - s.arm_limit
    if excess > 0 and u * phi >= 0:
        u = -_sign(phi) * min(s.u_sat, s.arm_gain * excess)
    return u

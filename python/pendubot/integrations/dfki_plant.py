"""DFKI's double pendulum as their simulator integrates it, in their convention.

The RealAIGym leaderboards score a controller on `DoublePendulumPlant` (double_pendulum/
model/plant.py, formulas "UnderactuatedLecture") stepped by `Simulator.runge_integrator`
(simulation/simulation.py). This module is that plant written out again in scalars, so
that our benchmarks run their plant, not our CasADi model of it (their Coulomb friction
`cf atan(100 dq)`, motor inertia `Ir` through the gear ratio `gr`, and parameter sweeps
with I about the joint axes fixed while m r changes, which our Plant cannot all hold):

    M(q) ddq + C(q, dq) dq = G(q) + B tau - F(dq)
    M = [[I1 + I2 + m2 l1^2 + 2 m2 l1 r2 c2 + gr^2 Ir + Ir,  I2 + m2 l1 r2 c2 - gr Ir],
         [I2 + m2 l1 r2 c2 - gr Ir,                         I2 + gr^2 Ir]]
    C = [[-2 h dq2, -h dq2], [h dq1, 0]],   h = m2 l1 r2 sin q2
    G = [-m1 g r1 sin q1 - m2 g (l1 sin q1 + r2 sin(q1 + q2)),  -m2 g r2 sin(q1 + q2)]
    F = [b1 dq1 + cf1 atan(100 dq1),  b2 dq2 + cf2 atan(100 dq2)]

State [q1, q2, dq1, dq2]: q1 absolute from hanging, counter-clockwise; q2 relative to
link 1; I1, I2 about the joint axes. B follows their torque limits: a joint whose limit
is 0 is not actuated (their pendubot: tl = [6, 0], B = diag(1, 0)), so a torque on it,
a perturbation pulse included, does nothing, as in their simulator.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from pendubot_codegen.config import ConfigError

#: their model_parameters.yml keys (tl1, tl2: the torque limits)
FIELDS = ("m1", "m2", "l1", "l2", "r1", "r2", "I1", "I2", "b1", "b2", "cf1", "cf2",
          "Ir", "gr", "g", "tl1", "tl2")


@dataclass(frozen=True)
class DfkiPlant:
    """One plant of theirs (SI units; I about the joint axes)."""
    m1: float
    m2: float
    l1: float
    l2: float
    r1: float
    r2: float
    I1: float
    I2: float
    b1: float = 0.0
    b2: float = 0.0
    cf1: float = 0.0
    cf2: float = 0.0
    Ir: float = 0.0
    gr: float = 6.0
    g: float = 9.81
    tl1: float = 6.0
    tl2: float = 0.0

    def __post_init__(self):
        for k in FIELDS:
            v = getattr(self, k)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"{k} = {v!r}: must be a finite number")
        for k in ("m1", "m2", "l1", "l2", "I1", "I2"):
            if getattr(self, k) <= 0:
                raise ConfigError(f"{k} = {getattr(self, k)!r}: must be > 0")
        for k in ("Ir", "tl1", "tl2"):
            if getattr(self, k) < 0:
                raise ConfigError(f"{k} = {getattr(self, k)!r}: must be >= 0")
        if self.tl1 == 0 and self.tl2 == 0:
            raise ConfigError("tl1 = tl2 = 0: no joint is actuated")

    @classmethod
    def from_parameters(cls, params: dict, **changes) -> "DfkiPlant":
        """Their parameter dict (dfki.parse_parameters), missing friction, Ir and limits as
        their defaults above; `changes` override (e.g. the leaderboards' zeroed friction)."""
        known = {k: float(params[k]) for k in FIELDS if k in params}
        for k in ("m1", "m2", "l1", "l2", "r1", "r2", "I1", "I2"):
            if k not in known:
                raise ConfigError(f"{k}: missing from the DFKI parameters")
        known.update(changes)
        return cls(**known)

    def with_(self, **changes) -> "DfkiPlant":
        return replace(self, **changes)

    @property
    def actuated(self) -> tuple[float, float]:
        """B's diagonal: their plant.py's choice from the torque limits."""
        if self.tl1 == 0:
            return (0.0, 1.0)
        if self.tl2 == 0:
            return (1.0, 0.0)
        return (1.0, 1.0)


def rhs(p: DfkiPlant, x, tau1: float, tau2: float) -> tuple[float, float, float, float]:
    """dx/dt = [dq1, dq2, ddq1, ddq2] of their forward_dynamics (the formulas above)."""
    q1, q2, dq1, dq2 = x
    c2, s2 = math.cos(q2), math.sin(q2)
    a = p.m2 * p.l1 * p.r2 * c2
    rot = p.gr * p.gr * p.Ir
    m00 = p.I1 + p.I2 + p.m2 * p.l1 * p.l1 + 2.0 * a + rot + p.Ir
    m01 = p.I2 + a - p.gr * p.Ir
    m11 = p.I2 + rot
    h = p.m2 * p.l1 * p.r2 * s2
    g0, g1 = gravity_vector(p, q1, q2)
    b0, b1 = p.actuated
    f0 = p.b1 * dq1 + p.cf1 * math.atan(100.0 * dq1)
    f1 = p.b2 * dq2 + p.cf2 * math.atan(100.0 * dq2)
    # force = G + B tau - C dq - F
    r0 = g0 + b0 * tau1 - (-2.0 * h * dq2 * dq1 - h * dq2 * dq2) - f0
    r1 = g1 + b1 * tau2 - (h * dq1 * dq1) - f1
    det = m00 * m11 - m01 * m01
    return (dq1, dq2, (m11 * r0 - m01 * r1) / det, (m00 * r1 - m01 * r0) / det)


def rk4_step(p: DfkiPlant, x, tau1: float, tau2: float, dt: float) -> tuple:
    """One step of their Simulator.runge_integrator (the torque held over dt)."""
    k1 = rhs(p, x, tau1, tau2)
    k2 = rhs(p, [x[i] + 0.5 * dt * k1[i] for i in range(4)], tau1, tau2)
    k3 = rhs(p, [x[i] + 0.5 * dt * k2[i] for i in range(4)], tau1, tau2)
    k4 = rhs(p, [x[i] + dt * k3[i] for i in range(4)], tau1, tau2)
    return tuple(x[i] + dt * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]) / 6.0 for i in range(4))


def ee_height(p: DfkiPlant, q1: float, q2: float) -> float:
    """The end effector's height above the shoulder (their forward_kinematics' y)."""
    return -p.l1 * math.cos(q1) - p.l2 * math.cos(q1 + q2)


def gravity_vector(p: DfkiPlant, q1: float, q2: float) -> tuple[float, float]:
    """Their G(q) (the v3 reset's gravity compensation is -B G)."""
    s1, s12 = math.sin(q1), math.sin(q1 + q2)
    return (-p.m1 * p.g * p.r1 * s1 - p.m2 * p.g * (p.l1 * s1 + p.r2 * s12),
            -p.m2 * p.g * p.r2 * s12)

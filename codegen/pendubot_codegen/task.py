"""The task as data: the equilibrium the controller swings up to and balances (Fig. 2).

Everything the design and the runtime need of the chosen equilibrium is computed
here from its state, never from its name: x_ref and u_ref = 0 (at every equilibrium
with both links vertical the gravity torques of eq. 3 vanish, paper-notes), the
pendulum's absolute angle q1* + q2* (from the horizontal, like q1), whether the
pendulum stands up there, and the plan's target angles (x_ref itself, its angles
moved by whole turns so that the swing-up turns the links the least).

State order (q1, dq1, q2, dq2): q1 the arm from the horizontal, q2 the pendulum
relative to the arm.
"""
from __future__ import annotations

import math

import numpy as np

#: The four equilibria of Fig. 2 (at u = 0).
EQUILIBRIA = {
    "down-down": (-np.pi / 2, 0.0, 0.0, 0.0),
    "mid": (-np.pi / 2, 0.0, np.pi, 0.0),       # down-up: the paper's, the default
    "up-down": (np.pi / 2, 0.0, np.pi, 0.0),
    "up-up": (np.pi / 2, 0.0, 0.0, 0.0),
}
#: Where a swing-up starts: both links hanging at rest.
START = "down-down"
DEFAULT = "mid"


def x_ref(name: str) -> np.ndarray:
    """The equilibrium's state x* (4); u* = 0 at each."""
    return np.array(EQUILIBRIA[name], float)


def pendulum_angle(x) -> float:
    """The pendulum's absolute angle q1 + q2 from the horizontal (pi/2: upright)."""
    return float(x[0] + x[2])


def pendulum_up(x) -> bool:
    """Whether the pendulum stands up at x (its centre of mass above the elbow)."""
    return math.sin(pendulum_angle(x)) > 0.0


def _turns(target: float, start: float) -> int:
    """k with target + 2 pi k nearest to start; exactly half a turn either way: k = 0."""
    d = (start - target) / (2 * math.pi)
    return 0 if abs(abs(d) - 0.5) < 1e-9 else round(d)


def plan_target(x0, xr) -> np.ndarray:
    """The swing-up plan's end: x_ref with the arm angle and the pendulum's absolute
    angle each moved by whole turns to the nearest of x0's (half a turn either way:
    x_ref's own). The same state; e.g. up-down is reached with the pendulum hanging
    throughout (q2 = -pi) rather than turned over once (q2 = pi). For mid and up-up
    it is x_ref exactly."""
    x0, out = np.asarray(x0, float), np.array(xr, float)
    k_arm = _turns(out[0], x0[0])
    k_pend = _turns(pendulum_angle(out), pendulum_angle(x0))
    if k_arm:
        out[0] += 2 * math.pi * k_arm
    if k_pend != k_arm:
        out[2] += 2 * math.pi * (k_pend - k_arm)
    return out

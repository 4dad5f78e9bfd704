"""The disturbance observer's numbers (config.Compensation): its gain and direction.

With the linearized, discretized model (eqs. 7-8) x_k = Ad x_k-1 + Bd (u_k-1 + d),
a torque disturbance d acting where the motor does is seen in the one-step residual
r_k = x_k - Ad x_k-1 - Bd u_k-1 = Bd d + (noise, model error); its least-squares
value is d = Bd' r_k / Bd'Bd. The observer low-passes it: d_hat += g (d - d_hat),
g = 1 - exp(-T / tau), the exact discretization of a first-order lag of time
constant tau.
"""
from __future__ import annotations

import math

import numpy as np

from .config import Config


def observer_gain(cfg: Config) -> float:
    """g of the low-pass (0 when the observer is off)."""
    tau = cfg.compensation.observer_tau
    return 0.0 if tau <= 0 else 1.0 - math.exp(-cfg.mpc.T / tau)


def observer_direction(design) -> np.ndarray:
    """Bd / Bd'Bd: the row that maps a residual to its least-squares torque."""
    b = np.asarray(design.Bd, float).reshape(4)
    return b / float(b @ b)


def intent_gain(cfg: Config) -> float:
    """The gain of the low-pass on the law's torque before the Coulomb feedforward's
    smooth sign (1: none, the torque itself)."""
    tau = cfg.compensation.coulomb_intent_tau
    return 1.0 if tau <= 0 else 1.0 - math.exp(-cfg.mpc.T / tau)


def coulomb_feedforward(cfg: Config) -> bool:
    """Whether the Coulomb feedforward runs: a configured friction or its estimate."""
    c = cfg.compensation
    return c.coulomb1 > 0 or c.coulomb_gain > 0

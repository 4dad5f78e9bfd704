"""Angle helpers shared by the controller and the metrics."""
from __future__ import annotations

import math

import numpy as np


def wrap(a):
    """Wrap an angle (or array) to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def wrap_scalar(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def deviation(x, x_ref) -> np.ndarray:
    """x - x* with both angles wrapped: the balancing controller's state."""
    e = np.asarray(x, float) - np.asarray(x_ref, float)
    e[0] = wrap_scalar(e[0])
    e[2] = wrap_scalar(e[2])
    return e

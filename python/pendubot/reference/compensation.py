"""Friction and offset compensation while balancing (config.Compensation), the numpy
twin of comp_torque in runtime_c/pdb_controller.c.

The disturbance observer (pendubot_codegen.compensation): at each balancing step
after the first, the residual of the linearized model over the last sample gives a
torque d = dir'(e_k - Ad e_k-1 - Bd u_k-1) (e the wrapped deviation, u the torque
applied, compensation included), clipped to +-limit, low-passed into d_hat (clipped
too). The compensation is ff - d_hat, ff = coulomb1 tanh(dq1 / coulomb_width) the
configured feedforward. The controller adds it to the MPC's torque and hands the MPC
u_prev - compensation, so the torque's rate bound holds for the sum.

In the angle step the observer runs on the estimator's state. With the EKF's own
disturbance state (estimator.disturbance_noise > 0) that state is unbiased, and this
low-passed residual on it measured best on the rig (98.5 %, against 95.8 % taking the
EKF's d itself, low-passed the same: docs/controller.md).
"""
from __future__ import annotations

import math

import numpy as np

from pendubot_codegen.compensation import observer_direction, observer_gain
from pendubot_codegen.design import Design


def enabled(design: Design) -> bool:
    c = design.config.compensation
    return c.observer_tau > 0 or c.coulomb1 > 0


class Compensator:
    def __init__(self, design: Design) -> None:
        self.cfg = design.config.compensation
        self.g = observer_gain(design.config)
        self.dir = [float(v) for v in observer_direction(design)]
        self.Ad = np.asarray(design.Ad, float).tolist()
        self.Bd = [float(v) for v in np.asarray(design.Bd, float).reshape(4)]
        self.reset()

    def reset(self) -> None:
        """At a hand-over (and a reset): no estimate, no last state."""
        self.d_hat = 0.0
        self.e_prev = [0.0] * 4
        self.valid = False

    def invalidate(self) -> None:
        """A step without a state (non-finite measurement): the next has no residual."""
        self.valid = False

    def update(self, e, u_prev: float) -> float:
        """The compensation torque of this balancing step at deviation e (4 values)."""
        c = self.cfg
        e = [float(v) for v in e[:4]]
        if self.g > 0:
            if self.valid:
                lim = c.observer_limit
                d = 0.0
                for i in range(4):
                    pred = self.Bd[i] * u_prev
                    for j in range(4):
                        pred += self.Ad[i][j] * self.e_prev[j]
                    d += self.dir[i] * (e[i] - pred)
                d = min(lim, max(-lim, d))
                self.d_hat = min(lim, max(-lim, self.d_hat + self.g * (d - self.d_hat)))
            self.e_prev = e
            self.valid = True
        ff = c.coulomb1 * math.tanh(e[1] / c.coulomb_width) if c.coulomb1 > 0 else 0.0
        return ff - self.d_hat

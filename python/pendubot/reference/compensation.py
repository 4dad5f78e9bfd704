"""Friction and offset compensation while balancing (config.Compensation), the numpy
twin of comp_torque in runtime_c/pdb_controller.c.

At each balancing step after the first, the residual of the linearized model over
the last sample gives a torque r = dir'(e_k - Ad e_k-1 - Bd u_k-1) (e the wrapped
deviation, u the torque applied, compensation included), clipped to +-limit.

- The disturbance observer low-passes r into d_hat (clipped too): the offset and the
  model's error at the equilibrium.
- The arm's Coulomb friction c: with coulomb_gain > 0, a joint least-mean-squares fit
  of r = a - c s, s = tanh(dq1_mid / coulomb_width) the smooth sign of the arm's mean
  rate over the sample, a stepping with the observer's gain and c with coulomb_gain,
  c clipped to [0, coulomb_max]. a is the fit's own offset: d_hat stays the lumped
  low-pass, which measured better than taking the friction out of it.

The compensation is c tanh(u_lq / coulomb_intent) - d_hat, u_lq = K e the
unconstrained balancing law on the MPC's state e (the deviation, then the integrator),
low-passed with coulomb_intent_tau (from 0 at each hand-over) when that is > 0: the
feedforward pushes where the law asks the arm to go, so the arm breaks away before it
has moved (a feedforward on the measured rate waits
for motion while the pendulum falls, and the integrator hunts: docs/controller.md).
The controller adds it to the MPC's torque and hands the MPC u_prev - compensation,
so the torque's rate bound holds for the sum.

In the angle step the observer runs on the estimator's state (with the EKF's own
disturbance state, estimator.disturbance_noise > 0, that state is unbiased).
"""
from __future__ import annotations

import math

import numpy as np

from pendubot_codegen.compensation import (coulomb_feedforward, intent_gain, observer_direction,
                                           observer_gain)
from pendubot_codegen.design import Design


def enabled(design: Design) -> bool:
    return design.config.compensation.observer_tau > 0 or coulomb_feedforward(design.config)


class Compensator:
    def __init__(self, design: Design) -> None:
        self.cfg = design.config.compensation
        self.g = observer_gain(design.config)
        self.dir = [float(v) for v in observer_direction(design)]
        self.Ad = np.asarray(design.Ad, float).tolist()
        self.Bd = [float(v) for v in np.asarray(design.Bd, float).reshape(4)]
        self.K = [float(v) for v in np.asarray(design.K, float).reshape(-1)]
        self.feedforward = coulomb_feedforward(design.config)
        self.gi = intent_gain(design.config)
        self.filter_intent = self.cfg.coulomb_intent_tau > 0
        self.forget()

    def forget(self) -> None:
        """At a reset: the friction estimate starts again from the configured value."""
        self.coulomb = self.cfg.coulomb1
        self.reset()

    def reset(self) -> None:
        """At a hand-over (and a reset): no estimate of the offset, no last state. The
        friction estimate is the rig's and is kept."""
        self.d_hat = 0.0
        self.fit_offset = 0.0
        self.intent = 0.0
        self.e_prev = [0.0] * 4
        self.valid = False

    def invalidate(self) -> None:
        """A step without a state (non-finite measurement): the next has no residual."""
        self.valid = False

    def update(self, e, u_prev: float) -> float:
        """The compensation torque of this balancing step at the MPC's state e (the
        deviation, then the integrator if any)."""
        c = self.cfg
        e = [float(v) for v in e]
        if len(e) != len(self.K):
            raise ValueError(f"e has {len(e)} entries, expected {len(self.K)}: the MPC state "
                             "(the deviation, then the integrator if any)")
        if self.g > 0:
            if self.valid:
                lim = c.observer_limit
                r = 0.0
                for i in range(4):
                    pred = self.Bd[i] * u_prev
                    for j in range(4):
                        pred += self.Ad[i][j] * self.e_prev[j]
                    r += self.dir[i] * (e[i] - pred)
                finite = math.isfinite(r)   # states near overflow: no update, as in C
                r = min(lim, max(-lim, r))
                if finite:
                    self.d_hat = min(lim, max(-lim, self.d_hat + self.g * (r - self.d_hat)))
                    if c.coulomb_gain > 0:
                        s = math.tanh(0.5 * (e[1] + self.e_prev[1]) / c.coulomb_width)
                        err = r - (self.fit_offset - self.coulomb * s)
                        self.fit_offset = min(lim, max(-lim, self.fit_offset + self.g * err))
                        self.coulomb = min(c.coulomb_max,
                                           max(0.0, self.coulomb - c.coulomb_gain * s * err))
            self.e_prev = e[:4]
            self.valid = True
        ff = 0.0
        if self.feedforward:
            u_lq = 0.0
            for i in range(len(self.K)):
                u_lq += self.K[i] * e[i]
            # the law's torque on an estimator's state carries its noise: low-passed, the
            # sign flips less (the first step after a hand-over starts from 0)
            self.intent = self.intent + self.gi * (u_lq - self.intent) if self.filter_intent else u_lq
            if self.coulomb > 0:
                ff = self.coulomb * math.tanh(self.intent / c.coulomb_intent)
        return ff - self.d_hat

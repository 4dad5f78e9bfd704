"""The angle step's filter data: the steady-state Kalman gain of the linearized model.

The rig measures y = (q1, q2) (Section 4: y = C x, C = [[1,0,0,0],[0,0,1,0]]). The
filter of kind "kf" runs, in balancing, on the deviation model of eq. (8),
    e_{k+1} = Ad e_k + Bd u_k + w,   y_k - y* = C e_k + v,
with w ~ N(0, diag(process_noise^2)), v ~ N(0, diag(angle_noise^2)). Its gain is
the stationary one: P the prior covariance from the filter DARE
    P = Ad P Ad' - Ad P C' (C P C' + R)^-1 C P Ad' + Q,
and L = P C' (C P C' + R)^-1 (measurement update e+ = e- + L (y - y* - C e-)).
"""
from __future__ import annotations

import numpy as np
import scipy.linalg

from .compensation import coulomb_feedforward

C_ANGLES = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])


def noise_covariances(cfg) -> tuple[np.ndarray, np.ndarray]:
    e = cfg.estimator
    return (np.diag(np.square(e.process_noise.v)), np.diag(np.square(e.angle_noise.v)))


def kalman_gain(Ad: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(L 4x2, prior covariance P 4x4) of the stationary filter for (Ad, C_ANGLES)."""
    P = scipy.linalg.solve_discrete_are(Ad.T, C_ANGLES.T, Q, R)
    P = 0.5 * (P + P.T)
    S = C_ANGLES @ P @ C_ANGLES.T + R
    L = np.linalg.solve(S, C_ANGLES @ P).T
    return L, P


def ekf_covariances(cfg) -> tuple[np.ndarray, np.ndarray]:
    """(Q, P0) of the EKF's state: (q1, dq1, q2, dq2) and, with disturbance_noise > 0, the
    torque disturbance d (a random walk: variance disturbance_noise^2 per sample, initial
    disturbance_initial^2). P0 of the state: the angles' noise, 1 for the rates."""
    e = cfg.estimator
    Q, R = noise_covariances(cfg)
    p0 = [R[0, 0], 1.0, R[1, 1], 1.0]
    if e.disturbance_noise > 0:
        Q = np.block([[Q, np.zeros((4, 1))], [np.zeros((1, 4)), np.array([[e.disturbance_noise ** 2]])]])
        p0.append(e.disturbance_initial ** 2)
    return Q, np.diag(p0)


def coulomb_width(cfg) -> float:
    """The width (rad/s) of the arm's Coulomb friction in the EKF's model
    (estimator.coulomb_width), 0 where it has no effect: another kind of estimator, or no
    Coulomb friction in [compensation] (coulomb1 and coulomb_gain 0) to take c from. So a
    configuration may switch its estimator's kind, or its compensation off, alone."""
    e = cfg.estimator
    return e.coulomb_width if e.kind == "ekf" and coulomb_feedforward(cfg) else 0.0


def coulomb_model(cfg) -> str:
    """How the EKF's model steps the arm's Coulomb friction: "none" where it has none (as
    coulomb_width), else estimator.coulomb_model ("smooth": the width's tanh; "stick":
    velocity stepping, the sample's friction stopping the arm when at most c can)."""
    e = cfg.estimator
    if e.kind != "ekf" or not coulomb_feedforward(cfg):
        return "none"
    if e.coulomb_model == "stick":
        return "stick"
    return "smooth" if e.coulomb_width > 0 else "none"


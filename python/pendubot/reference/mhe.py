"""The moving-horizon estimator of [estimator] kind = "mhe" (docs/estimator.md).

The window holds the nodes z_0 .. z_L (L <= M = mhe_window intervals; z = (q1, dq1, q2,
dq2) and, with disturbance_noise > 0, the torque disturbance d), the torques u_0 ..
u_L-1 applied between them and the measured angles y_j at each node (or none: a
missing sample, the gate's or a non-finite one). It minimizes

    |z_0 - zbar|^2_P^-1 + sum_j |wrap(y_j - C z_j)|^2_R^-1 + sum_j |z_j+1 - f(z_j, u_j)|^2_Q_j^-1

with f the EKF's model step (model.estimator_step_function: `substeps` RK4 steps with
u + d, d a random walk), R = diag(angle_noise^2), Q_j = diag(process_noise^2,
disturbance_noise^2) with the rates' entries inflated by a Huber weight (below), and the
arrival cost (zbar, P) the prior of z_0.

One Gauss-Newton iteration a sample (the real-time iteration; mhe_iterations more):
linearized at the window's current nodes, f(z_j + dz_j) ~ f(z_j) + A_j dz_j, the step
dz is the linear least-squares problem of a Kalman smoother for the "state" dz:
prior dz_0 ~ (zbar - z_0, P), dynamics dz_j+1 = A_j dz_j + a_j + w_j with the defects
a_j = f(z_j, u_j) - z_j+1, measurements wrap(y_j - C z_j) = C dz_j + v_j. It is solved
exactly by a forward Kalman filter and a Rauch-Tung-Striebel backward pass: O(M n^3),
fixed work (`gn_step`). Without the Huber weights, on a linear model the step is the
exact minimizer, and with the arrival cost below the window's last node is the Kalman
filter's estimate (tested).

The arrival cost is updated each time a node leaves the window (`arrival_update`): the
EKF's update of (zbar, P) with that node's angles, then its prediction through the
leaving interval, linearized at the window's (smoothed) node: zbar <- f(z_0, u_0) +
A_0 (zbar+ - z_0), P <- A_0 P+ A_0' + Q_0. That is the filter's own recursion, run on
the samples before the window.

The Huber weights (mhe_huber = c > 0 stds; 0: plain least squares): the rates' process
noise residuals w_j = z_j+1 - f(z_j, u_j) of the current iterate that exceed c of their
std get their variance inflated by |w| / (c std): iteratively reweighted least squares,
whose fixed point is the Huber estimate (quadratic to c stds, linear beyond). A kick is
such a residual: one interval's rate jump that the quadratic penalty spreads over the
window and the Huber penalty lets the fit put where it happened.

`MovingHorizon` is the state that AngleEstimator (estimator.py) keeps for kind "mhe" in
place of the EKF's (x, P); `start`, `measure`, `predict` take the places of the
EKF's start, update and prediction, so the delay, the gate and the branch of the angles
work as for the EKF. The pure functions are what the tests check against independent
truths (finite differences, the Kalman filter, IPOPT).
"""
from __future__ import annotations

import math

import numpy as np

from pendubot.reference.estimator import _wrap   # the EKF's innovation wrap, bit for bit

MEASURED = (0, 2)      # the angles' entries of z
RATES = (1, 3)         # the entries with Huber weights
STATUS_OK, STATUS_NOT_PD, STATUS_NONFINITE = 0, 1, 2   # runtime_c/pdb_mhe.h's pdb_mhe_status_t


def model_step(predict_fn, n: int):
    """(z, u) -> (z_next, A = d z_next / d z): the EKF's step (estimator_step_function), with
    the disturbance d = z[4] a random walk added to the torque when n = 5."""
    def step(z, u):
        if n == 5:
            xn, F, G = predict_fn(z[:4], u + z[4])
            A = np.eye(5)
            A[:4, :4] = np.asarray(F).reshape(4, 4).T   # the generated function gives it row-major
            A[:4, 4] = np.asarray(G).reshape(4)
            return np.append(np.asarray(xn).reshape(4), z[4]), A
        xn, F, _ = predict_fn(z, u)
        return np.asarray(xn).reshape(4), np.asarray(F).reshape(4, 4).T
    return step


def huber_variances(q: np.ndarray, w: np.ndarray, c: float) -> np.ndarray:
    """The process noise variances of one interval, its rates' entries inflated where the
    residual w exceeds c stds: q_i max(1, |w_i| / (c sqrt(q_i))). c = 0: q as it is."""
    q = np.array(q, float)
    if c > 0:
        for i in RATES:
            if q[i] > 0:
                s = abs(w[i]) / (c * math.sqrt(q[i]))
                if s > 1.0:
                    q[i] *= s
    return q


def _update(m, S, e, R):
    """Kalman update of (m, S) with the angles' residual e = C m + v, v ~ N(0, diag R)."""
    s00, s01 = S[0, 0] + R[0], S[0, 2]
    s10, s11 = S[2, 0], S[2, 2] + R[1]
    det = s00 * s11 - s01 * s10
    inv = np.array([[s11 / det, -s01 / det], [-s10 / det, s00 / det]])
    K = S[:, MEASURED] @ inv
    nu = np.array([e[0] - m[0], e[1] - m[2]])
    m = m + K @ nu
    S = S - K @ S[MEASURED, :]
    return m, 0.5 * (S + S.T)


def evaluate(X, U, step):
    """The model at the window's nodes: (defects a_j = f(z_j, u_j) - z_j+1, Jacobians A_j)."""
    a, A = [], []
    for j in range(len(U)):
        zn, Aj = step(X[j], U[j])
        a.append(zn - X[j + 1])
        A.append(Aj)
    return a, A


def gn_step(X, U, Y, zbar, P, a, A, Qs, R) -> np.ndarray:
    """The Gauss-Newton step dz (L+1 x n) of the window's least squares at the nodes X,
    given the defects a_j and Jacobians A_j there (`evaluate`), the intervals' process
    noise variances Qs (L x n) and the angles' R (2): a Kalman filter forward, a
    Rauch-Tung-Striebel pass backward (the module docstring)."""
    L1 = len(X)
    mf, Sf, mp, Sp = [None] * L1, [None] * L1, [None] * L1, [None] * L1
    m = np.asarray(zbar, float) - X[0]
    S = np.array(P, float)
    for j in range(L1):
        if Y[j] is not None:
            e = (_wrap(Y[j][0] - X[j][0]), _wrap(Y[j][1] - X[j][2]))
            m, S = _update(m, S, e, R)
        mf[j], Sf[j] = m, S
        if j < L1 - 1:
            m = A[j] @ m + a[j]
            S = A[j] @ S @ A[j].T + np.diag(Qs[j])
            S = 0.5 * (S + S.T)
            mp[j + 1], Sp[j + 1] = m, S
    dz = np.empty((L1, len(m)))
    dz[-1] = mf[-1]
    for j in range(L1 - 2, -1, -1):
        # G = Sf A' Sp^-1 by a Cholesky solve of Sp G' = A Sf
        c = np.linalg.cholesky(Sp[j + 1])
        Gt = np.linalg.solve(c.T, np.linalg.solve(c, A[j] @ Sf[j]))
        dz[j] = mf[j] + Gt.T @ (dz[j + 1] - mp[j + 1])
    return dz


def arrival_update(zbar, P, z0, u0, y0, step, q0, R):
    """(zbar, P) of the node after z_0 once z_0 leaves the window: the update with its
    angles y0 (None: missing), the prediction linearized at the window's z_0 with the
    interval's variances q0."""
    m, S = np.asarray(zbar, float), np.array(P, float)
    if y0 is not None:
        m, S = _update(m, S, (m[0] + _wrap(y0[0] - m[0]), m[2] + _wrap(y0[1] - m[2])), R)
    zn, A = step(z0, u0)
    m = zn + A @ (m - z0)
    S = A @ S @ A.T + np.diag(q0)
    return m, 0.5 * (S + S.T)


def window_cost(X, U, Y, zbar, P, step, Qs, R) -> float:
    """The least-squares cost of the window (the module docstring), with variances Qs."""
    r = np.asarray(X[0], float) - zbar
    cost = float(r @ np.linalg.solve(P, r))
    for j in range(len(X)):
        if Y[j] is not None:
            cost += _wrap(Y[j][0] - X[j][0]) ** 2 / R[0] + _wrap(Y[j][1] - X[j][2]) ** 2 / R[1]
        if j < len(U):
            w = X[j + 1] - step(X[j], U[j])[0]
            cost += float(np.sum(w * w / Qs[j]))
    return cost


class MovingHorizon:
    """The window and its arrival cost (the module docstring). q: the process noise
    variances (n), R: the angles' (2), M: the window's intervals."""

    def __init__(self, step, q, R, M: int, iterations: int = 1, huber: float = 0.0):
        self.step, self.q, self.R = step, np.asarray(q, float), np.asarray(R, float)
        self.M, self.iterations, self.huber = int(M), int(iterations), float(huber)
        self.X = []
        self.status = STATUS_OK

    def start(self, z, P0) -> None:
        """A window of one node z (no measurement: z holds it), the arrival cost (z, P0)."""
        self.X = [np.asarray(z, float).copy()]
        self.U, self.Y = [], [None]
        self.zbar, self.P = self.X[0].copy(), np.array(P0, float)

    @property
    def z(self) -> np.ndarray:
        return self.X[-1]

    def variances(self, a) -> list:
        return [huber_variances(self.q, -aj, self.huber) for aj in a]

    def iterate(self) -> int:
        """One Gauss-Newton iteration; the nodes move only by a finite step. Returns the
        status (pdb_mhe.h's): 0 ok, 1 a covariance not positive definite, 2 not finite."""
        a, A = evaluate(self.X, self.U, self.step)
        try:
            dz = gn_step(self.X, self.U, self.Y, self.zbar, self.P, a, A, self.variances(a), self.R)
        except np.linalg.LinAlgError:
            return STATUS_NOT_PD
        if not np.all(np.isfinite(dz)):
            return STATUS_NONFINITE
        self.X = [x + d for x, d in zip(self.X, dz)]
        return STATUS_OK

    def measure(self, y) -> np.ndarray:
        """The last node's angles y (None: a missing sample), then the iterations; the
        window moved by whole turns onto the measurement's branch."""
        self.Y[-1] = None if y is None else (float(y[0]), float(y[1]))
        self.status = STATUS_OK
        for _ in range(self.iterations):
            st = self.iterate()
            if st != STATUS_OK:
                self.status = st
        if y is not None:
            for i, k in enumerate(MEASURED):
                if abs(self.X[-1][k] - y[i]) >= math.pi:
                    s = 2.0 * math.pi * math.floor((y[i] - self.X[-1][k]) / (2.0 * math.pi) + 0.5)
                    for x in self.X:
                        x[k] += s
                    self.zbar[k] += s
        return self.X[-1]

    def predict(self, u: float) -> np.ndarray:
        """A new node f(z_L, u); beyond M intervals the first leaves, into the arrival cost."""
        zn, _ = self.step(self.X[-1], u)
        self.X.append(zn)
        self.U.append(float(u))
        self.Y.append(None)
        if len(self.U) > self.M:
            zn0, _ = self.step(self.X[0], self.U[0])
            q0 = huber_variances(self.q, self.X[1] - zn0, self.huber)
            self.zbar, self.P = arrival_update(self.zbar, self.P, self.X[0], self.U[0], self.Y[0],
                                               self.step, q0, self.R)
            del self.X[0], self.U[0], self.Y[0]
        return self.X[-1]

"""The angle step's state estimate from the two measured angles (the rig's y = (q1, q2)).

Reference of runtime_c/pdb_estimator.c, operation for operation. Three kinds
(config [estimator]):
  difference  rates by backward difference of the angles (over the samples since the
              last finite pair), angles as measured
  kf          that in swing-up; in balancing a stationary Kalman filter on the
              linearized model (eq. 8; gain from pendubot_codegen.estimator), started
              from the difference estimate at the hand-over
  ekf         an extended Kalman filter on the CasADi model in both modes: the model
              step and its Jacobian are model.estimator_step_function (generated as
              pdb_est_predict), the update on the two angles; with
              disturbance_noise > 0 its state has a fifth entry, a torque
              disturbance d (the model steps with u + d, d a random walk), so that
              friction, an actuator offset and the model's error are estimated
              instead of biasing the rates
  mhe         a moving-horizon estimator on the same model step and state (mhe.py): a
              window of the last mhe_window samples fitted by Gauss-Newton, in the
              EKF's place (its start, update and prediction)
Angles may be multi-turn or wrapped: innovations are wrapped, and the estimate is
kept on the measurement's branch. With delay = d (0..DELAY_MAX samples) the angles of
step k are those of instant k-d: the filter (ekf, and kf while it filters) keeps its
estimate and covariance at the measured instant, updates there, predicts one sample
with u(k-d), and the controller gets that estimate carried on to instant k through the
d-1 torques applied since, u(k-d+1) .. u(k-1) (the model's step only, no covariance;
the EKF with its disturbance estimate, u + d). The torques come from a ring of the
last DELAY_MAX u_prev. The difference estimate (kind "difference", and "kf" in
swing-up) is not predicted: it is that of the measured instant.

The plausibility gate ([estimator] gate, `plausible`): a pair that no physical motion
explains (an angle non-finite, beyond +-angle_range, or farther, wrapped, from the
expectation than gate_rate[i] x T + gate_margin: one sample of the largest rate, the
expectation being carried to this instant) is a missing sample: not used, the filters predict on, and up to gate_max_missing in a
row the controller gets the prediction (for differences: the last accepted angle moved
on at its rate). Beyond, the controller gets a non-finite state (so it answers as the
full-state step does: PDB_ERR_NONFINITE), and the next finite pair in range is taken,
the estimate restarting from it if it is still a jump. The gate decides per pair: the
filters' update is on both angles, and a bad read of one channel discredits the frame.
Without the gate a non-finite pair is at once a non-finite state.
"""
from __future__ import annotations

import math

import numpy as np

from pendubot_codegen.config import ESTIMATOR_DELAY_MAX as DELAY_MAX
from pendubot_codegen.estimator import coulomb_model, coulomb_width, ekf_covariances, kalman_gain, noise_covariances
from pendubot_codegen.model import estimator_step_function

from pendubot.reference.supervisor import BALANCING

KINDS = {"difference": 0, "kf": 1, "ekf": 2, "mhe": 3}
FILTERS = ("ekf", "mhe")   # the kinds that filter in both modes, on the model step


def _wrap(a: float) -> float:
    """a in [-pi, pi) as it is (a small difference keeps every bit), else wrapped there."""
    if -math.pi <= a < math.pi:
        return a
    w = math.fmod(a + math.pi, 2.0 * math.pi)
    if w < 0:
        w += 2.0 * math.pi
    return w - math.pi


class AngleEstimator:
    def __init__(self, design):
        cfg = design.config
        e = cfg.estimator
        self.kind, self.delay, self.T = e.kind, e.delay, cfg.mpc.T
        self.gate, self.gate_rate, self.gate_margin = e.gate, e.gate_rate.v, e.gate_margin
        self.gate_max_missing, self.angle_range = e.gate_max_missing, e.angle_range
        self.x_ref = np.array(design.x_ref[:4], float)
        self.coulomb_width = coulomb_width(cfg)   # 0: no friction in the model (or "stick")
        self.coulomb_stick = coulomb_model(cfg) == "stick"
        Q, R = noise_covariances(cfg)
        self.R = np.diag(R).copy()
        self.Q, self.P0 = ekf_covariances(cfg)     # n x n: n = 5 with the disturbance state
        self.n = self.P0.shape[0] if self.kind in FILTERS else 4
        self.L, _ = kalman_gain(design.Ad, Q, R)
        self.Ad, self.Bd = np.array(design.Ad), np.array(design.Bd).reshape(4)
        self._predict_fn = (estimator_step_function(cfg.plant, cfg.mpc.T, e.substeps)
                            if self.kind in FILTERS else None)
        if self.kind == "mhe":   # the MHE's window in place of the EKF's (x, P): mhe.py
            from pendubot.reference.mhe import MovingHorizon, model_step
            self.mhe = MovingHorizon(model_step(self._predict_fn, self.n), np.diag(self.Q),
                                     self.R, e.mhe_window, e.mhe_iterations, e.mhe_huber)
        self.reset()

    def reset(self) -> None:
        self.seen = False          # a finite pair has been measured
        self.q_prev = [0.0, 0.0]
        self.gap = 0               # missing samples since the last accepted pair
        self.missing = 0           # missing samples in a row, the last step's included
        self.rate = [0.0, 0.0]
        self.filtering = False     # the filter holds an estimate (ekf: from the first pair; kf: in balancing)
        self.x = np.zeros(4)
        self.d = 0.0               # the torque disturbance estimate (n = 5)
        self.coulomb = 0.0         # the arm's Coulomb friction the model steps with (set by the controller)
        self.P = self.P0.copy()
        self.x_hat = np.full(4, math.nan)
        self.u_hist = [0.0] * DELAY_MAX   # ring of the torques u_prev of the last steps
        self.u_head = 0                   # where the next one goes

    # --- the torques since the measured instant ----------------------------------
    def _push(self, u_prev: float) -> None:
        self.u_hist[self.u_head] = u_prev
        self.u_head = (self.u_head + 1) % DELAY_MAX

    def _u_back(self, j: int) -> float:
        """u(k-j), 1 <= j <= DELAY_MAX, at step k (after this step's push of u(k-1))."""
        return self.u_hist[(self.u_head + DELAY_MAX - j) % DELAY_MAX]

    # --- the two filters' steps --------------------------------------------------
    def _mhe_sync(self) -> None:
        z = self.mhe.z
        self.x = z[:4].copy()
        if self.n == 5:
            self.d = float(z[4])

    def _update(self, q) -> None:
        if self.kind == "mhe":   # q None: a missing sample (the iteration runs on)
            self.mhe.measure(q)
            self._mhe_sync()
            return
        x, P = self.x, self.P
        nu = (_wrap(q[0] - x[0]), _wrap(q[1] - x[2]))
        if self.kind == "kf":
            K = self.L
        else:
            s00, s01 = P[0, 0] + self.R[0], P[0, 2]
            s10, s11 = P[2, 0], P[2, 2] + self.R[1]
            det = s00 * s11 - s01 * s10
            inv = ((s11 / det, -s01 / det), (-s10 / det, s00 / det))
            n = self.n
            K = np.empty((n, 2))
            for i in range(n):
                for j in range(2):
                    K[i, j] = P[i, 0] * inv[0][j] + P[i, 2] * inv[1][j]
            HP = np.array([P[0].copy(), P[2].copy()])
            Pn = np.empty((n, n))
            for i in range(n):
                for j in range(n):
                    Pn[i, j] = P[i, j] - (K[i, 0] * HP[0, j] + K[i, 1] * HP[1, j])
            self.P = 0.5 * (Pn + Pn.T)
            if n == 5:
                self.d += K[4, 0] * nu[0] + K[4, 1] * nu[1]
        for i in range(4):
            x[i] += K[i, 0] * nu[0] + K[i, 1] * nu[1]
        x[0] = q[0] + _wrap(x[0] - q[0])   # the measurement's branch (multi-turn encoders)
        x[2] = q[1] + _wrap(x[2] - q[1])

    def _kf_step(self, x, u: float) -> np.ndarray:
        e = x - self.x_ref
        e[0], e[2] = _wrap(e[0]), _wrap(e[2])
        en = self.Ad @ e + self.Bd * u
        return x + (en - e)

    def _ahead(self) -> np.ndarray:
        """The filter's estimate (at instant k-d+1 once predicted) carried to instant k
        through u(k-d+1) .. u(k-1): the model's step only (the EKF's _model_step)."""
        x = self.x.copy()
        for j in range(self.delay - 1, 0, -1):
            u = self._u_back(j)
            if self.kind == "kf":
                x = self._kf_step(x, u)
            else:
                x, _, _ = self._model_step(x, u)
        return x

    def _model_step(self, x, u: float):
        """The EKF's model step from x under u (+ d with n = 5, minus the arm's Coulomb
        friction c tanh(dq1 / w) when coulomb_width is set, w = max(coulomb_width, c Bd[1])):
        xn, F = d xn / d x (4 x 4) and G = d xn / d u, as pdb_estimator.c's ekf_step."""
        if self.n == 5:
            u = u + self.d
        if self.coulomb_stick:
            return self._stick_step(x, u)
        slope = 0.0
        if self.coulomb_width > 0:
            # never steeper than the slope that stops the arm in one sample at x* (held over
            # the sample, a steeper one turns the model's rate over every sample)
            w = max(self.coulomb_width, float(self.Bd[1]) * self.coulomb)
            t = math.tanh(x[1] / w)
            slope = self.coulomb * (1.0 - t * t) / w
            u = u - self.coulomb * t
        xn, F, G = self._free_step(x, u)
        if self.coulomb_width > 0:
            F[:, 1] -= G * slope
        return xn, F, G

    def _free_step(self, x, u: float):
        """The generated model step as arrays: xn, F (4 x 4), G, each a copy."""
        xn, F, G = self._predict_fn(x, u)
        F = np.asarray(F).reshape(4, 4).T.copy()   # the generated function gives it row-major
        return np.asarray(xn).reshape(4).copy(), F, np.asarray(G).reshape(4).copy()

    def _stick_step(self, x, u: float):
        """The model step with the arm's Coulomb friction by velocity stepping
        (estimator.coulomb_model = "stick"): the friction over the sample is the torque f
        that stops the arm's friction-free rate within it when |f| <= c (stuck: the arm's
        rate 0, and F's rows and G with it, as the step does not depend on them there),
        else c against that rate; xn(u - f) taken to first order in f, as pdb_estimator.c."""
        xn, F, G = self._free_step(x, u)
        if G[1] <= 0:   # (d dq1 / d u > 0 on any pendubot's model)
            return xn, F, G
        f = xn[1] / G[1]
        if abs(f) <= self.coulomb:
            xn -= G * f
            F -= np.outer(G, F[1]) / G[1]
            G = np.zeros(4)
        else:
            xn -= G * math.copysign(self.coulomb, f)
        return xn, F, G

    def _predict(self, u: float) -> None:
        if self.kind == "kf":
            self.x = self._kf_step(self.x, u)
            return
        if self.kind == "mhe":
            self.mhe.predict(u)
            self._mhe_sync()
            return
        xn, F, G = self._model_step(self.x, u)
        if self.n == 5:
            Fa = np.eye(5)
            Fa[:4, :4] = F
            Fa[:4, 4] = G
            F = Fa
        self.x = xn
        self.P = F @ self.P @ F.T + self.Q
        self.P = 0.5 * (self.P + self.P.T)

    # --- the angle step's two halves ---------------------------------------------------
    def plausible(self, q) -> tuple[bool, bool]:
        """(used, restart): pdb_estimator.c's plausible (the module docstring)."""
        if not (math.isfinite(q[0]) and math.isfinite(q[1])):
            return False, False
        if not self.gate:
            return True, False
        if not (abs(q[0]) <= self.angle_range and abs(q[1]) <= self.angle_range):
            return False, False
        if self.seen:
            el = (self.gap + 1) * self.T
            for i in range(2):
                expect = self.x[2 * i] if self.filtering else self.q_prev[i] + self.rate[i] * el
                if not abs(_wrap(q[i] - expect)) <= self.gate_rate[i] * self.T + self.gate_margin:
                    if self.missing <= self.gate_max_missing:
                        return False, False
                    return True, True
        return True, False

    def measure(self, q, mode: int, u_prev: float) -> np.ndarray:
        """The state the controller gets at this step (before it runs)."""
        q = (float(q[0]), float(q[1]))
        self._push(float(u_prev))
        finite, restart = self.plausible(q)     # finite: the pair is used
        if restart:   # as after a reset: angles as measured, rates 0, the filter from them
            self.seen, self.rate, self.filtering = False, [0.0, 0.0], False
        if finite:
            if self.seen:
                for i in range(2):
                    self.rate[i] = _wrap(q[i] - self.q_prev[i]) / ((self.gap + 1) * self.T)
            self.seen, self.q_prev, self.gap, self.missing = True, list(q), 0, 0
        else:
            if self.seen and self.gap < 1_000_000:
                self.gap += 1
            if self.missing < 1_000_000:
                self.missing += 1
        # a missing sample the gate bridges: the estimate predicted through it
        bridged = (not finite and self.gate and self.seen
                   and self.missing <= self.gate_max_missing)
        xd = np.empty(4)
        for i in range(2):
            xd[2 * i] = (q[i] if finite else
                         self.q_prev[i] + self.rate[i] * (self.gap * self.T) if bridged
                         else math.nan)
            xd[2 * i + 1] = self.rate[i]
        if self.kind in FILTERS:
            if finite:
                if self.filtering:
                    self._update(q)
                else:
                    self.x, self.P, self.filtering = xd.copy(), self.P0.copy(), True
                    self.d = 0.0
                    if self.kind == "mhe":
                        self.mhe.start(np.append(xd, 0.0)[:self.n], self.P0)
            elif self.filtering and self.kind == "mhe":
                self._update(None)
            if self.filtering and self.delay >= 1:
                self._predict(self._u_back(self.delay))
            est = self._ahead() if self.filtering else self.x.copy()
        elif self.kind == "kf" and self.filtering:
            if finite:
                self._update(q)
            if self.delay >= 1:
                self._predict(self._u_back(self.delay))
            est = self._ahead()
        else:
            est = xd
        self.x_hat = est if finite or bridged else np.full(4, math.nan)
        self._xd = xd
        return self.x_hat.copy()

    def after_step(self, u: float, mode: int, u_prev: float) -> None:
        """After the controller chose torque u in `mode`: with delay 0, predict to the next
        instant (with a delay the filter stays at its delayed instant); the kf starts
        (predicting one sample) or stops with the mode. u_prev: u(k-1), in the ring already."""
        if self.kind in FILTERS:
            if self.filtering and self.delay == 0:
                self._predict(u)
        elif self.kind == "kf":
            if mode != BALANCING:
                self.filtering = False
            elif not self.filtering:
                if math.isfinite(self._xd[0]) and math.isfinite(self._xd[2]):
                    self.x, self.filtering = self._xd.copy(), True
                    self._predict(self._u_back(self.delay) if self.delay >= 1 else u)
            elif self.delay == 0:
                self._predict(u)

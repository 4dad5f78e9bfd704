"""Excitation experiments: torque signals that are safe on a rig, and their simulation.

An experiment starts with the pendubot hanging at rest (down-down) and applies, at
each sample k (zero-order hold over [t_k, t_k+1)),

    u_k = rate_limit(sat(s_k + u_pd,k)),   u_pd,k = -kp (q1m_k - q1_ref) - kd dq1m_k

s the excitation signal (a multisine or a PRBS), q1m the *measured* arm angle and dq1m
its backward difference: the gentle PD keeps the arm near hanging and is part of the
recorded torque (the CSV's u is what reached the plant). sat clips to the
configuration's torque bounds [u_min, u_max]; rate_limit keeps u_k - u_k-1 inside
[du_min, du_max]. When a measured angle or rate leaves the box, or an angle is not
finite (no measurement), the signal and the PD stop and the torque returns to 0 at
the rate bound; the record ends there. At the end of the signal the torque returns to
0 at the rate bound too (never a step at the end).

`Player` is that law, sample by sample, from the measured angles only: the same law
runs on pendubot_target as C (runtime_c/target/pdb_excite.c, its data written by
excite_c.py), and the tests hold the two to the same torques. The simulated rig here
is the campaign's truth plant (model.truth_functions: eqs. (4)-(5) with joint
friction b_i dq_i + c_i tanh(dq_i / width)) with optional encoder quantization
(counts/rev, random zero phase) and Gaussian angle noise, seeded.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pendubot_codegen.config import Config, ConfigError, Plant
from pendubot_codegen.model import EQUILIBRIA, TRUTH_PARAMS, thetas, truth_functions

KINDS = ("multisine", "prbs")


@dataclass(frozen=True)
class ExcitationSpec:
    """The experiment. Amplitudes are fractions of the torque bound on that side."""
    kind: str = "multisine"
    duration: float = 60.0           # s
    amplitude: float = 0.35          # peak of s as a fraction of min(u_max, -u_min)
    f_min: float = 0.1               # Hz, multisine band
    f_max: float = 4.0
    n_freq: int = 24                 # multisine: log-spaced lines in [f_min, f_max]
    prbs_bit: float = 0.15           # s: PRBS clock period
    prbs_order: int = 9              # PRBS from a maximum-length LFSR of this order
    kp: float = 0.25                 # N m/rad: the arm's gentle PD
    kd: float = 0.02                 # N m s/rad
    q1_ref: float = -math.pi / 2     # the arm's centre: hanging
    box_q1: float = 1.2              # rad: |q1m - q1_ref| beyond which the experiment stops
    box_dq1: float = 15.0            # rad/s: |dq1m|
    box_dq2: float = 40.0            # rad/s: |dq2m| (the pendulum's rate relative to the arm)
    seed: int = 0

    def check(self) -> None:
        def need(cond, name, why):
            if not cond:
                raise ConfigError(f"excitation {name} = {getattr(self, name)!r}: {why}")
        need(self.kind in KINDS, "kind", "must be " + " or ".join(KINDS))
        need(self.duration > 0 and math.isfinite(self.duration), "duration", "must be > 0")
        need(0 < self.amplitude <= 1, "amplitude", "must be in (0, 1] (a fraction of the torque bound)")
        need(0 < self.f_min < self.f_max, "f_min", f"must be in (0, f_max = {self.f_max!r})")
        need(self.n_freq >= 1, "n_freq", "must be >= 1")
        need(self.prbs_bit > 0, "prbs_bit", "must be > 0")
        need(self.prbs_order in _LFSR_TAPS, "prbs_order", f"must be one of {sorted(_LFSR_TAPS)}")
        for name in ("kp", "kd"):
            need(getattr(self, name) >= 0, name, "must be >= 0")
        for name in ("box_q1", "box_dq1", "box_dq2"):
            need(getattr(self, name) > 0, name, "must be > 0")


@dataclass(frozen=True)
class Sensor:
    """The measured angles: encoder counts per revolution (0: exact) and noise std (rad)."""
    counts: tuple = (8000.0, 8000.0)
    noise: tuple = (0.0, 0.0)
    random_zero: bool = True
    seed: int = 0


# --- signals (pure) -------------------------------------------------------------

def multisine(T: float, K: int, f_min: float, f_max: float, n_freq: int, peak: float,
              seed: int = 0) -> np.ndarray:
    """sum_i a cos(2 pi f_i t + phi_i), K samples at T: n_freq log-spaced lines in
    [f_min, f_max] (rounded to the record's frequency grid when it is long enough),
    Schroeder phases plus a seeded random twist, scaled so the peak is `peak`."""
    t = np.arange(K) * T
    f = np.geomspace(f_min, min(f_max, 0.45 / T), n_freq)
    i = np.arange(1, n_freq + 1)
    rng = np.random.default_rng(seed)
    phi = -np.pi * i * (i - 1) / n_freq + rng.uniform(-0.3, 0.3, n_freq)
    s = np.cos(2 * np.pi * f[None, :] * t[:, None] + phi[None, :]).sum(axis=1)
    m = np.abs(s).max()
    return s * (peak / m) if m > 0 else s


#: Taps (1-based, Fibonacci form) of maximum-length LFSRs.
_LFSR_TAPS = {5: (5, 3), 6: (6, 5), 7: (7, 6), 8: (8, 6, 5, 4), 9: (9, 5), 10: (10, 7), 11: (11, 9)}


def prbs(T: float, K: int, bit: float, order: int, peak: float, seed: int = 0) -> np.ndarray:
    """A maximum-length pseudo-random binary sequence of +-peak, one bit per `bit`
    seconds, K samples at T; the seed chooses the LFSR's start state (never zero)."""
    taps = _LFSR_TAPS[order]
    state = (int(np.random.default_rng(seed).integers(1, 2**order)) or 1)
    hold = max(1, int(round(bit / T)))
    bits = []
    while len(bits) * hold < K:
        fb = 0
        for tp in taps:
            fb ^= (state >> (tp - 1)) & 1
        bits.append(state & 1)
        state = ((state << 1) | fb) & ((1 << order) - 1)
    return (np.repeat(np.array(bits, float), hold)[:K] * 2 - 1) * peak


def signal(spec: ExcitationSpec, cfg: Config) -> np.ndarray:
    """The excitation s_k of `spec` for configuration `cfg` (before PD and limits)."""
    T = cfg.mpc.T
    K = int(round(spec.duration / T))
    peak = spec.amplitude * min(cfg.mpc.u_max, -cfg.mpc.u_min)
    if spec.kind == "multisine":
        return multisine(T, K, spec.f_min, spec.f_max, spec.n_freq, peak, spec.seed)
    return prbs(T, K, spec.prbs_bit, spec.prbs_order, peak, spec.seed)


def limit(u: float, u_prev: float, cfg: Config) -> float:
    """Clip to the torque bounds, then to the rate bounds from u_prev (both hold:
    u_prev is inside the torque bounds and the rate bounds contain 0)."""
    m = cfg.mpc
    u = min(max(u, m.u_min), m.u_max)
    return u_prev + min(max(u - u_prev, m.du_min), m.du_max)


# --- the law, sample by sample (pdb_excite.c does the same) -------------------------

#: The experiment's status at a sample (pendubot_target logs it in its status column):
#: playing the signal, ramping to 0 after its end, or ramping to 0 after a stop.
PLAYING, ENDED, STOP_Q1, STOP_DQ1, STOP_DQ2, STOP_NO_MEASUREMENT = 0, 1, 2, 3, 4, 5
STATUS_NAMES = ("playing", "ended", "q1 - q1_ref left the box", "dq1 left the box",
                "dq2 left the box", "no finite measurement")
#: Samples the torque may take back to 0 after the end or a stop (then it is over).
RAMP_MAX = 200


class Player:
    """The experiment's torque from the measured angles, one sample per call.

    step(qm) takes the two measured angles of sample k (rad) and returns the torque
    to hold over [t_k, t_k+1), or None when the experiment is over (nothing more is
    applied: the torque is back at 0, or RAMP_MAX samples after the end or a stop).
    Rates are backward differences of the measured angles (0 at the first sample).
    """

    def __init__(self, cfg: Config, spec: ExcitationSpec, s=None):
        self.cfg, self.spec = cfg, spec
        self.T = cfg.mpc.T
        self.s = signal(spec, cfg) if s is None else np.asarray(s, float)
        self.K = len(self.s)
        self.k = 0
        self.u_prev = 0.0
        self.q_prev = None
        self.status = PLAYING
        self.k_end = None          # the sample the signal ended or the experiment stopped
        self.stopped = ""          # why it stopped ("" when it did not)

    def step(self, qm) -> float | None:
        spec, k = self.spec, self.k
        qm = np.asarray(qm, float)
        if self.status == PLAYING:
            if not (math.isfinite(qm[0]) and math.isfinite(qm[1])):
                self._stop(STOP_NO_MEASUREMENT, "measured angles", float("nan"), 0.0)
            else:
                dq = np.zeros(2) if self.q_prev is None else (qm - self.q_prev) / self.T
                for code, name, v, lim in ((STOP_Q1, "q1 - q1_ref", qm[0] - spec.q1_ref, spec.box_q1),
                                           (STOP_DQ1, "dq1", dq[0], spec.box_dq1),
                                           (STOP_DQ2, "dq2", dq[1], spec.box_dq2)):
                    if abs(v) > lim:
                        self._stop(code, name, v, lim)
                        break
            if self.status == PLAYING and k >= self.K:
                self.status, self.k_end = ENDED, k
        if self.status != PLAYING:
            if self.u_prev == 0.0 or k >= self.k_end + RAMP_MAX:
                return None
            u = limit(0.0, self.u_prev, self.cfg)
        else:
            u = limit(self.s[k] - spec.kp * (qm[0] - spec.q1_ref) - spec.kd * dq[0], self.u_prev, self.cfg)
        self.u_prev, self.q_prev, self.k = u, qm, k + 1
        return u

    def _stop(self, code: int, name: str, v: float, lim: float) -> None:
        self.status, self.k_end = code, self.k
        t = self.k * self.T
        self.stopped = (f"stopped at t = {t:.2f} s: no finite measured angle" if code == STOP_NO_MEASUREMENT
                        else f"stopped at t = {t:.2f} s: measured {name} = {v:+.3f} left the box +-{lim:g}")


# --- the simulated experiment ------------------------------------------------------

def truth_vector(plant: Plant, coulomb=(0.0, 0.0), width: float = 0.01) -> np.ndarray:
    """The TRUTH_PARAMS vector of a Plant and Coulomb frictions."""
    vals = dataclasses.asdict(plant)
    vals.update(coulomb1=coulomb[0], coulomb2=coulomb[1], coulomb_width=width)
    return np.array([float(vals[k]) for k in TRUTH_PARAMS])


@dataclass
class Record:
    t: np.ndarray
    q: np.ndarray          # K x 2 measured angles
    u: np.ndarray          # K applied torques (held over [t_k, t_k+1))
    x: np.ndarray          # K x 4 true states (for tests; not in the CSV)
    stopped: str           # "" or why the box stopped it
    T: float


def measure(x, sensor: Sensor, zero, noise) -> np.ndarray:
    """The two measured angles of state x: noise, then quantization at a zero phase."""
    out = np.empty(2)
    for i in range(2):
        a = float(x[2 * i]) + noise[i]
        c = sensor.counts[i]
        if c > 0:
            res = 2 * math.pi / c
            a = res * (math.floor(a / res + zero[i]) - zero[i])
        out[i] = a
    return out


def simulate_experiment(cfg: Config, spec: ExcitationSpec, p_truth, sensor: Sensor = Sensor(),
                        substeps: int = 20, offset: float = 0.0) -> Record:
    """The experiment `spec` on the truth plant with parameters p_truth (TRUTH_PARAMS) and
    an actuator offset (the plant gets u + offset; the record holds u): what a rig would
    record. Deterministic in spec.seed and sensor.seed."""
    spec.check()
    T = cfg.mpc.T
    p = np.asarray(p_truth, float)
    if p.shape != (len(TRUTH_PARAMS),) or not np.all(np.isfinite(p)):
        raise ConfigError(f"truth parameters: need {len(TRUTH_PARAMS)} finite numbers ({', '.join(TRUTH_PARAMS)})")
    _, rk4 = truth_functions(substeps)
    player = Player(cfg, spec)
    K = player.K
    rng = np.random.default_rng(np.random.SeedSequence([sensor.seed, 12]))
    zero = rng.random(2) if sensor.random_zero else np.zeros(2)
    noise = rng.standard_normal((K + RAMP_MAX + 1, 2)) * np.asarray(sensor.noise, float)
    x = np.array(EQUILIBRIA["down-down"], float)
    ts, qs, us, xs = [], [], [], []
    k = 0
    while True:
        qm = measure(x, sensor, zero, noise[k])
        u = player.step(qm)
        if u is None:
            break
        ts.append(k * T)
        qs.append(qm)
        us.append(u)
        xs.append(x.copy())
        x = np.asarray(rk4(x, u + offset, p, T)).reshape(4)
        k += 1
        if not np.all(np.isfinite(x)):
            raise ConfigError("the simulated experiment went non-finite: the truth plant is not physical")
    return Record(np.array(ts), np.array(qs).reshape(-1, 2), np.array(us), np.array(xs).reshape(-1, 4),
                  player.stopped, T)


def write_csv(rec: Record, path) -> None:
    """The rig's CSV: t, q1, q2 (measured angles, rad), u (applied torque, N m)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "q1", "q2", "u"])
        for t, q, u in zip(rec.t, rec.q, rec.u):
            w.writerow([repr(float(t)), repr(float(q[0])), repr(float(q[1])), repr(float(u))])


def truth_summary(p_truth, offset: float = 0.0) -> dict:
    """The truth plant's parameters and its identifiable combinations (for tests, docs)."""
    par = dict(zip(TRUTH_PARAMS, (float(v) for v in p_truth)))
    plant = Plant(**{k: par[k] for k in TRUTH_PARAMS[:11]})
    th = thetas(plant)
    ident = {f"theta{i + 1}": float(v) for i, v in enumerate(th)}
    ident.update(b1=par["b1"], b2=par["b2"], c1=par["coulomb1"], c2=par["coulomb2"], offset=float(offset))
    return {"truth_params": par, "identifiable": ident, "actuator_offset": float(offset)}


def write_meta(rec: Record, spec: ExcitationSpec, sensor: Sensor, p_truth, cfg: Config, path,
               truth_source: str, offset: float = 0.0) -> None:
    meta = {"config": cfg.source, "T": cfg.mpc.T, "samples": len(rec.u), "stopped": rec.stopped,
            "spec": dataclasses.asdict(spec), "sensor": dataclasses.asdict(sensor),
            "truth_source": truth_source, **truth_summary(p_truth, offset),
            "max_abs_u": float(np.abs(rec.u).max()) if len(rec.u) else 0.0,
            "max_abs_du": float(np.abs(np.diff(np.concatenate([[0.0], rec.u]))).max()) if len(rec.u) else 0.0,
            "q1_range": [float(rec.q[:, 0].min()), float(rec.q[:, 0].max())],
            "q2_range": [float(rec.q[:, 1].min()), float(rec.q[:, 1].max())]}
    Path(path).write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")

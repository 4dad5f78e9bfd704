"""DFKI's simulation loop (double_pendulum/simulation/simulation.py, Simulator.simulate),
with the imperfections their benchmarks set, written out again so that a campaign runs
their plant and their loop without their package:

    each dt, while t < t_final:
      x_meas = x(t - delay) (+ N(0, sigma) per entry)       get_measurement
      u      = controller.get_control_output(x_meas, t)      get_control_u
      u_out  = u_last + k (u - u_last) + N(0, sigma_u)       get_real_applied_u
               clipped to the torque limits, + the perturbation pulses at int(t / dt)
      x      = RK4(x, u_out, dt)                              step

with u_last the last applied torque (pulses and noise included, as their record holds).
Their quirks are kept: the delay is int(delay / dt) samples (rounded down: 0.0079 s is
3 samples of 0.002 s), the first samples see x0, a torque on a joint whose limit is 0 does nothing (dfki_plant), and the
pulses are added after the clip. `rng` (numpy Generator) replaces their global
np.random, so a run is reproducible from its seed (not their draws).

`ResetSchedule` is their v3 wrapper (controller/global_policy_testing_controller.py,
GlobalPolicyTestingControllerV2): at given times a PID with gravity compensation drives
both joints toward a random posture for reset_length s, the controller is not called
meanwhile, then it takes over from wherever the pendulum is.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .dfki_plant import DfkiPlant, gravity_vector, rk4_step


@dataclass(frozen=True)
class Imperfections:
    """What their benchmark's criteria change (all off by default)."""
    meas_sigma: tuple = (0.0, 0.0, 0.0, 0.0)   # noise std of [q1, q2, dq1, dq2]
    delay: float = 0.0                          # s
    delay_mode: str = "posvel"                  # "posvel", "vel" (which entries are delayed)
    u_sigma: float = 0.0                        # torque noise std on actuated joints, N m
    u_responsiveness: float = 1.0               # k of u_last + k (u - u_last)
    perturbation: np.ndarray | None = field(default=None, compare=False)   # (2, n) N m per dt


@dataclass(frozen=True)
class ResetSchedule:
    """Their v3 resets: at times[i], a PID (kp, ki, kd; their dt_pid) with gravity
    compensation toward postures[i] (q1, q2; rates 0) for at least reset_length s."""
    times: tuple
    postures: tuple
    reset_length: float = 0.2
    kp: float = 10.0
    ki: float = 0.1
    kd: float = 1.0
    dt_pid: float = 0.001    # their PointPIDController's default dt, kept as their v3 uses it
    torque_limit: float = 6.0


@dataclass
class Trajectory:
    """Their record: T and X of len n + 1 (x0 first), U (applied) of len n."""
    T: np.ndarray
    X: np.ndarray
    U: np.ndarray
    reset_mode: np.ndarray | None = None   # per step: the v3 PID had the pendulum


class _ResetPID:
    """Their PointPIDController (modulo_angles False) plus -B G, as V2 runs it."""

    def __init__(self, s: ResetSchedule, plant: DfkiPlant):
        self.s, self.plant = s, plant
        self.e1, self.e2, self.goal = [], [], (0.0, 0.0)

    def torque(self, x) -> tuple[float, float]:
        s = self.s
        e1, e2 = self.goal[0] - x[0], self.goal[1] - x[1]
        self.e1.append(e1)
        self.e2.append(e2)
        u = []
        for e in (self.e1, self.e2):
            d = s.kd * (e[-1] - e[-2]) / s.dt_pid if len(e) > 2 else 0.0
            v = s.kp * e[-1] + s.ki * sum(e) * s.dt_pid + d
            u.append(min(max(v, -s.torque_limit), s.torque_limit))
        g = gravity_vector(self.plant, x[0], x[1])
        b = self.plant.actuated
        return (u[0] - b[0] * g[0], u[1] - b[1] * g[1])


def simulate(plant: DfkiPlant, controller, x0, t_final: float, dt: float,
             imp: Imperfections = Imperfections(), rng: np.random.Generator | None = None,
             resets: ResetSchedule | None = None) -> Trajectory:
    """Their Simulator.simulate with `imp` (and the v3 `resets`); see the module docstring."""
    rng = rng if rng is not None else np.random.default_rng(0)
    x = tuple(float(v) for v in x0)
    t = 0.0
    T, X, U = [0.0], [x], []
    modes = []
    n_delay = int(imp.delay / dt) + 1
    sig = np.asarray(imp.meas_sigma, dtype=float)
    noisy = bool(np.any(sig > 0))
    tl = (plant.tl1, plant.tl2)
    u_sig = tuple(imp.u_sigma if lim != 0 else 0.0 for lim in tl)
    pert = imp.perturbation
    pid = _ResetPID(resets, plant) if resets else None
    reset_times = list(resets.times) + [math.inf] if resets else [math.inf]
    i_reset, reset_mode, reset_timer, last_t = 0, False, 0.0, 0.0
    while t < t_final:
        # get_measurement
        xm = list(x)
        if n_delay > 1:
            old = X[max(-n_delay, -len(X))]
            if imp.delay_mode == "posvel":
                xm = list(old)
            elif imp.delay_mode == "vel":
                xm[2:] = old[2:]
        if noisy:
            xm = list(np.asarray(xm) + rng.normal(0.0, 1.0, 4) * sig)
        # get_control_u (through the v3 wrapper when there are resets)
        if pid is not None and not reset_mode and t >= reset_times[i_reset]:
            reset_mode, reset_timer = True, 0.0
            pid.goal = resets.postures[i_reset]
            i_reset += 1
        if pid is not None and reset_mode and reset_timer > resets.reset_length:
            reset_mode = False
        if reset_mode:
            u = pid.torque(xm)
            reset_timer += t - last_t
        else:
            u = controller.get_control_output(np.asarray(xm), t)
        last_t = t
        modes.append(reset_mode)
        # get_real_applied_u
        last = U[-1] if U else (0.0, 0.0)
        nu = [last[j] + imp.u_responsiveness * (float(u[j]) - last[j]) for j in range(2)]
        if u_sig[0] or u_sig[1]:
            nu = [nu[j] + (rng.normal(0.0, u_sig[j]) if u_sig[j] else 0.0) for j in range(2)]
        nu = [min(max(nu[j], -tl[j]), tl[j]) for j in range(2)]
        if pert is not None:
            k = int(t / dt)
            if k < pert.shape[1]:
                nu = [nu[0] + pert[0, k], nu[1] + pert[1, k]]
        # step
        x = rk4_step(plant, x, nu[0], nu[1], dt)
        t += dt
        T.append(t)
        X.append(x)
        U.append((nu[0], nu[1]))
    return Trajectory(np.asarray(T), np.asarray(X), np.asarray(U),
                      np.asarray(modes) if resets else None)


def gauss_perturbations(t_final: float, dt: float, rng: np.random.Generator, n_per_joint: int,
                        min_t_dist: float, sigma_minmax, amp_minmax):
    """Their get_random_gauss_perturbation_array (simulation/perturbations.py): 2 n pulse
    centres at least min_t_dist apart, shuffled over the two joints, widths and |amplitudes|
    uniform in their ranges, random signs; -> (array (2, len(arange(0, t_final, dt))), mu,
    sigma, amplitude)."""
    n = 2 * n_per_joint
    wiggle = (t_final - (n + 1) * min_t_dist) / n
    mu = []
    for i in range(n):
        mu.append((mu[-1] if mu else 0.0) + min_t_dist + rng.random() * wiggle)
    mu = np.asarray(mu)
    rng.shuffle(mu)
    mu = mu.reshape(2, n_per_joint)
    sigma = sigma_minmax[0] + rng.random((2, n_per_joint)) * (sigma_minmax[1] - sigma_minmax[0])
    span = amp_minmax[1] - amp_minmax[0]
    amp = rng.uniform(-span, span, size=(2, n_per_joint))
    amp += amp_minmax[0] * np.sign(amp)
    t = np.arange(0.0, t_final, dt)
    arr = np.zeros((2, t.size))
    for j in range(2):
        for i in range(n_per_joint):
            arr[j] += amp[j, i] * np.exp(-((t - mu[j, i]) ** 2) / (2.0 * sigma[j, i] ** 2))
    return arr, mu, sigma, amp


def v3_schedule(rng: np.random.RandomState, n_disturbances: int = 15, t_max: float = 60.0,
                reset_length: float = 0.2) -> ResetSchedule:
    """GlobalPolicyTestingControllerV2's draws, in its order, from a legacy RandomState
    (their leaderboard: np.random.seed(333) then the wrapper's constructor): postures
    uniform in [-pi, pi) (rates 0), times evenly spread plus U(-1, 1) s."""
    states = rng.uniform(0.0, 2 * np.pi, (10 * n_disturbances + 1, 4)) - np.pi
    avg = t_max / float(n_disturbances + 1)
    times = np.linspace(avg, t_max - avg, n_disturbances) + 2.0 * (rng.rand(n_disturbances) - 0.5)
    return ResetSchedule(tuple(float(v) for v in times),
                         tuple((float(s[0]), float(s[1])) for s in states[:n_disturbances]),
                         reset_length)

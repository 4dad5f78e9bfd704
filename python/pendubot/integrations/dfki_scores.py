"""The RealAIGym leaderboards' measures of one run and their score formulas, as their
code computes them (double_pendulum/analysis/benchmark.py check_goal_success,
analysis/leaderboard.py, analysis/benchmark_scores.py). Pure functions of a Trajectory.

Their leaderboard data is the saved CSV, truncated to the shortest column: T and X
lose their last entry, so the measures below see n samples of T, X and U alike.
"""
from __future__ import annotations

import math

import numpy as np

from .dfki_plant import DfkiPlant, ee_height


def final_success(x_last, goal, eps) -> bool:
    """check_goal_success with check_only_final_state: wrap_angles_top (q1 mod 2 pi, q2 in
    [-pi, pi)) and every |x - goal| < eps."""
    q1 = float(x_last[0]) % (2 * math.pi)
    q2 = (float(x_last[1]) + math.pi) % (2 * math.pi) - math.pi
    x = (q1, q2, float(x_last[2]), float(x_last[3]))
    return all(abs(x[i] - goal[i]) < eps[i] for i in range(4))


def _saved(T, X, U):
    n = min(len(T), len(X), len(U))
    return np.asarray(T)[:n], np.asarray(X)[:n], np.asarray(U)[:n]


def up_mask(plant: DfkiPlant, X, height: float = 0.9) -> np.ndarray:
    """The end effector above height (l1 + l2) (their "height" method)."""
    h = np.array([ee_height(plant, x[0], x[1]) for x in X])
    return h > height * (plant.l1 + plant.l2)


def swingup_time(T, X, plant: DfkiPlant, height: float = 0.9, t_final: float = 10.0) -> float:
    """get_swingup_time(method="height", has_to_stay=True): the start of the last stretch
    above the line, scanned back from the next-to-last sample (their loop); T[-1] when
    that sample is not up (then the run is no success), inf for a run cut short."""
    if T[-1] < 0.99 * t_final:
        return math.inf
    up = up_mask(plant, X, height)
    idx = len(T) - 1
    for i in range(len(up) - 2, 0, -1):
        if up[i]:
            idx = i
        else:
            break
    return float(T[idx])


def energy(X, U) -> float:
    """get_energy: sum |dq tau| over both joints."""
    return float(np.sum(np.abs(np.diff(X[:, 0]) * U[:-1, 0]))
                 + np.sum(np.abs(np.diff(X[:, 1]) * U[:-1, 1])))


def torque_cost(T, U) -> float:
    """get_torque_cost, R = I: sum u' u dt."""
    dt = np.diff(T)
    return float(np.einsum("ij,i,ij->", U[:-1], dt, U[:-1]))


def tau_smoothness(U) -> float:
    """get_tau_smoothness: std of the torque's changes, summed over the joints."""
    return float(np.std(np.diff(U[:, 0])) + np.std(np.diff(U[:, 1])))


def velocity_cost(T, X) -> float:
    """get_velocity_cost, Q = I: sum dq' dq dt."""
    dt = np.diff(T)
    V = X[:, 2:]
    return float(np.einsum("ij,i,ij->", V[:-1], dt, V[:-1]))


def uptime(T, X, plant: DfkiPlant, height: float = 0.9) -> float:
    """get_uptime(method="height"): the time the end effector spends above the line."""
    dt = np.diff(np.asarray(T), prepend=0.0)
    return float(np.sum(dt[up_mask(plant, X, height)]))


#: the simulation v2 leaderboard's criteria and normalisations (calculate_leaderboard_score.py)
V2_NORMS = {"swingup_time": 20.0, "energy": 60.0, "tau_cost": 20.0, "tau_smoothness": 0.1,
            "velocity_cost": 400.0}


def performance_v2(traj, plant: DfkiPlant, t_final: float = 10.0) -> dict:
    """The simulation v2 criteria and score: success (1 - 1/5 sum tanh(pi c / n))."""
    T, X, U = _saved(traj.T, traj.X, traj.U)
    c = {"swingup_time": swingup_time(T, X, plant, t_final=t_final),
         "energy": energy(X, U), "tau_cost": torque_cost(T, U),
         "tau_smoothness": tau_smoothness(U), "velocity_cost": velocity_cost(T, X)}
    success = c["swingup_time"] < T[-1]
    pen = sum(math.tanh(math.pi * c[k] / n) for k, n in V2_NORMS.items())
    c["success"] = bool(success)
    c["score"] = (1.0 - pen / len(V2_NORMS)) if success else 0.0
    return c


def resets_v3(traj, plant: DfkiPlant, t_final: float = 60.0) -> dict:
    """The v3 (ICRA 2025) score: the time up over the run's length."""
    T, X, U = _saved(traj.T, traj.X, traj.U)
    up = uptime(T, X, plant)
    return {"uptime": up, "score": up / t_final}


def criterion_score(successes, rule: str) -> float:
    """benchmark_scores.py: "each" = the fraction of runs that succeeded (model, step
    response, delay, perturbations); "majority" = the fraction of levels where more than
    half of the repetitions succeeded (velocity noise, torque noise). successes: one
    list of booleans per level."""
    if rule == "each":
        flat = [s for level in successes for s in level]
        return sum(flat) / len(flat)
    if rule == "majority":
        return sum(1 for level in successes if np.mean(level) > 0.5) / len(successes)
    raise ValueError(f"rule = {rule!r}: must be 'each' or 'majority'")

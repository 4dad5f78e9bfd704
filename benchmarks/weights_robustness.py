"""Balancing weights against model error and delay, on the linearized loop.

For each weight set (Q diagonal, r), the LQ gain with the integrator (as
pendubot_codegen.design makes it, on the nominal plant) is closed around the
linearization at the mid equilibrium of each plant of a campaign scenario (default
configs/campaigns/mismatch20.toml: every parameter +-20 %), with 0 and 1 sample of
loop delay, and around the nominal plant with 0-3 samples. A loop is counted
unstable when its spectral radius is >= 1. This is the screen that chose the
default weights; the campaigns (docs/controller.md) measure the nonlinear loops.

    python benchmarks/weights_robustness.py [--plants 300] [--scenario S.toml] [--grid]

Prints a markdown table: the paper's weights, the default's, and with --grid the
best 15 of a grid (fewest unstable plants, then stable with the most delay).
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools

import numpy as np

from pendubot_codegen.config import load_config
from pendubot_codegen.linearize import linearize, zoh
from pendubot_codegen.lqr import augment_integrator, dlqr
from pendubot_codegen.model import TRUTH_PARAMS, X_MID, build_model

from pendubot.sim.rig import draw_run
from pendubot.sim.scenario import load_scenario

C_INT = np.array([[1.0, 0.0, 0.0, 0.0]])


def discrete(plant, T):
    A, B = linearize(build_model(plant, 1), X_MID, 0.0)
    return zoh(A, B, T)


def closed_loop(Ad, Bd, K, delay: int) -> np.ndarray:
    """The loop x+ = A x + B u_{k-delay}, u_k = K x_k, with the integrator of q1."""
    At, Bt = augment_integrator(Ad, Bd, C_INT)
    n = At.shape[0]
    if delay == 0:
        return At + Bt @ K
    Acl = np.zeros((n + delay, n + delay))
    Acl[:n, :n] = At
    Acl[:n, n + delay - 1:] = Bt
    Acl[n, :n] = K.ravel()
    for j in range(1, delay):
        Acl[n + j, n + j - 1] = 1.0
    return Acl


def radius(A) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def evaluate(q, r, w_int, nominal, plants):
    Aa, Ba = augment_integrator(*nominal, C_INT)
    Qa = np.zeros((5, 5))
    Qa[:4, :4] = np.diag(q)
    Qa[4, 4] = w_int
    K, _, _ = dlqr(Aa, Ba, Qa, r)
    bad = [sum(radius(closed_loop(Ad, Bd, K, dl)) >= 1 for Ad, Bd in plants) for dl in (0, 1)]
    rad = [radius(closed_loop(*nominal, K, dl)) for dl in range(4)]
    return bad, rad, K.ravel()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", type=int, default=300)
    ap.add_argument("--scenario", default="configs/campaigns/mismatch20.toml")
    ap.add_argument("--grid", action="store_true")
    a = ap.parse_args()
    cfg = load_config()
    T, w_int = cfg.mpc.T, cfg.mpc.integral.weight
    sc = load_scenario(a.scenario)
    plants = []
    for i in range(a.plants):
        spec = draw_run(sc, cfg, i)
        p = dataclasses.replace(cfg.plant, **dict(zip(TRUTH_PARAMS[:11], spec.p[:11])))
        plants.append(discrete(p, T))
    nominal = discrete(cfg.plant, T)
    rows = [("paper", (10, 0, 8, 0), 1.0), ("default", tuple(np.diag(cfg.mpc.Q_array)), cfg.mpc.r)]
    if a.grid:
        grid = []
        for q1, dq1, q2, dq2, r in itertools.product((1, 3, 10), (0.3, 1, 3), (1, 3, 10),
                                                     (0, 0.1, 0.3, 1), (1, 3, 10, 30)):
            bad, rad, _ = evaluate((q1, dq1, q2, dq2), r, w_int, nominal, plants)
            stable_delay = sum(1 for x in rad if x < 1)
            grid.append(((bad[0] + bad[1], -stable_delay), ("grid", (q1, dq1, q2, dq2), r)))
        grid.sort(key=lambda t: t[0])
        rows += [g[1] for g in grid[:15]]
    print(f"{len(plants)} plants of {a.scenario}; integrator weight {w_int:g}")
    print("| weights | Q diagonal (q1, dq1, q2, dq2) | r | unstable, no delay | unstable, 1 sample "
          "| nominal spectral radius, delay 0 / 1 / 2 / 3 | K (q1, dq1, q2, dq2, eps) |")
    print("|---|---|---|---|---|---|---|")
    for name, q, r in rows:
        bad, rad, K = evaluate(q, r, w_int, nominal, plants)
        print(f"| {name} | {', '.join(f'{v:g}' for v in q)} | {r:g} | {bad[0]} | {bad[1]} | "
              f"{' / '.join(f'{x:.4f}' for x in rad)} | {', '.join(f'{v:.2f}' for v in K)} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

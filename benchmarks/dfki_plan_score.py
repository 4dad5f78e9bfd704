"""The simulation v2 score a planned swing-up can reach on DFKI's pendubot: the plan alone.

Their simulation v2 board scores one nominal 10 s swing-up by its swing-up time, energy,
torque cost, torque smoothness and velocity cost (integrations/dfki_scores.py). On the nominal
plant the closed loop tracks the plan to within a few thousandths of that score (measured:
0.6926 predicted against 0.691 for configs/dfki_leaderboard.toml, 0.690 against 0.694 for
its 1.9 s variant), so the score of the plan itself, held as their 500 Hz loop holds ours
(hold "ramp"), then at rest at the top to 10 s, says what a plan of that family can score.
This scans the plan's duration, velocity weight, torque-change weight and arm range
([swingup.plan] duration, velocity_weight, du_weight, arm_range) and prints one row each,
best last:

    python benchmarks/dfki_plan_score.py
    python benchmarks/dfki_plan_score.py --duration 2.0 2.5 --velocity-weight 0.03 0.06 --du-weight 10 30

Each plan is one IPOPT solve (about a second). The configuration is configs/dfki_leaderboard.toml
(--config), its plant being the board's.
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "python"), str(ROOT / "codegen")]

import pendubot_codegen.swingup_plan as SP  # noqa: E402
from pendubot_codegen.config import load_config  # noqa: E402
from pendubot.integrations.dfki_scores import V2_NORMS  # noqa: E402

THEIR_DT = 0.002     # their loop's step (simulation_v2.toml's dfki.run.dt)
T_FINAL = 10.0


def plan_score(cfg, plan=None) -> tuple[dict, float]:
    """Their five measures and the score of cfg's plan (or of plan = (x, u), states and
    torques at cfg's sample time), held linearly over each sample at their 500 Hz, then
    at rest at the top to T_FINAL."""
    if plan is None:
        F = SP.plan_model(cfg)
        M = int(round(cfg.swingup.plan.duration / cfg.mpc.T))
        x, u, _ = SP._solve(cfg, F, M, np.array(SP.equilibrium_state(cfg.task.equilibrium)))
    else:
        x, u = plan
        M = len(u)
    n = int(round(cfg.mpc.T / THEIR_DT))
    U, prev = [], 0.0
    for k in range(M):
        U += [prev + (u[k] - prev) * j / n for j in range(1, n + 1)]
        prev = u[k]
    U = np.array(U + [0.0] * (int(round(T_FINAL / THEIR_DT)) - len(U)))
    t = np.arange(len(U)) * THEIR_DT
    ts = np.arange(M + 1) * cfg.mpc.T
    X = np.array([np.interp(t, ts, x[:, i], right=x[-1, i]) for i in range(4)]).T
    p = cfg.plant
    up = p.l1 * np.sin(X[:, 0]) + p.l2 * np.sin(X[:, 0] + X[:, 2]) > 0.9 * (p.l1 + p.l2)
    i = len(up) - 1
    while i > 0 and up[i - 1]:
        i -= 1
    c = {"swingup_time": float(t[i]),
         "energy": float(np.sum(np.abs(np.diff(X[:, 0]) * U[:-1]))),
         "tau_cost": float(np.sum(U ** 2) * THEIR_DT),
         "tau_smoothness": float(np.std(np.diff(U))),
         "velocity_cost": float(np.sum(X[:, [1, 3]] ** 2) * THEIR_DT)}
    return c, 1.0 - sum(math.tanh(math.pi * c[k] / V2_NORMS[k]) for k in V2_NORMS) / len(V2_NORMS)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "dfki_leaderboard.toml"))
    ap.add_argument("--duration", type=float, nargs="+", default=[1.6, 2.0, 2.5, 3.0])
    ap.add_argument("--velocity-weight", type=float, nargs="+", default=[0.0, 0.03, 0.06])
    ap.add_argument("--du-weight", type=float, nargs="+", default=[3.0, 10.0, 30.0, 100.0])
    ap.add_argument("--arm-range", type=float, nargs="+", default=[1.5])
    a = ap.parse_args(argv)
    cfg0 = load_config(a.config)
    rows = []
    grid = list(itertools.product(a.duration, a.velocity_weight, a.du_weight, a.arm_range))
    for n, (d, vw, duw, ar) in enumerate(grid, 1):
        pl = dataclasses.replace(cfg0.swingup.plan, duration=d, duration_max=d,
                                 velocity_weight=vw, du_weight=duw, arm_range=ar)
        cfg = dataclasses.replace(cfg0, swingup=dataclasses.replace(cfg0.swingup, plan=pl))
        print(f"\r  plan {n}/{len(grid)}", end="", file=sys.stderr, flush=True)
        try:
            c, s = plan_score(cfg)
        except SP.PlanError as exc:
            print(f"\n  duration {d}, velocity weight {vw}, du weight {duw}, arm range {ar}: {exc}",
                  file=sys.stderr)
            continue
        rows.append((s, d, vw, duw, ar, c))
    print(file=sys.stderr)
    rows.sort(key=lambda r: r[0])
    print("| duration s | velocity weight | du weight | arm range rad | swing-up s | energy J | "
          "torque cost | smoothness | velocity cost | score |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for s, d, vw, duw, ar, c in rows:
        print(f"| {d:g} | {vw:g} | {duw:g} | {ar:g} | {c['swingup_time']:.3f} | {c['energy']:.3f} | "
              f"{c['tau_cost']:.3f} | {c['tau_smoothness']:.4f} | {c['velocity_cost']:.1f} | {s:.4f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

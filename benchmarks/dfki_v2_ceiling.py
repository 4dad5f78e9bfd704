"""How high any controller can score on DFKI's simulation v2 board: their score optimised itself.

Their simulation v2 board scores one nominal 10 s swing-up by five measures c_i, each
through 1 - 1/5 sum tanh(pi c_i / n_i) (integrations/dfki_scores.py). A controller's
closed loop is one trajectory of the plant, so the best score over all trajectories from
hanging at rest bounds every controller's. This solves that problem on the board's
plant (configs/dfki_plan_nmpc.toml's model: their parameters, friction zero), as the
plan's transcription does (swingup_plan._solve: RK4 at the controller's 10 ms, the
torque held linearly over each sample at their 500 Hz, within the plan's torque and
rate fractions, ending at the top at rest), with their score as the objective:

    min  sum_i tanh(pi c_i / n_i),   c = (rise time, |work|, int u^2, std du, int dq^2),

the rise time fixed per solve (the tip above 0.9 (l1 + l2) from that sample on, their
swing-up time) and swept, |work| smoothed (sqrt(w^2 + 1e-10)). Each solve starts from the
family plan of benchmarks/dfki_plan_score.py (duration, velocity weight) and is scored
afterwards by that benchmark's exact measures. IPOPT finds local optima: the best row
is a lower bound on the ceiling (what some trajectory reaches).

    python benchmarks/dfki_v2_ceiling.py
    python benchmarks/dfki_v2_ceiling.py --duration 2.2 2.6 --rise 1.25 1.3 1.4

Each solve takes one to three minutes here (IPOPT, up to 500 iterations).
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import sys
from pathlib import Path

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "python"), str(ROOT / "codegen"), str(ROOT / "benchmarks")]

import pendubot_codegen.swingup_plan as SP  # noqa: E402
from pendubot_codegen.config import load_config  # noqa: E402
from pendubot.integrations.dfki_scores import V2_NORMS  # noqa: E402

import dfki_plan_score as PS  # noqa: E402

HEIGHT = 0.9          # their swing-up height, a fraction of l1 + l2
HEIGHT_MARGIN = 5e-3  # m above it in the problem, so the 500 Hz interpolation stays above


def optimise(cfg, rise: float, guess: tuple[np.ndarray, np.ndarray]):
    """The trajectory of cfg's plan problem that maximises their score, rise time fixed;
    None when IPOPT does not converge."""
    m, p, pl = cfg.mpc, cfg.plant, cfg.swingup.plan
    T, M = m.T, int(round(pl.duration / m.T))
    F = SP.plan_model(cfg)
    x0 = SP.equilibrium_state(SP.START)
    xf = SP.plan_target(x0, np.array(SP.equilibrium_state(cfg.task.equilibrium)))
    opti, X, U, dU = SP.plan_problem(cfg, F, M, x0, xf)
    tip = p.l1 * ca.sin(X[0, :]) + p.l2 * ca.sin(X[0, :] + X[2, :])
    opti.subject_to(tip[int(round(rise / T)):] >= HEIGHT * (p.l1 + p.l2) + HEIGHT_MARGIN)
    n = int(round(T / PS.THEIR_DT))            # their steps per sample (the linear hold)
    N = int(round(PS.T_FINAL / PS.THEIR_DT))   # their steps in the run
    prev = ca.horzcat(0, U[:-1])
    c = {"swingup_time": rise,
         "energy": ca.sum2(ca.sqrt((U * (X[0, 1:] - X[0, :-1])) ** 2 + 1e-10)),
         "tau_cost": sum(ca.sumsqr(prev + (U - prev) * j / n) for j in range(1, n + 1)) * (T / n),
         # std of their 500 Hz torque steps: each sample's change in n equal steps, zero
         # after the plan (their mean step is ~0: the run starts and ends at u = 0)
         "tau_smoothness": ca.sqrt(ca.sumsqr(dU) / (n * N) + 1e-12),
         "velocity_cost": (ca.sumsqr(X[1, :]) + ca.sumsqr(X[3, :])) * T}
    opti.minimize(sum(ca.tanh(math.pi * c[k] / V2_NORMS[k]) for k in V2_NORMS))
    opti.set_initial(X, guess[0].T)
    opti.set_initial(U, guess[1].reshape(1, -1))
    opti.solver("ipopt", {"print_time": False},
                {"print_level": 0, "sb": "yes", "max_iter": 500, "tol": 1e-8})
    try:
        sol = opti.solve()
    except RuntimeError:
        return None
    return np.array(sol.value(X), float).T, np.array(sol.value(U), float).ravel()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "dfki_plan_nmpc.toml"))
    ap.add_argument("--duration", type=float, nargs="+", default=[2.2, 2.6],
                    help="plan durations, s (each with its family plan as the start)")
    ap.add_argument("--velocity-weight", type=float, nargs="+", default=[0.045],
                    help="the family plans' velocity weights (starting points)")
    ap.add_argument("--rise", type=float, nargs="+", default=[1.3],
                    help="rise times, s (their swing-up time, fixed per solve)")
    a = ap.parse_args(argv)
    cfg0 = load_config(a.config)
    rows = []
    grid = list(itertools.product(a.duration, a.velocity_weight, a.rise))
    for i, (d, vw, rise) in enumerate(grid, 1):
        print(f"  solve {i}/{len(grid)}: duration {d:g} s, velocity weight {vw:g}, rise {rise:g} s",
              file=sys.stderr, flush=True)
        # the family's best torque-change weight (dfki_plan_score.py); an arm range that
        # does not bind
        pl = dataclasses.replace(cfg0.swingup.plan, duration=d, duration_max=d,
                                 velocity_weight=vw, du_weight=30.0, arm_range=3.0)
        cfg = dataclasses.replace(cfg0, swingup=dataclasses.replace(cfg0.swingup, plan=pl))
        try:
            F = SP.plan_model(cfg)
            M = int(round(d / cfg.mpc.T))
            xg, ug, _ = SP._solve(cfg, F, M, np.array(SP.equilibrium_state(cfg.task.equilibrium)))
        except SP.PlanError as exc:
            print(f"    no family plan: {exc}", file=sys.stderr)
            continue
        fam = PS.plan_score(cfg, (xg, ug))
        best = optimise(cfg, rise, (xg, ug))
        opt = PS.plan_score(cfg, best) if best is not None else None
        rows.append((d, vw, rise, fam, opt))
    print("| duration s | velocity weight | rise s | family plan's score | optimised: swing-up s | "
          "energy J | torque cost | smoothness | velocity cost | score |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for d, vw, rise, fam, opt in rows:
        if opt is None:
            print(f"| {d:g} | {vw:g} | {rise:g} | {fam[1]:.4f} | IPOPT did not converge | | | | | |")
            continue
        c, s = opt
        print(f"| {d:g} | {vw:g} | {rise:g} | {fam[1]:.4f} | {c['swingup_time']:.3f} | "
              f"{c['energy']:.3f} | {c['tau_cost']:.3f} | {c['tau_smoothness']:.4f} | "
              f"{c['velocity_cost']:.1f} | {s:.4f} |")
    scores = [r[4][1] for r in rows if r[4] is not None]
    if scores:
        print(f"\nbest score found: {max(scores):.4f} (a local optimum: a lower bound on the ceiling)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

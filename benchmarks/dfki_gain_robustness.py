"""How far the balancing gain's linear loop holds DFKI's robustness board's pendulum.

Their model criterion moves one pendulum parameter at a time (b2 -0.1..0.1 N m s; m2, m2 r2,
I2 0.75..1.25 x, I about the axis kept as their check_modelpar_robustness does). This
linearizes their plant (friction and motor inertia 0 otherwise) at the configuration's
equilibrium for each of those 21 values, discretizes it at T and prints, for the
configuration's balancing gain K (the DARE's, with the integrator: eq. 15, 27), the largest
closed-loop |eigenvalue| of A + B K per parameter (above 1: the loop is unstable there, and
the MPC, which is K near the equilibrium, with it). Then the same worst case over a scan of LQ
weights, Q diagonal on (q1, dq1, q1 + q2, dq1 + dq2) (the arm and the pendulum's absolute angle
and rate) and r, best rows last; and a gain searched directly (Nelder-Mead on K) for the worst
case, which need not be LQ-optimal for any weights:

    python benchmarks/dfki_gain_robustness.py
    python benchmarks/dfki_gain_robustness.py --config configs/dfki_leaderboard.toml --no-search
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "python"), str(ROOT / "codegen")]

from pendubot_codegen import lqr, task  # noqa: E402
from pendubot_codegen.config import load_config  # noqa: E402
from pendubot_codegen.design import make_design  # noqa: E402
from pendubot_codegen.linearize import linearize, zoh  # noqa: E402
from pendubot_codegen.model import build_model  # noqa: E402

PARAMS = ("b2", "m2", "m2r2", "I2")


def variants(p0):
    """(name, value, Plant) of their model criterion's pendulum sweeps (ours: I about the
    centroid = theirs about the axis - m r^2)."""
    I2ax = p0.I2 + p0.m2 * p0.lc2 ** 2
    for b2 in np.linspace(-0.1, 0.1, 21):
        yield "b2", b2, dataclasses.replace(p0, b2=b2)
    for f in np.linspace(0.75, 1.25, 21):
        m2, r2 = p0.m2 * f, p0.lc2 * f
        yield "m2", f, dataclasses.replace(p0, m2=m2, I2=I2ax - m2 * p0.lc2 ** 2)
        yield "m2r2", f, dataclasses.replace(p0, lc2=r2, I2=I2ax - p0.m2 * r2 ** 2)
        yield "I2", f, dataclasses.replace(p0, I2=I2ax * f - p0.m2 * p0.lc2 ** 2)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "dfki_leaderboard.toml"))
    ap.add_argument("--no-search", action="store_true", help="skip the direct search for K")
    a = ap.parse_args(argv)
    cfg = load_config(a.config)
    d = make_design(cfg)
    x_ref, T = task.x_ref(cfg.task.equilibrium), cfg.mpc.T
    integral = cfg.mpc.integral.enabled

    def AB(p):
        Ad, Bd = zoh(*linearize(build_model(p), x_ref, 0.0), T)
        return lqr.augment_integrator(Ad, Bd, np.array([[1.0, 0, 0, 0]])) if integral else (Ad, Bd)

    cases = [(n, v, AB(p)) for n, v, p in variants(cfg.plant) if p.I2 > 0]
    A0, B0 = AB(cfg.plant)
    nx = A0.shape[0]

    def worst(K):
        out = {}
        for n, _, (A, B) in cases:
            out[n] = max(out.get(n, 0.0), float(np.abs(np.linalg.eigvals(A + B @ K)).max()))
        return out

    def row(label, w):
        print(f"| {label} | " + " | ".join(f"{w[n]:.4f}" for n in PARAMS) + f" | {max(w.values()):.4f} |")

    print(f"{cfg.source}: max |eig(A + B K)| over each sweep of their model criterion")
    print("| gain | " + " | ".join(PARAMS) + " | worst |")
    print("|---|" + "---|" * (len(PARAMS) + 1))
    row("the configuration's K", worst(d.K))
    print("per b2 (-0.1 .. 0.1):", " ".join(f"{float(np.abs(np.linalg.eigvals(A + B @ d.K)).max()):.4f}"
                                      for n, _, (A, B) in cases if n == "b2"))
    C = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [1, 0, 1, 0], [0, 1, 0, 1]], float)
    grid = [0.1, 1.0, 10.0, 100.0, 1000.0]
    scan = []
    for w4 in itertools.product(grid, grid, grid, grid):
        for r in (0.1, 1.0, 10.0):
            Q = np.zeros((nx, nx))
            Q[:4, :4] = C.T @ np.diag(w4) @ C
            if integral:
                Q[4, 4] = cfg.mpc.integral.weight
            K, _, _ = lqr.dlqr(A0, B0, Q, r)
            scan.append((max(worst(K).values()), w4, r, K))
    scan.sort(key=lambda s: s[0], reverse=True)
    print("\nLQ weights (Q = C' diag(w) C on q1, dq1, q1 + q2, dq1 + dq2; the integrator's weight "
          "as configured), the 5 best of", len(scan))
    print("| w | r | worst | K |")
    print("|---|---|---|---|")
    for s, w4, r, K in scan[-5:]:
        print(f"| {w4} | {r:g} | {s:.4f} | {np.round(K.ravel(), 2).tolist()} |")
    if not a.no_search:
        from scipy.optimize import minimize
        best = None
        for seed in range(5):
            k0 = d.K.ravel() * (1 + (0.3 * np.random.default_rng(seed).standard_normal(nx) if seed else 0))
            res = minimize(lambda k: max(worst(k.reshape(1, nx)).values()), k0, method="Nelder-Mead",
                           options={"maxiter": 6000, "xatol": 1e-7, "fatol": 1e-9})
            if best is None or res.fun < best.fun:
                best = res
        print("\nK searched for the worst case (Nelder-Mead from the configuration's K, 5 starts):")
        row(f"K = {np.round(best.x, 2).tolist()}", worst(best.x.reshape(1, nx)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

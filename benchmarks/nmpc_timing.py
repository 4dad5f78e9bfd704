"""The NMPC's SQP-RTI in Python: phase times and QP iterations along a closed loop, the
Riccati interior-point QP against the condensed QP into DAQP, and the RTI's gap to the
converged NLP (IPOPT) along the same loop (reported, not asserted).

    python benchmarks/nmpc_timing.py [--config configs/paper.toml] [--duration 3] [--N 50 100]
                                     [--gap-every 25] [--sweep]

The loop: the paper's plant (nominal, RK4 with 20 substeps) from mid (-pi/2, 0, pi, 0) to
the top (pi/2, 0, 0, 0), [nmpc]'s weights and bounds (defaults: Q = diag(1, 1, 1, 0.1),
R = 10, the DARE's P, |u| <= 1, |du| <= 0.5 per sample, dt = 0.01 s, 1 RK4 step). These are
Python times on a shared machine: the C targets of issue 20 are for generated C, not these.
--sweep adds the trade-off of horizon, interval and substeps (Riccati IPM): reach time, the
torque's peak, the phases' medians, the QP iterations.
"""
from __future__ import annotations

import argparse
import platform

import numpy as np

from pendubot_codegen.config import load_config

from pendubot.nmpc.closed_loop import reach_time, run_closed_loop
from pendubot.nmpc.nlp import solve_nlp
from pendubot.nmpc.problem import equilibrium_reference, ocp_from_config
from pendubot.nmpc.rti import Rti

MID = np.array([-np.pi / 2, 0.0, np.pi, 0.0])


def rti_gap(ocp, run, ref, every: int):
    """At every `every`-th sample's state (with the torque applied before it): |u_0 of the
    RTI - u_0 of IPOPT's converged NLP|, IPOPT started from the RTI's plan (so that both
    describe the same local solution)."""
    gaps = []
    for k in range(0, len(run.u), every):
        u_prev = run.u[k - 1] if k else 0.0
        nlp = solve_nlp(ocp, ref, run.x[k], u_prev, guess=(run.plan_x[k], run.plan_u[k]))
        if nlp.status == "Solve_Succeeded":
            gaps.append((k * ocp.dt, abs(run.u[k] - nlp.u[0])))
    return np.array(gaps)


SWEEP = [  # (N, dt, substeps): the horizon in samples and seconds, the integration accuracy
    (20, 0.01, 1), (30, 0.01, 1), (50, 0.01, 1), (50, 0.01, 2), (100, 0.01, 1),
    (25, 0.02, 1), (25, 0.02, 2), (50, 0.02, 2),
]


def sweep(cfg, ref, duration: float) -> None:
    print("\n| N | dt (s) | substeps | horizon (s) | within 0.05 rad from (s) | max abs(u) | "
          "prep / feedback median (ms) | QP iterations median / max | QPs not solved |")
    print("|" + "---|" * 9)
    for N, dt, sub in SWEEP:
        ocp = ocp_from_config(cfg, N=N, dt=dt, substeps=sub)
        run = run_closed_loop(ocp, MID, lambda k: ref, int(round(duration / dt)))
        print(f"| {N} | {dt:g} | {sub} | {N * dt:g} | {reach_time(run, ref.x):.2f} | "
              f"{np.abs(run.u).max():.4f} | {1e3 * np.median(run.prep_s[1:]):.2f} / "
              f"{1e3 * np.median(run.feedback_s):.2f} | {np.median(run.qp_iterations):.0f} / "
              f"{run.qp_iterations.max()} | {int(np.sum(run.qp_status != 0))} |")
    print("(the rate bound stays [nmpc] du per sample: at dt = 0.02 s half the torque rate per second; "
          "the plant is always simulated with 20 RK4 steps per sample)")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/paper.toml")
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--N", type=int, nargs="+", default=[50, 100])
    ap.add_argument("--gap-every", type=int, default=25)
    ap.add_argument("--sweep", action="store_true")
    a = ap.parse_args(argv)
    cfg = load_config(a.config)
    ref = equilibrium_reference("up-up")
    print(f"NMPC SQP-RTI in Python ({platform.python_implementation()} {platform.python_version()},"
          f" numpy + CasADi), {a.config}, mid -> top, {a.duration:g} s closed loop")
    print("PYTHON TIMES: the issue's targets (median <= 50 us at N = 50) are for the generated "
          "C, which does not exist yet; these measure the reference, not the controller.\n")
    head = ("| N | QP | prep median / max (ms) | feedback median / max (ms) | QP iterations "
            "median / max | angles within 0.05 rad (state norm < 0.05) from (s) | max abs(u) (N m) |")
    print(head)
    print("|" + "---|" * 7)
    runs = {}
    for N in a.N:
        for solver in ("riccati", "daqp"):
            ocp = ocp_from_config(cfg, N=N, qp_solver=solver)
            samples = int(round(a.duration / ocp.dt))
            run = run_closed_loop(ocp, MID, lambda k: ref, samples)
            runs[(N, solver)] = (ocp, run)
            bad = int(np.sum(run.qp_status != 0))
            tp, tf = 1e3 * run.prep_s[1:], 1e3 * run.feedback_s
            reach = f"{reach_time(run, ref.x):.2f} ({reach_time(run, ref.x, measure='state'):.2f})"
            print(f"| {N} | {'Riccati IPM' if solver == 'riccati' else 'condensed DAQP'} | "
                  f"{np.median(tp):.2f} / {tp.max():.2f} | {np.median(tf):.2f} / {tf.max():.2f} | "
                  f"{np.median(run.qp_iterations):.0f} / {run.qp_iterations.max()} | "
                  f"{reach} | {np.abs(run.u).max():.6f} |"
                  + (f" ({bad} QPs not solved)" if bad else ""))
    for N in a.N:
        _, r1 = runs[(N, "riccati")]
        _, r2 = runs[(N, "daqp")]
        print(f"\nN = {N}: the two QP solvers' closed loops differ by at most "
              f"{np.abs(r1.u - r2.u).max():.2e} N m in u and {np.abs(r1.x - r2.x).max():.2e} in x")
    ocp, run = runs[(a.N[0], "riccati")]
    gaps = rti_gap(ocp, run, ref, a.gap_every)
    g = gaps[:, 1]
    print(f"RTI vs IPOPT (N = {a.N[0]}): |u0_RTI - u0_NLP| at {len(g)} states of the loop "
          f"(every {a.gap_every} samples, IPOPT from the RTI's plan): median {np.median(g):.2e}, "
          f"max {g.max():.2e} N m; by time: "
          + ", ".join(f"{t:.2f} s {v:.1e}" for t, v in gaps))
    # the RTI iterated on one state (no shift) is Gauss-Newton SQP: its fixed point is the NLP's
    x0, it_ocp = MID, ocp_from_config(cfg, N=a.N[0])
    rti = Rti(it_ocp, ref)
    rti.reset(x0, 0.0)
    for _ in range(60):
        rti.iterate(x0, 0.0)
    nlp = solve_nlp(it_ocp, ref, x0, 0.0, guess=(rti.Zb[:, :4], rti.Zb[:-1, 4] + rti.Vb[:, 0]))
    u_rti = rti.Zb[:-1, 4] + rti.Vb[:, 0]
    print(f"RTI iterated 60 times at mid vs IPOPT from its result ({nlp.status}): "
          f"max |u| gap {np.abs(u_rti - nlp.u).max():.2e} N m")
    if a.sweep:
        sweep(cfg, ref, a.duration)


if __name__ == "__main__":
    main()

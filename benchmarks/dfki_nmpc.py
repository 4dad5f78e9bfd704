"""The NMPC (the RTI of python/pendubot/nmpc, or its C: runtime_c/pdb_nmpc.c) behind DFKI's
controller interface on one of their benchmarks (configs/campaigns/dfki/*.toml), with its
horizon, interval, weights and rate bound given here instead of by a configuration: the
sweep that chose configs/dfki_nmpc.toml's [nmpc]. The controller is the pipeline's
(nmpc/route_controller.regulator: the reference at the nearest turns, moved after a spin,
the RTI restarted after failed QPs and at each of their restarts); its state is their
measured x (--rates state) or the EKF of a built library on the angles (--rates ekf).

    python benchmarks/dfki_nmpc.py --scenario configs/campaigns/dfki/simulation_v3.toml --runs 5 \\
        --N 100 --dt 0.01 --du 6 --Q 300,1,300,1 [--qp-max-iter 200 --spin-rate 30 --spin-kd 1]
    python benchmarks/dfki_nmpc.py --backend python --scenario configs/campaigns/dfki/simulation_v3.toml --runs 1

Prints the leaderboard table of the runs (--runs N: the first N of the scenario; the Python
RTI takes about 10 ms a sample, the C about 0.1 ms). The same controller from a
configuration: `pendubot campaign --config configs/dfki_nmpc.toml --generated DIR --scenario ...`.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "python"))
sys.path.insert(0, str(ROOT / "codegen"))

from pendubot.integrations.dfki_benchmark import (load_dfki_scenario, run_one, summarize,  # noqa: E402
                                                  table_lines)
from pendubot.integrations.double_pendulum import PendubotController  # noqa: E402
from pendubot.nmpc.problem import equilibrium_reference, ocp_from_config  # noqa: E402
from pendubot.nmpc.route import CRti, PythonRti  # noqa: E402
from pendubot.nmpc.route_controller import regulator  # noqa: E402
from pendubot_codegen.config import load_config  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "dfki_pendubot.toml"))
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--runs", type=int, default=None, help="the first N runs (default: all)")
    ap.add_argument("--N", type=int, default=50)
    ap.add_argument("--dt", type=float, default=0.02)
    ap.add_argument("--R", type=float, default=1.0)
    ap.add_argument("--Q", default="1,1,1,0.1", help="Q's diagonal (q1, dq1, q2, dq2)")
    ap.add_argument("--du", type=float, default=1.0, help="rate bound, N m per NMPC interval")
    ap.add_argument("--spin-rate", type=float, default=0.0, help="[nmpc] spin_rate, rad/s (0: no brake)")
    ap.add_argument("--spin-kd", type=float, default=1.0, help="[nmpc] spin_kd, N m s/rad")
    ap.add_argument("--qp-max-iter", type=int, default=None, help="[nmpc] qp_max_iter (default: --config's)")
    ap.add_argument("--hold", default="zoh")
    ap.add_argument("--backend", choices=("python", "c"), default="c")
    ap.add_argument("--rates", choices=("state", "ekf"), default="state",
                    help="ekf: the angles into the EKF of --est-lib (`pendubot build` of --config)")
    ap.add_argument("--est-lib", default=None, help="libpdb.so of `pendubot build` for --config")
    ap.add_argument("--build", default="out/dfki-nmpc", help="where the C NMPC is generated and built")
    a = ap.parse_args(argv)
    cfg = load_config(a.config)
    lim = cfg.mpc.u_max
    Q = np.diag([float(v) for v in a.Q.split(",")])
    if Q.shape != (4, 4):
        ap.error(f"--Q = {a.Q!r}: four numbers, the diagonal")
    extra = {} if a.qp_max_iter is None else {"qp_max_iter": a.qp_max_iter}
    ocp = ocp_from_config(cfg, N=a.N, dt=a.dt, R=a.R, Q=Q, u_min=-lim, u_max=lim,
                          du_min=-a.du, du_max=a.du, **extra)
    ref = equilibrium_reference(cfg.task.equilibrium)
    if a.rates == "ekf" and a.est_lib is None:
        ap.error("--rates ekf needs --est-lib")
    est = None
    if a.rates == "ekf":
        from pendubot.cside.estimator_binding import CEstimator
        est = CEstimator(a.est_lib)
    rti = CRti(ocp, ref, Path(a.build)) if a.backend == "c" else PythonRti(ocp, ref)
    reg = regulator(rti, cfg.task.equilibrium, cfg.mpc.T, ocp.dt, est,
                    (ocp.u_min, ocp.u_max, ocp.du_min, ocp.du_max), spin=(a.spin_rate, a.spin_kd))
    ctl = PendubotController(reg, cfg.mpc.T, measure="angles" if est else "state", hold=a.hold)
    sc = load_dfki_scenario(a.scenario)
    specs = sc.specs()[:a.runs] if a.runs else sc.specs()
    print(f"NMPC ({a.backend}) N = {a.N}, dt = {a.dt} s, Q = diag({a.Q}), R = {a.R}, |du| <= {a.du}, "
          f"QP iterations <= {ocp.qp_max_iter}, spin brake {a.spin_rate} rad/s / {a.spin_kd}, "
          f"hold {a.hold}, rates {a.rates}, on {sc.name}: {len(specs)} runs")
    t0 = time.perf_counter()
    rows = [run_one(sc, spec, ctl) for spec in specs]
    s = summarize(sc, rows)
    print("\n".join(table_lines(sc, s, f"NMPC ({a.backend})")[:3]))
    if "score_mean" in s:
        print(f"mean score over the {len(rows)} runs {s['score_mean']:.3f}")
    if sc.kind == "robustness" and s.get("criteria"):
        for name, c in s["criteria"].items():
            bad = [f"{lv['label']} {lv['value']:.3g}" for lv in c["levels"] if lv["rate"] <= 0.5]
            print(f"  {name}: {c['score']:.3f}" + (f"; failing levels: {', '.join(bad)}" if bad else ""))
    print(f"{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

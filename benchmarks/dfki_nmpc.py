"""The NMPC (the RTI of python/pendubot/nmpc, or its C: runtime_c/pdb_nmpc.c) behind DFKI's
controller interface, on one of their benchmarks (configs/campaigns/dfki/*.toml): what the
NMPC scores there before it is a controller kind of the pipeline. The RTI is re-initialised
at a restart; its state is their measured x (--rates state) or the angles with backward
differences over the NMPC's interval (--rates difference).

    python benchmarks/dfki_nmpc.py --backend c --scenario configs/campaigns/dfki/robustness_v2.toml
    python benchmarks/dfki_nmpc.py --backend python --scenario configs/campaigns/dfki/simulation_v3.toml --runs 1

Prints the leaderboard table of the runs (--runs N: the first N of the scenario; the Python
RTI takes about 10 ms a sample, the C about 0.1 ms).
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
from pendubot.nmpc.rti import Rti  # noqa: E402
from pendubot_codegen.config import load_config  # noqa: E402


class NmpcAsC:
    """The RTI (Python or C) with the C controller's step/reset, for PendubotController."""

    def __init__(self, ocp, ref, backend: str, rates: str, build_dir: Path, est_lib=None):
        self.ref, self.dt, self.rates, self.backend = ref, ocp.dt, rates, backend
        if rates == "ekf":   # the linear MPC library's EKF (pdb_estimator.h), fed our torque
            from pendubot.cside.estimator_binding import CEstimator
            self.est = CEstimator(est_lib)
        if backend == "c":
            from pendubot.cside.nmpc_cbinding import CNmpc, build_for
            lib, _ = build_for(ocp, ref, build_dir)
            self.c = CNmpc(lib)
        else:
            self.rti = Rti(ocp, ref)
        self.reset()

    def reset(self):
        self.u, self.fresh, self.q = 0.0, True, None
        if self.rates == "ekf":
            self.est.reset()

    def step(self, x):
        x = np.asarray(x, float).copy()
        if self.rates == "ekf":
            xh = self.est.measure(np.array([x[0], x[2]]), self.u)
            x = xh if np.all(np.isfinite(xh)) else x
        elif self.rates == "difference":
            q = (x[0], x[2])
            x[1] = 0.0 if self.q is None else (q[0] - self.q[0]) / self.dt
            x[3] = 0.0 if self.q is None else (q[1] - self.q[1]) / self.dt
            self.q = q
        if self.backend == "c":
            if self.fresh:
                self.c.reset(x, 0.0, self.ref)
            u = self.c.step(x, self.ref).u
        else:
            if self.fresh:
                self.rti.reset(x, 0.0)
            u = self.rti.step(x, self.u).u
        self.fresh = False
        u_prev, self.u = self.u, float(u) if np.isfinite(u) else 0.0
        if self.rates == "ekf":
            self.est.after_step(self.u, u_prev)
        return type("Step", (), {"u": self.u})()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "dfki_pendubot.toml"))
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--runs", type=int, default=None, help="the first N runs (default: all)")
    ap.add_argument("--N", type=int, default=50)
    ap.add_argument("--dt", type=float, default=0.02)
    ap.add_argument("--R", type=float, default=1.0)
    ap.add_argument("--du", type=float, default=1.0, help="rate bound, N m per sample")
    ap.add_argument("--hold", default="zoh")
    ap.add_argument("--backend", choices=("python", "c"), default="c")
    ap.add_argument("--rates", choices=("state", "difference", "ekf"), default="state",
                    help="ekf: the angles into the EKF of the linear MPC's library (--est-lib; its T "
                         "must be --dt)")
    ap.add_argument("--est-lib", default=None, help="libpdb.so of `pendubot build` for --config")
    ap.add_argument("--build", default="out/dfki-nmpc", help="where the C NMPC is generated and built")
    a = ap.parse_args(argv)
    cfg = load_config(a.config)
    lim = cfg.mpc.u_max
    ocp = ocp_from_config(cfg, N=a.N, dt=a.dt, R=a.R, u_min=-lim, u_max=lim,
                          du_min=-a.du, du_max=a.du)
    ref = equilibrium_reference(cfg.task.equilibrium)
    if a.rates == "ekf" and (a.est_lib is None or abs(a.dt - cfg.mpc.T) > 1e-12):
        ap.error(f"--rates ekf needs --est-lib and --dt = the configuration's T ({cfg.mpc.T})")
    ctl = PendubotController(NmpcAsC(ocp, ref, a.backend, a.rates, Path(a.build), a.est_lib), a.dt,
                             measure="state", hold=a.hold)
    sc = load_dfki_scenario(a.scenario)
    specs = sc.specs()[:a.runs] if a.runs else sc.specs()
    print(f"NMPC ({a.backend}) N = {a.N}, dt = {a.dt} s, R = {a.R}, |du| <= {a.du}, hold {a.hold}, "
          f"rates {a.rates}, on {sc.name}: {len(specs)} runs")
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

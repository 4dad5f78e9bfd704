"""The Python NMPC reference (python/pendubot/nmpc, the RTI) behind DFKI's controller
interface, on one of their benchmarks (configs/campaigns/dfki/*.toml): what the NMPC would
score there before its C exists. Slow (the RTI in Python: about 10 ms a sample), so a few
runs; the full-state measurement (their x), the RTI re-initialised at a restart.

    python benchmarks/dfki_nmpc_python.py --scenario configs/campaigns/dfki/simulation_v3.toml --runs 2
    python benchmarks/dfki_nmpc_python.py --scenario configs/campaigns/dfki/simulation_v2.toml --hold ramp

Prints one line per run (success, score, wall time) and the mean.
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

from pendubot.integrations.dfki_benchmark import load_dfki_scenario, run_one  # noqa: E402
from pendubot.integrations.double_pendulum import PendubotController  # noqa: E402
from pendubot.nmpc.problem import equilibrium_reference, ocp_from_config  # noqa: E402
from pendubot.nmpc.rti import Rti  # noqa: E402
from pendubot_codegen.config import load_config  # noqa: E402


class RtiAsC:
    """The RTI with the C controller's step/reset, so PendubotController can drive it."""

    def __init__(self, ocp, ref):
        self.rti, self.u, self.fresh = Rti(ocp, ref), 0.0, True

    def reset(self):
        self.u, self.fresh = 0.0, True

    def step(self, x):
        if self.fresh:
            self.rti.reset(np.asarray(x), 0.0)
            self.fresh = False
        self.u = float(self.rti.step(np.asarray(x), self.u).u)
        return type("Step", (), {"u": self.u})()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "dfki_pendubot.toml"))
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--N", type=int, default=50)
    ap.add_argument("--dt", type=float, default=0.02)
    ap.add_argument("--R", type=float, default=1.0)
    ap.add_argument("--du", type=float, default=1.0, help="rate bound, N m per sample")
    ap.add_argument("--hold", default="zoh")
    a = ap.parse_args(argv)
    cfg = load_config(a.config)
    lim = cfg.mpc.u_max
    ocp = ocp_from_config(cfg, N=a.N, dt=a.dt, R=a.R, u_min=-lim, u_max=lim,
                          du_min=-a.du, du_max=a.du)
    ctl = PendubotController(RtiAsC(ocp, equilibrium_reference(cfg.task.equilibrium)), a.dt,
                             measure="state", hold=a.hold)
    sc = load_dfki_scenario(a.scenario)
    scores = []
    print(f"NMPC (Python RTI) N = {a.N}, dt = {a.dt} s, R = {a.R}, |du| <= {a.du}, hold {a.hold}, "
          f"on {sc.name}")
    for spec in sc.specs()[:a.runs]:
        t0 = time.perf_counter()
        r = run_one(sc, spec, ctl)
        scores.append(r.get("score", float(r["success"])))
        extra = {k: round(r[k], 3) for k in ("swingup_time", "energy", "tau_cost",
                                             "tau_smoothness", "velocity_cost", "uptime") if k in r}
        print(f"  run {spec}: success {r['success']}, score {scores[-1]:.3f} {extra} "
              f"({time.perf_counter() - t0:.0f} s)")
    print(f"mean score {np.mean(scores):.3f} over {len(scores)} runs")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""How long `pendubot identify` takes on a 60 s experiment at 100 Hz (issue 12's target:
within 2 minutes on this machine), and how accurate it is there.

    python benchmarks/identify_time.py [--duration 60] [--kind multisine] [--repeat 1]

The experiment is simulated on an independent truth (each parameter off by its own
factor, a rig's friction) with 8000 counts/rev and 2e-4 rad noise; the time is the
whole command (load, validate, IPOPT, covariance, held-out simulation, figure, TOML).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time
from pathlib import Path

from pendubot.ident import excitation as X
from pendubot.ident.command import run_identify
from pendubot.ident.estimator import Options
from pendubot.ident.mapping import IDENT_PARAMS, identifiable
from pendubot_codegen.config import load_config


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--kind", choices=X.KINDS, default="multisine")
    ap.add_argument("--repeat", type=int, default=1)
    a = ap.parse_args()
    cfg = load_config()
    p = cfg.plant
    truth = dataclasses.replace(p, m1=p.m1 * 1.12, l1=p.l1 * 0.95, lc1=p.lc1 * 0.9, I1=p.I1 * 1.18,
                                m2=p.m2 * 0.87, lc2=p.lc2 * 1.09, I2=p.I2 * 1.14, b1=0.093, b2=1.6e-3)
    coulomb = (0.022, 9e-4)
    want = identifiable(truth, coulomb)
    rec = X.simulate_experiment(cfg, X.ExcitationSpec(kind=a.kind, duration=a.duration, seed=3),
                                X.truth_vector(truth, coulomb),
                                X.Sensor(counts=(8000.0, 8000.0), noise=(2e-4, 2e-4), seed=7))
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "experiment.csv"
        X.write_csv(rec, csv)
        times = []
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            rc, lines, res = run_identify(cfg, [csv], Options(), Path(tmp) / "out")
            times.append(time.perf_counter() - t0)
    s = res.solver
    print(f"identify on {len(rec.u)} samples ({len(rec.u) * rec.T:g} s at {1 / rec.T:g} Hz, {a.kind}), "
          f"{os.cpu_count()} cores; fit {res.fit_samples[0]} samples, held out {len(rec.u) - res.fit_samples[0]}")
    print(f"{'':<22}{'seconds':>9}")
    print(f"{'whole command':<22}{min(times):>9.1f}" + (f"   (of {a.repeat}: max {max(times):.1f})" if a.repeat > 1 else ""))
    print(f"{'  IPOPT':<22}{s['wall_s']:>9.1f}   {s['iterations']} iterations, {s['variables']} variables, "
          f"{s['constraints']} constraints, {s['residuals']} residuals")
    print(f"{'  the rest':<22}{min(times) - s['wall_s']:>9.1f}   covariance, held-out simulation, figure, TOML")
    print(f"target: within 120 s: {'yes' if max(times) <= 120 else 'NO'}")
    print(f"{'parameter':<10}{'estimate':>12}{'truth':>12}{'error':>9}{'std err':>10}{'|err|/se':>9}")
    for n in IDENT_PARAMS:
        e, t, se = res.estimate[n], want[n], res.se[n]
        rel = f"{100 * (e / t - 1):>8.2f}%" if t else f"{e - t:>+9.1e}"   # the offset is 0 here: absolute
        print(f"{n:<10}{e:>12.6g}{t:>12.6g}{rel}{se:>10.2g}{abs(e - t) / se:>9.2f}")


if __name__ == "__main__":
    main()

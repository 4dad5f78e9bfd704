"""The accuracy rows of docs/identify.md: the seeded cases of tests/test_identify.py and
tests/test_identify_offset.py (the same truths, experiments and options), each identified
once, with the largest error and the largest |error| / standard error.

    python benchmarks/identify_accuracy.py

Errors are relative, except for an offset whose truth is 0 (absolute, N m).
"""
from __future__ import annotations

import dataclasses

from pendubot.ident import excitation as X
from pendubot.ident.data import Experiment
from pendubot.ident.estimator import Options, estimate
from pendubot.ident.mapping import IDENT_PARAMS, identifiable
from pendubot_codegen.config import load_config


def cases(cfg):
    p = cfg.plant
    a = dataclasses.replace(p, m1=p.m1 * 1.12, l1=p.l1 * 0.95, lc1=p.lc1 * 0.9, I1=p.I1 * 1.18,
                            m2=p.m2 * 0.87, lc2=p.lc2 * 1.09, I2=p.I2 * 1.14, b1=0.093, b2=1.6e-3)
    b = dataclasses.replace(p, m1=p.m1 * 0.92, l1=p.l1 * 1.04, lc1=p.lc1 * 1.07, I1=p.I1 * 0.9,
                            m2=p.m2 * 1.08, lc2=p.lc2 * 0.94, I2=p.I2 * 0.88, b1=0.071, b2=1.2e-3)
    return [  # (label, plant, coulomb, offset, sensor, signal seed, options) as in the tests
        ("exact angles, no noise", a, (0.022, 9e-4), 0.0, X.Sensor(counts=(0.0, 0.0)), 3, Options()),
        ("8000 counts/rev + 2e-4 rad noise, `--weight-by-resolution`", a, (0.022, 9e-4), 0.0,
         X.Sensor(counts=(8000.0, 8000.0), noise=(2e-4, 2e-4), seed=7), 5, Options(weight_by_resolution=True)),
        ("the same with an actuator offset of 0.02 N m (another rig)", b, (0.018, 7e-4), 0.02,
         X.Sensor(counts=(8000.0, 8000.0), noise=(2e-4, 2e-4), seed=3), 8, Options(weight_by_resolution=True)),
    ]


def main() -> None:
    cfg = load_config()
    print("| data | largest error | largest \\|error\\| / std error | offset: estimate +- std error (truth) |")
    print("|---|---|---|---|")
    for label, plant, coulomb, offset, sensor, seed, opts in cases(cfg):
        rec = X.simulate_experiment(cfg, X.ExcitationSpec(duration=12.0, seed=seed),
                                    X.truth_vector(plant, coulomb), sensor, offset=offset)
        res = estimate([Experiment("case", rec.t, rec.q, rec.u, rec.T)], cfg, opts)
        want = identifiable(plant, coulomb, offset)
        rel = {n: abs(res.estimate[n] / want[n] - 1) for n in IDENT_PARAMS if want[n]}
        z = {n: abs(res.estimate[n] - want[n]) / res.se[n] for n in IDENT_PARAMS}
        worst, zworst = max(rel, key=rel.get), max(z, key=z.get)
        o, ose = res.estimate["offset"], res.se["offset"]
        exact = sensor.counts == (0.0, 0.0)
        print(f"| {label} | {100 * rel[worst]:.3g} % ({worst}) | "
              + ("- (no noise)" if exact else f"{z[zworst]:.2f} ({zworst})")
              + f" | {o:+.3g} +- {ose:.1g} N m ({offset:g}) |")


if __name__ == "__main__":
    main()

"""friction_wide's arm cycle from the angles, before and after the EKF's stick model.

Flies runs of configs/campaigns/friction_wide.toml (their drawn rigs: parameters, friction,
offset, encoders, one sample of delay) in the Python reference with two controllers: the
default, and the default with the friction settings of 2026-12-24 (the EKF's smooth sign,
[estimator] coulomb_model "smooth" at coulomb_width 0.05 rad/s; [compensation] coulomb_width
0.02 rad/s and coulomb_intent 0.005 N m). The C step equals the Python one (1e-9 over the first
2 s of a run; after that the two are chaotic twins, so a campaign's run and this one may part).

    python benchmarks/stick_cycle.py [--runs 273 781] [--figure docs/stick_cycle.png]

Prints a markdown table: per run and controller, the arm's Coulomb friction drawn, the arm's
peak-to-peak over the last 3 s in encoder counts (8000/rev) and the compensation's Coulomb
estimate and disturbance estimate at the end; the figure shows the arm's error and d_hat over
the last 3 s of the first run.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import numpy as np

from friction_cycle import fly

from pendubot.sim.rig import draw_run
from pendubot.sim.scenario import load_scenario
from pendubot_codegen.config import load_config
from pendubot_codegen.design import make_design
from pendubot_codegen.model import TRUTH_PARAMS

COUNT = 2 * math.pi / 8000
REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "configs" / "campaigns" / "friction_wide.toml"
LAST = 3.0     # s: issue 18's window
C1 = TRUTH_PARAMS.index("coulomb1")


def variants(cfg):
    before = dataclasses.replace(
        cfg, estimator=dataclasses.replace(cfg.estimator, coulomb_model="smooth", coulomb_width=0.05),
        compensation=dataclasses.replace(cfg.compensation, coulomb_width=0.02, coulomb_intent=0.005))
    return [("smooth sign (2026-12-24)", before), ("stick (the default)", cfg)]


def fly_logged(cfg, spec):
    """The run in the Python reference: its trajectory, and (step, d_hat, c) per balancing step."""
    return fly(cfg, spec, lambda ctrl: (0, ctrl.comp.d_hat, ctrl.comp.coulomb))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, nargs="+", default=[273, 781])
    ap.add_argument("--figure", default=str(REPO / "docs" / "stick_cycle.png"))
    a = ap.parse_args()
    cfg = load_config()
    sc = load_scenario(SCENARIO)
    T = cfg.mpc.T
    n = int(round(LAST / T))
    q1_ref = float(make_design(cfg).x_ref[0])
    print("| run | arm Coulomb N m | controller | arm peak-to-peak, last 3 s, counts | c estimate N m | d_hat N m |")
    print("|---|---|---|---|---|---|")
    traces = {}
    for i in a.runs:
        spec = draw_run(sc, cfg, i)
        for name, c in variants(cfg):
            tr, log = fly_logged(c, spec)
            e = np.array([(x[0] - q1_ref + math.pi) % (2 * math.pi) - math.pi for x in tr.x[-n:]]) / COUNT
            traces[(i, name)] = (np.arange(len(tr.x))[-n:] * T, e, log[-n:, 1] if len(log) >= n else None)
            c_end = log[-1, 2] if len(log) else math.nan
            d_end = log[-1, 1] if len(log) else math.nan
            print(f"| {i} | {spec.p[C1]:.3f} | {name} | {e.max() - e.min():.1f} | {c_end:.3f} | {d_end:+.3f} |")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    first = a.runs[0]
    fig, ax = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    for name, _ in variants(cfg):
        t, e, d = traces[(first, name)]
        ax[0].plot(t, e, label=name)
        if d is not None:
            ax[1].plot(t, d, label=name)
    ax[0].set_ylabel("arm error, counts")
    ax[1].set_ylabel("observer d_hat, N m")
    ax[1].set_xlabel("t, s")
    ax[0].set_title(f"friction_wide run {first} (arm Coulomb {draw_run(sc, cfg, first).p[C1]:.3f} N m), "
                    "the last 3 s, from the angles")
    for x in ax:
        x.grid(True)
        x.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(a.figure, dpi=90)
    print(f"wrote {a.figure}")


if __name__ == "__main__":
    main()

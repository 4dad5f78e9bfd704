"""The arm's Coulomb friction while balancing: the stick-slip cycle with the
disturbance observer alone and with the default's Coulomb estimate and feedforward.

Each variant balances the truth plant (eqs. 4-5 with a Coulomb friction c1 tanh(dq1 /
0.01) on the arm, the friction scenario's form) from a small offset, exact state, in
the Python reference (the C step equals it to 1e-9: tests/test_plan_compensation.py).

    python benchmarks/friction_cycle.py [--coulomb 0.01 0.02 0.05] [--seconds 10] [--figure F]

Prints a markdown table: per friction and variant, the last 2 s's peak-to-peak of
the arm and the pendulum in encoder counts (8000/rev) and the estimate at the end;
the figure (default docs/friction_cycle.png) shows the arm's error and the estimate
at the largest friction.
"""
from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np

from pendubot.reference.controller import Controller
from pendubot.sim.rig import draw_run, simulate_rig
from pendubot.sim.scenario import scenario_from_dict
from pendubot_codegen.config import default_config_path, load_config
from pendubot_codegen.design import make_design
from pendubot_codegen.model import X_MID, truth_functions

COUNT = 2 * math.pi / 8000
OFFSET = (0.05, 0.0, -0.05, 0.2)     # the start's deviation from the mid equilibrium


def variants(cfg):
    obs = dataclasses.replace(cfg, compensation=dataclasses.replace(
        cfg.compensation, observer_tau=0.05, coulomb_gain=0.0))
    return [("observer alone (0.05 s; the default before)", obs), ("default", cfg)]


def run(cfg, coulomb1: float, seconds: float):
    design = make_design(cfg)
    sc = scenario_from_dict({"campaign": {"runs": 1, "seed": 4, "duration": seconds},
                             "initial": {"kind": "balance"},
                             "truth": {"friction": {"coulomb1": coulomb1, "width": 0.01}}})
    spec = dataclasses.replace(draw_run(sc, cfg, 0), x0=tuple(X_MID + np.array(OFFSET)))
    return fly(cfg, spec, lambda ctrl: ctrl.comp.coulomb, design)


def fly(cfg, spec, probe, design=None):
    """The run `spec` in the Python reference: its trajectory, and probe(controller) after
    each balancing step's compensation (benchmarks/stick_cycle.py uses it too)."""
    ctrl = Controller(design or make_design(cfg))
    log = []
    update = ctrl.comp.update

    def logged(e, u_prev):
        out = update(e, u_prev)
        log.append(probe(ctrl))
        return out
    ctrl.comp.update = logged
    _, rk4 = truth_functions(cfg.simulation.substeps)
    tr = simulate_rig(spec, ctrl, rk4, cfg.mpc.T)
    return tr, np.array(log)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(default_config_path()))
    ap.add_argument("--coulomb", type=float, nargs="+", default=[0.01, 0.02, 0.05])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--figure", default="docs/friction_cycle.png")
    a = ap.parse_args()
    for c in a.coulomb:
        if not 0 <= c < 1:
            raise SystemExit(f"--coulomb {c!r}: must be in [0, 1) N m")
    if a.seconds < 3:
        raise SystemExit(f"--seconds {a.seconds!r}: must be at least 3 (the last 2 s are measured)")
    cfg = load_config(a.config)
    print("| arm Coulomb N m | variant | arm peak-to-peak, counts | pendulum, counts | estimate N m |")
    print("|---|---|---|---|---|")
    last = {}
    for c in a.coulomb:
        for name, v in variants(cfg):
            tr, est = run(v, c, a.seconds)
            x = np.asarray(tr.x)[-200:]
            p2p = np.ptp(x[:, 0]) / COUNT, np.ptp(x[:, 2]) / COUNT
            print(f"| {c:g} | {name} | {p2p[0]:.1f} | {p2p[1]:.1f} | {est[-1]:.3f} |", flush=True)
            last[name] = (tr, est)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for name, (tr, est) in last.items():
        ax[0].plot(tr.t, (np.asarray(tr.x)[:, 0] - X_MID[0]) / COUNT, label=name)
        ax[1].plot(tr.t[:len(est)], est, label=name)
    for s in (-2, 2):
        ax[0].axhline(s, color="k", lw=0.6, ls="--")
    ax[0].set_ylim(-40, 40)
    ax[0].set_ylabel("arm error, counts (8000/rev)")
    ax[0].set_title(f"balancing with {a.coulomb[-1]:g} N m of Coulomb friction on the arm "
                    "(dashed: +-2 counts)")
    ax[1].axhline(a.coulomb[-1], color="k", lw=0.6, ls=":", label="the truth's Coulomb friction")
    ax[1].set_ylabel("Coulomb estimate c, N m")
    ax[1].set_xlabel("t, s")
    for x in ax:
        x.grid(alpha=0.3)
        x.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(a.figure, dpi=90)
    print(f"wrote {a.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""One campaign run looked at closely: its C trace, its Python twin, their gap, a figure.

`trace_run` re-runs one drawn rig in pdb_campaign with --trace (every sample);
`reference_run` simulates the same rig in Python (rig.simulate_rig with the
CasADi truth plant and the Python reference controller). `compare` says how far
apart they are over the first seconds (the swing-up is chaotic: two correct
simulations that differ by 1e-16 part after a few seconds, so later parts are
compared by their outcome: class and switch time).
"""
from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path

import numpy as np

from .campaign import CampaignToolError, parse_result
from .rig import RigTrajectory, RunSpec, reference_angles, rig_metrics, simulate_rig

TRAJECTORY_GAP = 1e-9     # C vs Python, max |difference| of states, measurements and torques
COMPARE_SECONDS = 2.0     # over the first seconds of a run


def trace_run(exe, spec: RunSpec, trace_csv: Path | None = None) -> tuple[dict, RigTrajectory]:
    """(result row, trajectory) of `spec` in pdb_campaign."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(trace_csv) if trace_csv else Path(tmp) / "trace.csv"
        p = subprocess.run([str(exe), "--trace", str(path)], input=spec.line() + "\n",
                           capture_output=True, text=True, timeout=600)
        if p.returncode != 0 or not p.stdout.strip():
            raise CampaignToolError(f"pdb_campaign --trace (run {spec.index}): exit {p.returncode}: "
                                    f"{p.stderr.strip()[-500:]}")
        a = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    row = parse_result(p.stdout.strip().splitlines()[-1])
    tr = RigTrajectory(t=a[:, 0], x=a[:, 1:5], y=a[:, 5:9], u=a[:, 9], u_applied=a[:, 10],
                       mode=a[:, 11].astype(int), status=a[:, 12].astype(int),
                       iterations=a[:, 13].astype(int), nonfinite=row["class"] == "nonfinite")
    return row, tr


def reference_run(spec: RunSpec, design, controller=None) -> tuple[dict, RigTrajectory]:
    from pendubot_codegen.model import truth_functions

    from pendubot.reference.controller import Controller
    cfg = design.config
    _, rk4 = truth_functions(cfg.simulation.substeps)
    tr = simulate_rig(spec, controller or Controller(design), rk4, cfg.mpc.T)
    return rig_metrics(tr, spec, cfg.mpc.T, reference_angles(cfg)), tr


def compare(c: RigTrajectory, py: RigTrajectory, T: float, seconds: float = COMPARE_SECONDS) -> dict:
    """Max gaps over the first `seconds` (states, measurements, torques) and where the
    trajectories first part by more than TRAJECTORY_GAP."""
    n = min(len(c.u), len(py.u), int(round(seconds / T)))

    def gap(a, b):   # NaN where both are NaN is no gap (the angle step's safe path); one: inf
        d = np.abs(a - b)
        both = np.isnan(a) & np.isnan(b)
        return float(np.max(np.where(both, 0.0, np.where(np.isnan(d), np.inf, d))))
    gx = gap(c.x[:n], py.x[:n]) if n else 0.0
    gy = gap(c.y[:n], py.y[:n]) if n else 0.0
    gu = gap(c.u[:n], py.u[:n]) if n else 0.0
    m = min(len(c.u), len(py.u))
    dev = np.max(np.abs(c.x[:m] - py.x[:m]), axis=1)
    apart = np.flatnonzero(dev > TRAJECTORY_GAP)
    return {"seconds": n * T, "state_gap": gx, "measurement_gap": gy, "torque_gap": gu,
            "mode_equal": bool(np.array_equal(c.mode[:n], py.mode[:n])),
            "parted_at_s": float(apart[0] * T) if apart.size else None,
            "ok": max(gx, gy, gu) <= TRAJECTORY_GAP}


def fig_run(tr: RigTrajectory, path: Path, title: str, q_ref: tuple[float, float]) -> None:
    """The run as Fig. 6 shows one: true angles (wrapped deviation), what the controller
    measured, rates, the torque commanded and applied; swing-up shaded."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plots import _shade_swingup, mode_patches

    def wrap(a):
        with np.errstate(invalid="ignore"):   # the angle step's safe path: NaN estimates
            return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
    t = tr.t
    fig, axes = plt.subplots(5, 1, figsize=(8, 10), sharex=True)
    panels = [
        (wrap(tr.x[:, 0] - q_ref[0]), wrap(tr.y[:, 0] - q_ref[0]), r"$q_1 - q_1^*$ [rad]"),
        (tr.x[:, 1], tr.y[:, 1], r"$\dot q_1$ [rad/s]"),
        (wrap(tr.x[:, 2] - q_ref[1]), wrap(tr.y[:, 2] - q_ref[1]), r"$q_2 - q_2^*$ [rad]"),
        (tr.x[:, 3], tr.y[:, 3], r"$\dot q_2$ [rad/s]"),
    ]
    for ax, (true, meas, lab) in zip(axes, panels):
        _shade_swingup(ax, t, tr.mode)
        ax.plot(t, meas, lw=0.6, color="tab:orange",
                label="what the controller acted on (measured, or its estimator's)")
        ax.plot(t, true, lw=1.0, color="k", label="true state")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    _shade_swingup(axes[4], t, tr.mode)
    axes[4].plot(t, tr.u_applied, lw=0.6, color="tab:red", label="applied (delay, deadband, offset)")
    axes[4].plot(t, tr.u, lw=1.0, color="k", label="commanded")
    axes[4].set_ylabel("u [N m]")
    axes[4].grid(alpha=0.3)
    axes[4].set_xlabel("t [s]  (grey: swing-up; orange: brake; white: balancing)")
    handles, _ = axes[0].get_legend_handles_labels()
    axes[0].legend(handles=handles + mode_patches(tr.mode), loc="upper right", fontsize=7)
    axes[4].legend(loc="upper right", fontsize=7)
    axes[0].set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)

"""Figures like the paper's Fig. 6 (states and torque) and Fig. 5 (stroboscopic links)."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pendubot.reference.supervisor import SWINGUP  # noqa: E402


def _shade_swingup(ax, t, mode):
    sw = np.asarray(mode) == SWINGUP
    edges = np.flatnonzero(np.diff(np.concatenate([[0], sw.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):
        ax.axvspan(t[a], t[min(b, len(t) - 1)], color="0.85", lw=0)


def fig6(traj, path, title: str = "") -> None:
    """Four states and the torque against time; swing-up phase shaded grey."""
    t = traj.t[: len(traj.u)]
    labels = ["$q_1$ [rad]", r"$\dot q_1$ [rad/s]", "$q_2$ [rad]", r"$\dot q_2$ [rad/s]", "u [N m]"]
    series = [traj.x[: len(t), i] for i in range(4)] + [traj.u]
    fig, axes = plt.subplots(5, 1, figsize=(8, 10), sharex=True)
    for ax, y, lab in zip(axes, series, labels):
        _shade_swingup(ax, t, traj.mode)
        ax.plot(t, y, lw=1.0, color="k")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axes[0].axhline(-np.pi / 2, color="tab:blue", lw=0.6, ls="--")
    for ref in (np.pi, -np.pi):   # q2* = pi and its wrapped twin
        axes[2].axhline(ref, color="tab:blue", lw=0.6, ls="--")
    axes[-1].set_xlabel("t [s]")
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig5(traj, plant, path, panels: int = 8) -> None:
    """Stroboscopic snapshots of both links over the swing-up, darker as time goes on."""
    sw_end = int(np.argmax(np.asarray(traj.mode) != SWINGUP)) if (np.asarray(traj.mode) != SWINGUP).any() \
        else len(traj.u)
    k_end = max(sw_end + 50, panels * 5)
    k_end = min(k_end, len(traj.x) - 1)
    bounds = np.linspace(0, k_end, panels + 1).astype(int)
    fig, axes = plt.subplots(2, (panels + 1) // 2, figsize=(3 * ((panels + 1) // 2), 6))
    reach = plant.l1 + plant.l2
    for p, ax in enumerate(np.ravel(axes)):
        if p >= panels:
            ax.axis("off")
            continue
        ks = np.arange(bounds[p], bounds[p + 1] + 1, 3)
        for i, k in enumerate(ks):
            q1, q2 = traj.x[k, 0], traj.x[k, 2]
            e = np.array([plant.l1 * np.cos(q1), plant.l1 * np.sin(q1)])
            tip = e + plant.l2 * np.array([np.cos(q1 + q2), np.sin(q1 + q2)])
            shade = 0.85 - 0.8 * (i + 1) / len(ks)
            ax.plot([0, e[0], tip[0]], [0, e[1], tip[1]], color=str(shade), lw=1.2)
        ax.plot(0, 0, "ko", ms=3)
        ax.set_xlim(-reach, reach)
        ax.set_ylim(-reach, reach)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"{traj.t[bounds[p]]:.2f}-{traj.t[bounds[p + 1]]:.2f} s", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)

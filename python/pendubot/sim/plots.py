"""Figures like the paper's Fig. 6 (states and torque) and Fig. 5 (stroboscopic links)."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pendubot.reference.supervisor import BALANCING, BRAKE, SWINGUP  # noqa: E402

#: The shading of the modes that are not balancing (balancing stays white).
MODE_SHADES = ((SWINGUP, "0.85", "swing-up (grey band)"),
               (BRAKE, "#f4c9a8", "brake (orange band)"))


def _shade_swingup(ax, t, mode):
    for m, color, _ in MODE_SHADES:
        on = np.asarray(mode) == m
        edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
        for a, b in zip(edges[::2], edges[1::2]):
            ax.axvspan(t[a], t[min(b, len(t) - 1)], color=color, lw=0)


def mode_patches(mode):
    """Legend entries for the shaded modes that occur in `mode`."""
    from matplotlib.patches import Patch
    present = set(np.asarray(mode).tolist())
    return [Patch(color=c, label=lab) for m, c, lab in MODE_SHADES if m in present or m == SWINGUP]


Q2_WRAP_LO = -np.pi / 2   # q2 is drawn wrapped into [-pi/2, 3 pi/2): hanging 0, upright pi


def wrap_q2(q2):
    """q2 in [-pi/2, 3 pi/2): every run that balances ends at q2* = pi (not at -pi in one
    run and +pi in another), and hanging (0) is drawn without a jump."""
    return (np.asarray(q2, float) - Q2_WRAP_LO) % (2 * np.pi) + Q2_WRAP_LO


def _angle_tex(v: float) -> str:
    return {-np.pi / 2: r"-\pi/2", np.pi / 2: r"\pi/2", np.pi: r"\pi", 0.0: "0"}.get(float(v), f"{v:.3g}")


def fig6_figure(traj, x_ref, title: str = ""):
    """Four states and the torque against time; swing-up phase shaded grey, the brake
    orange; q2 wrapped; the target x_ref dashed."""
    from matplotlib.lines import Line2D
    t = traj.t[: len(traj.u)]
    labels = ["$q_1$ [rad]", r"$\dot q_1$ [rad/s]", r"$q_2$ [rad], wrapped to $[-\pi/2, 3\pi/2)$",
              r"$\dot q_2$ [rad/s]", "u [N m]"]
    series = [traj.x[: len(t), i] for i in range(4)] + [traj.u]
    series[2] = wrap_q2(series[2])
    fig, axes = plt.subplots(5, 1, figsize=(8, 10), sharex=True)
    for ax, y, lab in zip(axes, series, labels):
        _shade_swingup(ax, t, traj.mode)
        ax.plot(t, y, lw=1.0, color="k")
        ax.set_ylabel(lab, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].axhline(x_ref[0], color="tab:blue", lw=0.6, ls="--")
    axes[2].axhline(float(wrap_q2(x_ref[2])), color="tab:blue", lw=0.6, ls="--")
    axes[0].legend(handles=[*mode_patches(traj.mode),
                            Line2D([], [], color="tab:blue", lw=0.6, ls="--",
                                   label=f"target: $q_1^* = {_angle_tex(x_ref[0])}$, "
                                         f"$q_2^* = {_angle_tex(x_ref[2])}$"),
                            Line2D([], [], color="k", lw=1.0, label="measured")],
                   loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    return fig


def fig6(traj, path, x_ref, title: str = "") -> None:
    fig = fig6_figure(traj, x_ref, title)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig5(traj, plant, path, panels: int = 8) -> None:
    fig = fig5_figure(traj, plant, panels)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def fig5_figure(traj, plant, panels: int = 8):
    """Stroboscopic snapshots of both links over the swing-up, darker as time goes on;
    a scale bar of 0.1 m in every panel."""
    bal = np.asarray(traj.mode) == BALANCING    # the swing-up ends at the catch (a brake is in it)
    sw_end = int(np.argmax(bal)) if bal.any() else len(traj.u)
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
        bar = 0.1                     # m
        x0, y0 = -0.95 * reach, -0.92 * reach
        ax.plot([x0, x0 + bar], [y0, y0], color="tab:red", lw=2)
        ax.text(x0 + bar / 2, y0 + 0.04 * reach, "0.1 m", color="tab:red", fontsize=7, ha="center")
    fig.suptitle("pendubot links every 3 samples; in each panel lighter = earlier, darker = later",
                 fontsize=10)
    fig.tight_layout()
    return fig

"""The figure of a route: the two angles with their references, the torque with its
bounds, each leg shaded (I/O at this edge only)."""
from __future__ import annotations

from pathlib import Path


from .route import RouteRun


def fig_route(run: RouteRun, path: Path, u_bounds: tuple, title: str = "") -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True)
    colours = ("#e8f0fb", "#fdf0e4")
    for ax in axes:
        for i, leg in enumerate(run.legs):
            ax.axvspan(leg.t_start, leg.t_end, color=colours[i % 2], lw=0,
                       label="leg (shaded alternately)" if (ax is axes[0] and i == 0) else None)
            if leg.t_reached is not None:
                ax.axvline(leg.t_reached, color="tab:green", lw=0.8, ls=":",
                           label="leg reached" if (ax is axes[0] and i == 0) else None)
    for ax, i, name in ((axes[0], 0, "q1 (arm)"), (axes[1], 2, "q2 (pendulum, relative)")):
        ax.plot(run.t, run.x[:, i], color="tab:blue", lw=1.2, label=name)
        ax.plot(run.t, run.x_ref[:, i], color="k", lw=0.9, ls="--", label="reference")
        ax.set_ylabel("rad")
        ax.legend(fontsize=7, loc="upper right")
    for leg in run.legs:
        axes[0].text(leg.t_start, axes[0].get_ylim()[1], " " + leg.target, fontsize=7, va="top")
    axes[2].plot(run.t, run.u, color="tab:red", lw=1.0, label="torque u")
    for b in u_bounds:
        axes[2].axhline(b, color="grey", lw=0.8, ls="--")
    axes[2].plot([], [], color="grey", lw=0.8, ls="--", label="torque bounds")
    axes[2].set_ylabel("N m")
    axes[2].set_xlabel("t (s)")
    axes[2].legend(fontsize=7, loc="upper right")
    state = "complete" if run.complete else "INCOMPLETE"
    fig.suptitle(title or f"route {' -> '.join(run.spec.legs)}: {state}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


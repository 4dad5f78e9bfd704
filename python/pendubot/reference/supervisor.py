"""The switching supervisor of Section 4.3, with hysteresis.

Balancing starts when the arm and the pendulum are both inside the "enter" box
(deflections from the vertical, Fig. 4) and ends only when one of them leaves
the larger "exit" box, so the mode does not chatter at the boundary.
"""
from __future__ import annotations

import math

from pendubot_codegen.config import Switching

from pendubot.reference.angles import wrap_scalar

SWINGUP, BALANCING = 0, 1
MODE_NAMES = {SWINGUP: "swing-up", BALANCING: "balancing"}


def region(x, q1_ref: float) -> tuple[float, float, float]:
    """|arm deflection|, |pendulum deflection from upright|, |pendulum absolute rate|."""
    return (abs(wrap_scalar(x[0] - q1_ref)),
            abs(wrap_scalar(x[0] + x[2] - math.pi / 2)),
            abs(x[1] + x[3]))


def lq_cost(x, P4, x_ref) -> float:
    """x'Px of the wrapped deviation: the LQ cost-to-go, a cheap region-of-attraction test."""
    e = [x[0] - x_ref[0], x[1], x[2] - x_ref[2], x[3]]
    e[0] = wrap_scalar(e[0])
    e[2] = wrap_scalar(e[2])
    return sum(e[i] * P4[i][j] * e[j] for i in range(4) for j in range(4))


def in_enter_region(x, sw: Switching, q1_ref: float, cost: float = 0.0) -> bool:
    a, p, w = region(x, q1_ref)
    return (a < sw.enter_q1 and p < sw.enter_pendulum and w < sw.enter_dpendulum
            and (sw.enter_cost <= 0 or cost < sw.enter_cost))


def in_exit_region(x, sw: Switching, q1_ref: float) -> bool:
    a, p, w = region(x, q1_ref)
    return a < sw.exit_q1 and p < sw.exit_pendulum and w < sw.exit_dpendulum


def next_mode(mode: int, x, sw: Switching, q1_ref: float, cost: float = 0.0) -> int:
    if mode == SWINGUP:
        return BALANCING if in_enter_region(x, sw, q1_ref, cost) else SWINGUP
    return BALANCING if in_exit_region(x, sw, q1_ref) else SWINGUP

"""The switching supervisor of Section 4.3, with hysteresis, and the recovery's brake.

Balancing starts when the arm and the pendulum are both inside the "enter" box
(deflections from the vertical, Fig. 4), from any mode, and ends only when one of
them leaves the larger "exit" box (a fall: to the swing-up), so the mode does not
chatter at the boundary. With [recovery] the swing-up's energy law may run for
energy_time without a catch and not while the pendulum spins; then BRAKE (an arm
PD toward hanging) until the rest box, where the swing-up starts again from its
known phase (controller.py; the same as runtime_c/pdb_controller.c).
"""
from __future__ import annotations


from pendubot_codegen.config import Recovery, Switching
from pendubot_codegen.task import EQUILIBRIA, START

from pendubot.reference.angles import wrap_scalar

SWINGUP, BALANCING, BRAKE = 0, 1, 2
MODE_NAMES = {SWINGUP: "swing-up", BALANCING: "balancing", BRAKE: "brake"}

#: Hanging at rest, where the brake brings the pendulum and a swing-up starts.
REST = EQUILIBRIA[START]


def region(x, x_ref) -> tuple[float, float, float]:
    """|arm deflection|, |pendulum deflection from its absolute angle at x_ref (Fig. 4's
    vertical)|, |pendulum absolute rate|."""
    return (abs(wrap_scalar(x[0] - x_ref[0])),
            abs(wrap_scalar(x[0] + x[2] - (x_ref[0] + x_ref[2]))),
            abs(x[1] + x[3]))


def lq_cost(x, P4, x_ref) -> float:
    """x'Px of the wrapped deviation: the LQ cost-to-go, a cheap region-of-attraction test."""
    e = [x[0] - x_ref[0], x[1], x[2] - x_ref[2], x[3]]
    e[0] = wrap_scalar(e[0])
    e[2] = wrap_scalar(e[2])
    return sum(e[i] * P4[i][j] * e[j] for i in range(4) for j in range(4))


def in_enter_region(x, sw: Switching, x_ref, cost: float = 0.0) -> bool:
    a, p, w = region(x, x_ref)
    return (a < sw.enter_q1 and p < sw.enter_pendulum and w < sw.enter_dpendulum
            and (sw.enter_cost <= 0 or cost < sw.enter_cost))


def in_exit_region(x, sw: Switching, x_ref) -> bool:
    a, p, w = region(x, x_ref)
    return a < sw.exit_q1 and p < sw.exit_pendulum and w < sw.exit_dpendulum


def next_mode(mode: int, x, sw: Switching, x_ref, cost: float = 0.0) -> int:
    if mode != BALANCING:
        return BALANCING if in_enter_region(x, sw, x_ref, cost) else mode
    return BALANCING if in_exit_region(x, sw, x_ref) else SWINGUP


def at_rest(x, rc: Recovery) -> bool:
    """In the rest box about hanging: where the brake ends."""
    return (abs(wrap_scalar(x[0] - REST[0])) < rc.rest_angle
            and abs(wrap_scalar(x[2] - REST[2])) < rc.rest_angle
            and abs(x[1]) < rc.rest_rate and abs(x[3]) < rc.rest_rate)


def brake_torque(x, rc: Recovery) -> float:
    """The brake's arm PD toward hanging (before the torque and rate bounds)."""
    return -rc.brake_kp * wrap_scalar(x[0] - REST[0]) - rc.brake_kd * x[1]

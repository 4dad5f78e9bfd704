"""Closed loop on the nonlinear plant: the acceptance scenarios of the Python side."""
import numpy as np
import pytest

from pendubot_codegen.design import make_design
from pendubot_codegen.model import X_MID
from pendubot.sim.touches import run_campaign, seeded_touches
from pendubot.reference.controller import Controller
from pendubot.sim.simulate import initial_state, metrics, simulate

from conftest import replace_section


def test_default_scenario_swings_up_and_balances(cfg, design):
    traj = simulate(cfg, Controller(design), initial_state(cfg), 10.0)
    m = metrics(traj, cfg)
    assert m["switch_time_s"] is not None and m["switch_time_s"] < 8.0
    assert m["balanced"]
    assert m["max_abs_final_angle_error"] < 1e-3
    assert m["max_abs_u"] <= cfg.mpc.u_max
    assert m["max_abs_du_balancing"] <= cfg.mpc.du_max + 1e-12
    assert m["nonzero_status_steps"] == 0


def test_twenty_gentle_touches(cfg, design):
    res = run_campaign(cfg, lambda: Controller(design), seeded_touches(20, seed=0), 15.0)
    assert res["summary"]["success_rate"] >= 0.95, res["summary"]


def perturbed_states(rng, n):
    """States near x*: arm and pendulum deflected, both moving."""
    return [X_MID + rng.uniform(-1, 1, 4) * np.array([0.15, 0.5, 0.08, 0.5]) for _ in range(n)]


def test_mpc_catches_perturbed_states(cfg, design, rng):
    for x0 in perturbed_states(rng, 12):
        traj = simulate(cfg, Controller(design), x0, 5.0)
        m = metrics(traj, cfg)
        assert m["mode_switches"] == 0 and traj.mode[0] == 1, x0
        assert m["balanced"] and m["max_abs_final_angle_error"] < 1e-3, (x0, m)
        assert m["max_abs_u"] <= cfg.mpc.u_max
        assert m["max_abs_du_balancing"] <= cfg.mpc.du_max + 1e-12


def test_integral_action_removes_input_offset(cfg):
    """The integrator alone (the disturbance observer off, which removes an offset too:
    test_plan_compensation.py)."""
    x0 = X_MID + np.array([0.05, 0.0, -0.03, 0.0])
    errors = {}
    cfg = replace_section(cfg, "compensation", observer_tau=0.0, coulomb_gain=0.0)
    for enabled in (True, False):
        c = replace_section(cfg, "mpc.integral", enabled=enabled)
        traj = simulate(c, Controller(make_design(c)), x0, 10.0, input_offset=0.05)
        m = metrics(traj, c)
        assert m["balanced"]
        errors[enabled] = abs(m["final_error"][0])
    assert errors[False] > 5e-3      # the offset the plain LQ law leaves
    assert errors[True] < 1e-4


@pytest.mark.parametrize("factor", [0.9, 1.1])
def test_balancing_survives_ten_percent_mismatch(cfg, design, rng, factor):
    for x0 in perturbed_states(rng, 4):
        traj = simulate(cfg, Controller(design), x0, 6.0, plant=cfg.plant.scaled(factor))
        m = metrics(traj, cfg)
        assert m["balanced"] and m["max_abs_final_angle_error"] < 1e-3, (factor, x0, m)

"""The recovery supervisor ([recovery]): the energy law's time, the spin test, the brake
and the rest box, against closed forms and the model; C beside Python through a
brake, a plan and a catch; and recovery from states the energy law alone never leaves."""
from __future__ import annotations

import math
import re

import casadi as ca
import numpy as np
import pytest

from pendubot.reference import supervisor
from pendubot.reference.controller import Controller
from pendubot.sim.simulate import simulate
from pendubot_codegen.config import ConfigError, config_from_dict
from pendubot_codegen.design import make_design
from pendubot_codegen.model import EQUILIBRIA, pendulum_energy_expr

from conftest import built_library, replace_section

HANG = np.array(EQUILIBRIA["down-down"], float)


def _energy(cfg, x) -> float:
    """The pendulum's energy (eq. 10 as configured) from the CasADi model, not the twin."""
    xs = ca.SX.sym("x", 4)
    f = ca.Function("e", [xs], [pendulum_energy_expr(cfg.plant, xs, cfg.swingup.energy)])
    return float(f(x))


def test_the_default_recovers(cfg):
    assert cfg.recovery.enabled
    # the brake ends where the plan starts
    assert cfg.recovery.rest_angle <= cfg.swingup.plan.start_angle
    assert cfg.recovery.rest_rate <= cfg.swingup.plan.start_rate


def test_energy_law_runs_for_energy_time_then_brakes(design):
    """A state the energy law keeps (no catch, no plan start, no spin, not at rest),
    fed again and again: exactly energy_time / T energy-law steps, then the brake."""
    cfg = design.config
    c = Controller(design)
    x = HANG + np.array([0.0, 0.0, 1.0, 0.0])     # pendulum out by 1 rad, at rest
    assert _energy(cfg, x) < cfg.swingup.energy_target + cfg.recovery.brake_energy
    n = round(cfg.recovery.energy_time / cfg.mpc.T)
    modes = [c.step(x).mode for _ in range(n + 3)]
    assert modes[:n] == [supervisor.SWINGUP] * n
    assert modes[n:] == [supervisor.BRAKE] * 3


def test_a_spinning_pendulum_brakes_at_once(design):
    cfg = design.config
    lim = cfg.swingup.energy_target + cfg.recovery.brake_energy
    th2 = design.thetas[1]
    # upright (no potential energy): E = th2 w^2 / 2, so the rate of the threshold is
    w_lim = math.sqrt(2 * lim / th2)
    up = np.array([-math.pi / 2, 0.0, math.pi, 0.0])
    for w, mode in ((1.05 * w_lim, supervisor.BRAKE), (0.95 * w_lim, supervisor.SWINGUP)):
        x = up + np.array([0.0, 0.0, 0.0, w])      # through upright too fast to catch
        e = _energy(cfg, x)
        assert e == pytest.approx(0.5 * th2 * w * w, rel=1e-12)
        c = Controller(design)
        assert c.step(x).mode == mode, (w, e, lim)
        assert (e > lim) == (mode == supervisor.BRAKE)


def test_brake_is_the_arm_pd_within_the_bounds(design, rng):
    cfg = design.config
    m, rc = cfg.mpc, cfg.recovery
    c = Controller(design)
    c.set_history(supervisor.BRAKE, 0.0)
    u_prev = 0.0
    for _ in range(200):
        x = np.array([rng.uniform(-8, 8), rng.uniform(-10, 10), rng.uniform(-8, 8),
                      rng.uniform(-20, 20)])
        if supervisor.at_rest(x, rc) or supervisor.in_enter_region(x, cfg.switching, design.x_ref):
            continue
        phi = (x[0] - HANG[0] + math.pi) % (2 * math.pi) - math.pi
        want = -rc.brake_kp * phi - rc.brake_kd * x[1]
        want = min(m.u_max, max(m.u_min, want))
        want = min(u_prev + m.du_max, max(u_prev + m.du_min, want))
        r = c.step(x)
        assert r.mode == supervisor.BRAKE
        assert r.u == pytest.approx(want, abs=1e-12)
        u_prev = r.u


def test_rest_box_hands_over_to_the_plan(design):
    c = Controller(design)
    c.set_history(supervisor.BRAKE, 0.0)
    near = HANG + np.array([0.1, 0.5, -0.1, -0.5])
    assert supervisor.at_rest(near, design.config.recovery)
    r = c.step(near)
    assert r.mode == supervisor.SWINGUP and c.plan.k == 1     # the plan's first sample ran
    # the plan's torque at sample 0 with its tracking gain
    e = near - design.plan_x[0]
    want = float(design.plan_u[0] + design.plan_K[0] @ e)
    assert r.u == pytest.approx(min(design.config.mpc.du_max, max(design.config.mpc.du_min, want)),
                                abs=1e-12)


def test_brake_mode_needs_recovery(cfg):
    off = replace_section(cfg, "recovery", enabled=False)
    c = Controller(make_design(off))
    with pytest.raises(ValueError, match="mode = 2"):
        c.set_history(supervisor.BRAKE, 0.0)


@pytest.mark.parametrize("key, value, msg", [
    ("rest_angle", 0.5, "recovery.rest_angle = 0.5: must be <= swingup.plan.start_angle"),
    ("rest_rate", 3.0, "recovery.rest_rate = 3.0: must be <= swingup.plan.start_rate"),
    ("energy_time", -1.0, "recovery.energy_time = -1.0: out of range"),
    ("energy_time", 0.004, "recovery.energy_time = 0.004: must be 0 (the brake at once) or at least one sample"),
    ("brake_kd", -0.1, "recovery.brake_kd = -0.1: out of range"),
])
def test_bad_recovery_keys(key, value, msg):
    import tomllib
    from pendubot_codegen.config import default_config_path
    raw = tomllib.loads(default_config_path().read_text())
    raw["recovery"][key] = value
    with pytest.raises(ConfigError, match=re.escape(msg)):
        config_from_dict(raw)


def _spins(design, seed: int, n: int):
    """n states of a hard knock: the pendulum turning at 8-14 rad/s, the arm anywhere."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield np.array([rng.uniform(-math.pi, math.pi), rng.uniform(-4, 4),
                        rng.uniform(-math.pi, math.pi), rng.choice([-1, 1]) * rng.uniform(8, 14)])


def test_recovers_from_spins_where_the_energy_law_alone_does_not(cfg, design):
    """On the nominal plant: with the recovery every spin ends balanced within 10 s;
    without it (the energy law alone) some never catch (issue 18's cliff)."""
    off = make_design(replace_section(cfg, "recovery", enabled=False))
    ok_on = ok_off = 0
    xs = list(_spins(design, 7, 8))
    for x0 in xs:
        tr = simulate(cfg, Controller(design), x0, 10.0)
        ok_on += bool(np.all(tr.mode[-100:] == supervisor.BALANCING))
        assert np.all(np.abs(tr.u) <= cfg.mpc.u_max + 1e-12)
        brake = np.flatnonzero(tr.mode[1:] == supervisor.BRAKE) + 1
        du = np.diff(tr.u)[brake - 1]
        assert np.all(np.abs(du) <= cfg.mpc.du_max + 1e-12)    # the brake keeps the rate bound
        tr0 = simulate(cfg, Controller(off), x0, 10.0)
        ok_off += bool(np.all(tr0.mode[-100:] == supervisor.BALANCING))
    assert ok_on == len(xs)
    assert ok_off < ok_on


def test_c_matches_python_through_brake_plan_and_catch(cfg, design, tmp_path_factory):
    from pendubot.cside.cbinding import CController
    d, lib, h = built_library(cfg, tmp_path_factory, "recovery")
    lim = cfg.swingup.energy_target + cfg.recovery.brake_energy
    spins = [x for x in _spins(design, 11, 40) if _energy(cfg, x) > lim][:2]   # they brake at once
    assert len(spins) == 2
    for x0 in spins:
        tc = simulate(cfg, CController(lib, h), x0, 8.0)
        tp = simulate(cfg, Controller(d), x0, 8.0)
        assert set(np.unique(tp.mode)) == {0, 1, 2}            # all three modes were visited
        np.testing.assert_array_equal(tc.mode, tp.mode)
        assert np.max(np.abs(tc.u - tp.u)) < 1e-9

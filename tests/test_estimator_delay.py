"""[estimator] delay of 0..4 samples (PDB_EST_DELAY_MAX): the configuration's check, an
independent truth (an exact model and exact angles delayed by d samples: the estimate
is the plant's present state), the prediction through the delay against a direct RK4
propagation computed here, and the C angle step against the Python reference for
delays 2, 3 and 4 on a plant that really delays the angles."""
import json
import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from conftest import replace_section
from test_estimator import RES, _closed_loop_angles, _wrap

from pendubot.cside.build import build
from pendubot.cside.cbinding import CController
from pendubot.reference.controller import Controller
from pendubot_codegen.config import (ESTIMATOR_DELAY_MAX, ConfigError, config_from_dict,
                                     default_config_path)
from pendubot_codegen.design import make_design
from pendubot_codegen.export import generate
from pendubot_codegen.model import X_MID, build_model

REPO = Path(__file__).resolve().parents[1]
X0 = np.array([-math.pi / 2, 0, 0.05, 0.5])    # hanging, a small push: the swing-up's start
# near the top: where kf filters (it and difference do not predict the delay in swing-up,
# and their swing-up fails with the angles 2+ samples late)
X_TOP = X_MID + np.array([0.02, 0.0, -0.03, 0.0])


def _start(c):
    return X0 if c.estimator.kind == "ekf" else X_TOP


def _raw():
    with open(default_config_path(), "rb") as fh:
        return tomllib.load(fh)


def _rk4(f, x, u, T, substeps):
    """Classical RK4 of the plant's continuous dynamics f (x, u) -> xdot, written here
    (not the estimator's generated step)."""
    h = T / substeps
    x = np.array(x, float)
    for _ in range(substeps):
        k1 = np.asarray(f(x, u)).ravel()
        k2 = np.asarray(f(x + h / 2 * k1, u)).ravel()
        k3 = np.asarray(f(x + h / 2 * k2, u)).ravel()
        k4 = np.asarray(f(x + h * k3, u)).ravel()
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


# --- the configuration ----------------------------------------------------------------

def test_the_maximum_is_the_c_ring_length():
    h = (REPO / "runtime_c" / "pdb_estimator.h").read_text()
    m = re.search(r"#define PDB_EST_DELAY_MAX (\d+)", h)
    assert m and int(m.group(1)) == ESTIMATOR_DELAY_MAX == 4


@pytest.mark.parametrize("delay", range(ESTIMATOR_DELAY_MAX + 1))
def test_delays_0_to_4_are_accepted(delay):
    raw = _raw()
    raw["estimator"]["delay"] = delay
    assert config_from_dict(raw).estimator.delay == delay


@pytest.mark.parametrize("value,expected", [
    (5, "estimator.delay = 5: must be an integer from 0 to 4 samples"),
    (-1, "estimator.delay = -1: must be an integer from 0 to 4 samples"),
    (1.5, "estimator.delay = 1.5: must be an integer"),
    ("2", "estimator.delay = '2': must be an integer"),
    (True, "estimator.delay = True: must be an integer"),
])
def test_bad_delays_are_named(value, expected):
    raw = _raw()
    raw["estimator"]["delay"] = value
    with pytest.raises(ConfigError) as e:
        config_from_dict(raw)
    assert expected in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_a_delay_set_past_the_loader_is_still_refused(cfg):
    """The check itself (a configuration made in code, not read from TOML)."""
    from pendubot_codegen.config import _validate
    for bad in (5, -1, 1.5, "2"):
        with pytest.raises(ConfigError, match=re.escape(f"estimator.delay = {bad!r}")):
            _validate(replace_section(cfg, "estimator", delay=bad))


# --- an independent truth -------------------------------------------------------------

def _exact_loop(c, d, steps=400):
    """The Python controller on a plant stepped here by RK4 with the estimator's own
    substeps (so its model is exact), fed the exact angles d samples late. Returns the
    true states, the estimates and the torques."""
    ctrl = Controller(make_design(c))
    ctrl.reset()
    f = build_model(c.plant).f
    x = X0.copy()
    hist, xs, est, us = [], [], [], []
    for k in range(steps):
        hist.append(np.array([x[0], x[2]]))
        r = ctrl.step_angles(hist[max(0, k - d)])
        xs.append(x.copy())
        est.append(ctrl.estimate())
        us.append(r.u)
        x = _rk4(f, x, r.u, c.mpc.T, c.estimator.substeps)
    return np.array(xs), np.array(est), np.array(us)


@pytest.mark.parametrize("disturbance", [0.0, 3e-3], ids=["4-state", "5-state"])
@pytest.mark.parametrize("d", [2, 3, 4])
def test_the_ekf_told_of_the_delay_estimates_the_present_state(cfg, d, disturbance):
    """Exact model, exact angles d samples late: once converged, the EKF with delay = d
    gives the plant's state of this instant (1e-9); the same filter with delay = 0 gives
    one d samples old, wrong by far more (and the swing-up fails on it for d >= 3)."""
    err = {}
    for told in (0, d):
        # (no Coulomb friction in the EKF's model: the plant here has none)
        c = replace_section(cfg, "estimator", kind="ekf", delay=told,
                            disturbance_noise=disturbance, coulomb_width=0.0,
                            coulomb_model="smooth")
        xs, est, _ = _exact_loop(c, d)
        err[told] = float(np.max(np.abs(est[200:] - xs[200:])))
        if told == d:
            assert abs(_wrap(xs[-1][2] - math.pi)) < 0.05   # swung up and balancing
    assert err[d] <= 1e-9, err
    assert err[0] >= 1e-3, err


def _stick_rk4(f, y, u, coulomb, T, substeps):
    """The arm's Coulomb friction by velocity stepping ([estimator] coulomb_model = "stick",
    the default's) on this file's RK4: the friction-free step, its input gain by central
    differences, the torque that stops the arm within the sample when at most c, else c
    against its rate, taken to first order."""
    y0 = _rk4(f, y, u, T, substeps)
    h = 1e-4   # the step is nearly affine in u: the difference's rounding, not its truncation, rules
    g = (_rk4(f, y, u + h, T, substeps) - _rk4(f, y, u - h, T, substeps)) / (2 * h)
    fr = y0[1] / g[1]
    stuck = abs(fr) <= coulomb
    if not stuck:
        fr = math.copysign(coulomb, fr)
    return y0 - g * fr, stuck


@pytest.mark.parametrize("kind,disturbance,friction", [
    ("ekf", 3e-3, None), ("ekf", 0.0, None), ("kf", 0.0, None),
    ("ekf", 3e-3, "stick"), ("ekf", 3e-3, "smooth")])
@pytest.mark.parametrize("d", [2, 3, 4])
def test_the_estimate_is_the_delayed_one_propagated_through_the_torques_since(
        cfg, d, kind, disturbance, friction):
    """At every step the controller's estimate is the filter's (at instant k-d+1, after
    its update at k-d and one prediction with u(k-d)) propagated here by RK4 (kf: the
    linearized model) through u(k-d+1) .. u(k-1), the torques this test recorded (the
    EKF with its torque disturbance added and the arm's Coulomb friction taken away).
    `friction`: the EKF's model with the arm's Coulomb friction at a fixed 0.04 N m
    (coulomb1, no fit), as a stick or at the smooth sign of 0.05 rad/s, so that the
    look-ahead steps through stuck samples (counted); None: the default's (its fit stays
    near 0 on this plant without friction)."""
    c = replace_section(cfg, "estimator", kind=kind, delay=d, disturbance_noise=disturbance)
    if friction is not None:
        c = replace_section(c, "estimator", coulomb_model=friction,
                            coulomb_width=0.05 if friction == "smooth" else 0.0)
        c = replace_section(c, "compensation", coulomb1=0.04, coulomb_gain=0.0)
    design = make_design(c)
    ctrl = Controller(design)
    ctrl.reset()
    est = ctrl.estimator
    m, f = build_model(c.plant), build_model(c.plant).f
    Ad, Bd, xr = np.array(design.Ad), np.array(design.Bd).reshape(4), np.array(design.x_ref[:4])
    # the kf filters in balancing only: from near the top, the ekf from the swing-up's start
    x = _start(c).copy()
    hist, us, checked, stuck_steps = [], [], 0, 0
    gap = 0.0
    for k in range(500):
        hist.append(RES * np.floor(np.array([x[0], x[2]]) / RES))
        was = est.filtering
        r = ctrl.step_angles(hist[max(0, k - d)])
        if was and est.filtering and k >= d:
            # est.x: the filter's state at instant k-d+1 (after_step does not move it for
            # d >= 1 while the filter goes on)
            y = est.x.copy()
            for j in range(d - 1, 0, -1):
                u = us[k - j]
                if kind == "kf":
                    e = y - xr
                    e[0], e[2] = _wrap(e[0]), _wrap(e[2])
                    y = y + (Ad @ e + Bd * u - e)
                elif est.coulomb_stick:
                    y, stuck = _stick_rk4(f, y, u + (est.d if disturbance else 0.0), est.coulomb,
                                          c.mpc.T, c.estimator.substeps)
                    stuck_steps += stuck
                else:
                    # with the arm's Coulomb friction of the model (estimator.coulomb_width,
                    # at the estimate c the controller handed over), held over the sample
                    w = est.coulomb_width
                    fr = est.coulomb * math.tanh(y[1] / w) if w > 0 else 0.0
                    y = _rk4(f, y, u + (est.d if disturbance else 0.0) - fr, c.mpc.T,
                             c.estimator.substeps)
            gap = max(gap, float(np.max(np.abs(ctrl.estimate() - y))))
            checked += 1
        us.append(r.u)
        x = m.step(x, r.u, c.mpc.T)
    assert checked > 400, checked
    assert gap <= 1e-11, gap
    if friction == "stick":
        assert stuck_steps >= 20, stuck_steps


# --- C against the Python reference -----------------------------------------------------

# Five of the kinds x delays (each a design, a generation and a CMake build: about a minute
# on a busy CI machine): the EKF with its disturbance state at 2 and 4, without it at 3, the
# kf at 3, differences at 2; the unit tests above cover every delay of the Python.
@pytest.fixture(scope="module", params=[("ekf", 2, 3e-3), ("ekf", 4, 3e-3), ("ekf", 3, 0.0),
                                        ("kf", 3, 0.0), ("difference", 2, 0.0)],
                ids=lambda p: f"{p[0]}-delay{p[1]}" + ("-dist" if p[2] else ""))
def c_variant(request, cfg, tmp_path_factory):
    kind, delay, disturbance = request.param
    c = replace_section(cfg, "estimator", kind=kind, delay=delay, disturbance_noise=disturbance)
    d = make_design(c)
    gen = tmp_path_factory.mktemp(f"gen-{kind}-{delay}")
    generate(d, gen)
    assert f"#define PDB_EST_DELAY {delay}\n" in (gen / "pdb_data.h").read_text()
    lib = build(gen, tmp_path_factory.mktemp(f"build-{kind}-{delay}"))   # not the source tree's build/
    return c, d, CController(lib, json.loads((gen / "design.json").read_text())["hash"])


def _own_loop(ctrl, c, steps, delay, nan_at=(400, 401)):
    """A controller in its own closed loop on the plant (the design's model, 20 RK4
    substeps) from _start(c), fed the exact angles `delay` samples late (NaN in q2 at nan_at).
    Returns (states, estimates, torques, statuses, missing-sample counts)."""
    m = build_model(c.plant)
    x = _start(c).copy()
    hist, out = [], ([], [], [], [], [])
    ctrl.reset()
    for k in range(steps):
        hist.append(np.array([x[0], x[2]]))
        qk = hist[max(0, k - delay)].copy()
        if k in nan_at:
            qk[1] = math.nan
        r = ctrl.step_angles(qk)
        for lst, v in zip(out, (x.copy(), ctrl.estimate(), r.u, int(r.status), r.rejected)):
            lst.append(v)
        x = m.step(x, r.u, c.mpc.T)
    return tuple(np.array(v) for v in out)


def test_c_equals_python_in_closed_loop_with_the_angles_really_delayed(c_variant):
    """The C controller and the Python reference, each in its own closed loop on the same
    plant whose angles reach the controller d samples late (a NaN gap the gate bridges):
    states, torques and estimates within 1e-9 over 7 s (swing-up, catch, balancing),
    statuses and missing-sample counts equal."""
    c, d, cc = c_variant
    delay = c.estimator.delay
    a = _own_loop(cc, c, 700, delay)
    b = _own_loop(Controller(d), c, 700, delay)
    gap = max(float(np.max(np.abs(np.nan_to_num(a[i]) - np.nan_to_num(b[i])))) for i in range(3))
    assert gap <= 1e-9, gap
    assert np.array_equal(np.isnan(a[1]), np.isnan(b[1]))
    assert np.array_equal(a[3], b[3]) and np.array_equal(a[4], b[4])
    assert list(a[4][399:403]) == [0, 1, 2, 0]   # the gap was seen, and bridged
    assert abs(_wrap(a[0][-1][2] - math.pi)) < 0.05   # balancing at the end (ekf: swung up)


def test_c_replays_the_python_angle_run(c_variant):
    """As pendubot verify checks the angle step: the C closed loop's angles (8000
    counts, d samples late, the NaN gap), and the Python reference fed the very same
    angles: torques and estimates within 1e-9, statuses and counts equal. Not for the
    EKF at d = 4 (from the swing-up's start): with the plant's answer to the torques cut
    (the replayed angles do not move with the replaying controller's torque), the loop
    torque -> the ring -> the prediction through the delay -> torque is left alone, and
    at d = 4 it amplifies the two implementations' 1e-13 rounding differences by about
    1.05 a sample (1e-9 after some 250 samples; d <= 3: they stay at 1e-13). In a closed
    loop the plant's answer reaches the filter and the two agree (the test above).
    (The kf at d = 4, balancing only, passed when it was among the variants.)"""
    c, d, cc = c_variant
    delay = c.estimator.delay
    if delay == 4 and c.estimator.kind == "ekf":
        pytest.skip("d = 4: the replay's loop through the stored torques (docstring)")
    xs, est_c, u_c, st_c, rej_c = _closed_loop_angles(cc, c, _start(c), 700, delay=delay,
                                                     nan_at=(400, 401), rejected=True)
    p = Controller(d)
    p.reset()
    hist = []
    gap = 0.0
    for k in range(700):
        hist.append(RES * np.floor(np.array([xs[k][0], xs[k][2]]) / RES))
        qk = hist[max(0, k - delay)].copy()
        if k in (400, 401):
            qk[1] = math.nan
        r = p.step_angles(qk)
        assert int(r.status) == st_c[k]
        assert r.rejected == rej_c[k]
        gap = max(gap, abs(r.u - u_c[k]), float(np.nanmax(np.abs(p.estimate() - est_c[k]))
                                                 if np.isfinite(est_c[k]).all() else 0.0))
    assert gap <= 1e-9, gap
    assert list(rej_c[399:403]) == [0, 1, 2, 0]   # the gap was seen, and bridged

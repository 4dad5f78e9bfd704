"""[estimator] coulomb_width: the arm's Coulomb friction in the EKF's model, at the
compensation's estimate. Against independent truths: a plant stepped here with exactly
that friction (the estimate is then the plant's state), the Jacobian against finite
differences, and the C angle step against the Python reference on a plant with Coulomb
friction while the estimate moves."""
import math
import re

import numpy as np
import pytest

from conftest import built_library, replace_section
from test_estimator import RES, _wrap
from test_estimator_delay import _rk4

from pendubot.cside.cbinding import CController
from pendubot.reference.controller import Controller
from pendubot.reference.estimator import AngleEstimator
from pendubot_codegen.config import ConfigError, _validate
from pendubot_codegen.contract import config_dict
from pendubot_codegen.design import make_design
from pendubot_codegen.estimator import coulomb_width
from pendubot_codegen.export import generate
from pendubot_codegen.model import build_model

X0 = np.array([-math.pi / 2, 0, 0.05, 0.5])    # hanging, a small push: the swing-up's start
C_ARM = 0.04                                    # N m: the plant's Coulomb friction here


def _with(cfg, width, coulomb1=C_ARM, gain=0.0):
    c = replace_section(cfg, "estimator", kind="ekf", delay=0, coulomb_width=width)
    return replace_section(c, "compensation", coulomb1=coulomb1, coulomb_gain=gain)


def _friction_step(f, x, u, c, w, T, substeps):
    """The plant with the arm's Coulomb friction c tanh(dq1 / w) held over the sample at
    its start (the EKF's discretisation of it), RK4 written in test_estimator_delay."""
    return _rk4(f, x, u - c * math.tanh(x[1] / w), T, substeps)


def _loop(cfg, steps=500, quantize=False, ctrl=None, delay=0):
    """The controller on the friction plant, fed its angles `delay` samples late; returns
    true states, estimates, torques and the angles it was fed."""
    design = make_design(cfg)
    ctrl = ctrl or Controller(design)
    ctrl.reset()
    f = build_model(cfg.plant).f
    # the model's smooth sign: coulomb_width, or the slope that stops the arm in one sample
    # at x* (Bd[1] c) where that is wider
    w = max(cfg.estimator.coulomb_width or 0.03, float(np.asarray(design.Bd).reshape(4)[1]) * C_ARM)
    x = X0.copy()
    xs, est, us, qs, hist = [], [], [], [], []
    for k in range(steps):
        q = np.array([x[0], x[2]])
        if quantize:
            q = RES * np.floor(q / RES)
        hist.append(q)
        q = hist[max(0, k - delay)]
        qs.append(q)
        r = ctrl.step_angles(q)
        xs.append(x.copy())
        est.append(np.array(ctrl.estimate()))
        us.append(r.u)
        x = _friction_step(f, x, r.u, C_ARM, w, cfg.mpc.T, cfg.estimator.substeps)
    return np.array(xs), np.array(est), np.array(us), qs


def test_the_ekf_that_models_the_friction_estimates_the_plant_state(cfg):
    """Exact angles of a plant whose only departure from the model is the arm's Coulomb
    friction: told it (c = coulomb1, fixed), the EKF's estimate is the plant's state to
    1e-9 once converged; the same EKF without the term is wrong by orders more."""
    err = {}
    for width in (0.03, 0.0):
        xs, est, _, _ = _loop(_with(cfg, width), steps=400)
        err[width] = float(np.max(np.abs(est[200:] - xs[200:])))
    assert err[0.03] <= 1e-9, err
    assert err[0.0] >= 1e3 * max(err[0.03], 1e-12), err


def test_the_friction_term_jacobian_against_finite_differences(cfg):
    c = _with(cfg, 0.03)
    est = AngleEstimator(make_design(c))
    est.coulomb = C_ARM
    for x in (np.array([0.3, 0.01, -0.2, 0.4]), np.array([-1.2, -0.02, 2.0, -1.0]),
              np.array([0.0, 0.5, 0.1, 0.0])):
        _, F, G = est._model_step(x, 0.1)
        h = 1e-7
        for j in range(4):
            dx = np.zeros(4)
            dx[j] = h
            fd = (est._model_step(x + dx, 0.1)[0] - est._model_step(x - dx, 0.1)[0]) / (2 * h)
            assert np.max(np.abs(fd - F[:, j])) <= 1e-6 * max(1.0, np.max(np.abs(F[:, j]))), j
        fu = (est._model_step(x, 0.1 + h)[0] - est._model_step(x, 0.1 - h)[0]) / (2 * h)
        assert np.max(np.abs(fu - G)) <= 1e-6


def test_the_held_friction_never_turns_the_model_rate_over(cfg, design):
    """At any width, however narrow, and up to the most c may reach: the model's step at x*
    keeps d dq1' / d dq1 within (-1, 1), so the held friction cannot flip the rate's sign
    every sample (a width of 1e-3 rad/s alone would make it -G1 c / w, about -100)."""
    for c in (0.01, 0.05, cfg.compensation.coulomb_max):
        est = AngleEstimator(make_design(_with(cfg, 1e-3)))
        est.coulomb = c
        x = np.array(design.x_ref[:4], float)
        _, F, _ = est._model_step(x, 0.0)
        assert -1.0 < F[1, 1] < 1.0, (c, F[1, 1])


@pytest.fixture(scope="module", params=[0, 2], ids=["delay0", "delay2"])
def c_estimate(request, tmp_path_factory, cfg):
    """The C controller of the friction-modelling EKF with the Coulomb estimate moving
    (coulomb1 0, coulomb_gain as the default's), with no delay and with two samples (the
    look-ahead through the delay steps the same friction)."""
    # the noises this loop was sized for (the default's of before 2026-12-24): with the
    # default's quicker rates the estimate stays below 0.005 N m in its 9 s at delay 2
    c = replace_section(_with(cfg, 0.03, coulomb1=0.0, gain=0.03), "estimator",
                        delay=request.param, disturbance_noise=3e-3,
                        process_noise=type(cfg.estimator.process_noise)((1e-6, 3e-3, 1e-6, 3e-3)))
    d, lib, h = built_library(c, tmp_path_factory, f"coulomb-{request.param}")
    return c, d, CController(lib, h)


def test_c_equals_python_with_the_friction_in_the_model(c_estimate):
    """A swing-up, catch and balancing on quantized angles of a plant with Coulomb friction,
    the estimate c fitted on the way: the C angle step and the Python one, torque and
    estimate, step for step; and the term is in play (c grew, the estimate differs from
    the same EKF's without it)."""
    c, d, cc = c_estimate
    xs, est_c, u_c, qs = _loop(c, steps=900, quantize=True, ctrl=cc, delay=c.estimator.delay)
    p = Controller(d)
    p.reset()
    gap = 0.0
    for k, q in enumerate(qs):
        r = p.step_angles(q)
        gap = max(gap, abs(r.u - u_c[k]), float(np.max(np.abs(p.estimate() - est_c[k]))))
    assert gap <= 1e-9
    assert p.comp.coulomb > 0.005                       # the estimate moved ...
    plain = Controller(make_design(replace_section(c, "estimator", coulomb_width=0.0)))
    plain.reset()
    diff = 0.0
    for k, q in enumerate(qs):
        plain.step_angles(q)
        diff = max(diff, float(np.max(np.abs(plain.estimate() - est_c[k]))))
    assert diff > 1e-6                                  # ... and the EKF used it
    assert abs(_wrap(xs[-1][2] - math.pi)) < 0.1        # it swung up and balanced


def test_the_macros_and_the_key_only_where_the_term_acts(cfg, tmp_path):
    generate(make_design(_with(cfg, 0.03)), tmp_path / "on")
    h = (tmp_path / "on" / "pdb_data.h").read_text()
    assert re.search(r"#define PDB_EST_COULOMB 1\b", h)
    assert re.search(r"#define PDB_EST_COULOMB_WIDTH \(0\.03\)", h)
    off = _with(cfg, 0.0)
    assert "coulomb_width" not in config_dict(off)["estimator"]   # other designs keep their hash
    assert config_dict(_with(cfg, 0.03))["estimator"]["coulomb_width"] == 0.03
    # another kind, or no Coulomb friction to model: no term (a configuration may switch
    # either alone)
    for c in (replace_section(_with(cfg, 0.03), "estimator", kind="kf", disturbance_noise=0.0),
              replace_section(_with(cfg, 0.03), "estimator", kind="mhe"),
              _with(cfg, 0.03, coulomb1=0.0, gain=0.0)):
        assert coulomb_width(c) == 0.0
        assert "coulomb_width" not in config_dict(c)["estimator"]   # the hash of 0's design
        out = tmp_path / c.estimator.kind / str(c.compensation.coulomb1)
        generate(make_design(c), out)
        assert "PDB_EST_COULOMB" not in (out / "pdb_data.h").read_text()
        assert AngleEstimator(make_design(c)).coulomb_width == 0.0


@pytest.mark.parametrize("bad", [-0.01, 1e-4, 11.0, math.nan])
def test_a_width_out_of_range_is_named(cfg, bad):
    with pytest.raises(ConfigError, match=re.escape(f"estimator.coulomb_width = {bad!r}")):
        _validate(replace_section(cfg, "estimator", coulomb_width=bad))

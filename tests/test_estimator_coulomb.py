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


def _with(cfg, width, coulomb1=C_ARM, gain=0.0, model="smooth"):
    c = replace_section(cfg, "estimator", kind="ekf", delay=0, coulomb_width=width,
                        coulomb_model=model)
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


@pytest.fixture(scope="module", params=[(0, "smooth"), (2, "smooth"), (0, "stick"), (2, "stick")],
                ids=["delay0", "delay2", "stick-delay0", "stick-delay2"])
def c_estimate(request, tmp_path_factory, cfg):
    """The C controller of the friction-modelling EKF with the Coulomb estimate moving
    (coulomb1 0, coulomb_gain as the default's), with no delay and with two samples (the
    look-ahead through the delay steps the same friction)."""
    # the noises this loop was sized for (the default's of before 2026-12-24): with the
    # default's quicker rates the estimate stays below 0.005 N m in its 9 s at delay 2
    delay, model = request.param
    c = replace_section(_with(cfg, 0.03 if model == "smooth" else 0.0, coulomb1=0.0, gain=0.03,
                              model=model), "estimator",
                        delay=delay, disturbance_noise=3e-3,
                        process_noise=type(cfg.estimator.process_noise)((1e-6, 3e-3, 1e-6, 3e-3)))
    d, lib, h = built_library(c, tmp_path_factory, f"coulomb-{delay}-{model}")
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
    plain = Controller(make_design(replace_section(c, "estimator", coulomb_width=0.0,
                                                   coulomb_model="smooth")))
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


def _stick_estimator(cfg, c=C_ARM):
    est = AngleEstimator(make_design(_with(cfg, 0.0, model="stick")))
    est.coulomb = c
    return est


def _free_step(est, x, u):
    xn, _, G = est._predict_fn(x, u)
    return np.asarray(xn).reshape(4), np.asarray(G).reshape(4)


def test_the_stick_model_holds_the_arm_while_c_can_and_slides_beyond(cfg):
    """Velocity stepping against its definition: from the arm at rest, a torque whose
    friction-free step would leave the arm's rate within c G1 (G1 = d dq1' / d u) leaves it
    at exactly 0; beyond, the rate is the friction-free one less c G1 (first order in c:
    the step of u - c against the model stepped here at u - c, to 1e-6); the two meet at
    the edge (no jump)."""
    est = _stick_estimator(cfg)
    x = np.array([-math.pi / 2 + 0.01, 0.0, math.pi - 0.01, 0.0])   # near mid, arm at rest
    x0, G0 = _free_step(est, x, 0.0)
    u_edge = -x0[1] / G0[1] + C_ARM   # where the friction-free rate reaches c G1 (first order)
    for u in (0.0, 0.5 * u_edge, u_edge - 1e-9):
        xn, _, G = est._model_step(x, u)
        assert xn[1] == pytest.approx(0.0, abs=1e-12), u
        assert not np.any(G), u          # stuck: the torque and d do not reach the step
    for u in (u_edge + 1e-6, u_edge + 0.05, 0.3):
        xn, _, _ = est._model_step(x, u)
        exact, _ = _free_step(est, x, u - C_ARM)
        assert np.max(np.abs(xn - exact)) <= 1e-6, u
        assert xn[1] > 0, u
    lo = est._model_step(x, u_edge - 1e-9)[0]
    hi = est._model_step(x, u_edge + 1e-9)[0]
    assert np.max(np.abs(hi - lo)) <= 1e-7


def test_the_stick_model_jacobian_against_finite_differences(cfg):
    """F and G of both regimes (stuck, sliding either way) against central differences.
    F is first order in the friction torque f: it leaves out the input gain's slope
    (xn = xn0 - G f, and d G / d x f is not in F, as in the smooth model), so the
    differences are matched with that term added back from G's own differences."""
    est = _stick_estimator(cfg)
    h = 1e-7
    for x, u, stuck in ((np.array([-1.5, 1e-4, 3.1, 0.02]), 0.01, True),
                        (np.array([-1.5, 0.3, 3.1, -0.5]), 0.1, False),
                        (np.array([-1.6, -0.4, 3.2, 0.5]), -0.05, False)):
        _, F, G = est._model_step(x, u)
        x0, G0 = _free_step(est, x, u)
        f = x0[1] / G0[1] if stuck else math.copysign(C_ARM, x0[1])
        assert (abs(x0[1] / G0[1]) <= C_ARM) == stuck
        for j in range(4):
            dx = np.zeros(4)
            dx[j] = h
            fd = (est._model_step(x + dx, u)[0] - est._model_step(x - dx, u)[0]) / (2 * h)
            dG = (_free_step(est, x + dx, u)[1] - _free_step(est, x - dx, u)[1]) / (2 * h)
            left_out = -dG * f + (G0 * f * dG[1] / G0[1] if stuck else 0.0)
            assert np.max(np.abs(fd - (F[:, j] + left_out))) <= 1e-6, (x, j)
            assert np.max(np.abs(left_out)) <= C_ARM * np.max(np.abs(dG)) * 2 + 1e-12
        fu = (est._model_step(x, u + h)[0] - est._model_step(x, u - h)[0]) / (2 * h)
        dG = (_free_step(est, x, u + h)[1] - _free_step(est, x, u - h)[1]) / (2 * h)
        left_out = -dG * f + (G0 * f * dG[1] / G0[1] if stuck else 0.0)
        assert np.max(np.abs(fu - (G + left_out))) <= 1e-6, x


def test_the_stick_macro_and_key_only_when_chosen(cfg, tmp_path):
    stick = _with(cfg, 0.0, model="stick")
    generate(make_design(stick), tmp_path / "stick")
    h = (tmp_path / "stick" / "pdb_data.h").read_text()
    assert re.search(r"#define PDB_EST_COULOMB 1\b", h)
    assert re.search(r"#define PDB_EST_STICK 1\b", h)
    assert "PDB_EST_COULOMB_WIDTH" not in h
    assert config_dict(stick)["estimator"]["coulomb_model"] == "stick"
    smooth = _with(cfg, 0.03)
    assert "coulomb_model" not in config_dict(smooth)["estimator"]   # older designs keep their hash
    # where it does not act (another kind, no Coulomb friction to model): neither the macro
    # nor the key, so the design's hash is the one without it
    for c in (replace_section(stick, "estimator", kind="kf", disturbance_noise=0.0),
              _with(cfg, 0.0, coulomb1=0.0, gain=0.0, model="stick")):
        assert "coulomb_model" not in config_dict(c)["estimator"]
        assert config_dict(c) == config_dict(replace_section(c, "estimator", coulomb_model="smooth"))
        out = tmp_path / f"off-{c.estimator.kind}-{c.compensation.coulomb1}"
        generate(make_design(c), out)
        assert "PDB_EST_STICK" not in (out / "pdb_data.h").read_text()
    generate(make_design(smooth), tmp_path / "smooth")
    assert "PDB_EST_STICK" not in (tmp_path / "smooth" / "pdb_data.h").read_text()


@pytest.mark.parametrize("bad", ["sticky", "", "Stick"])
def test_a_coulomb_model_not_known_is_named(cfg, bad):
    with pytest.raises(ConfigError, match=re.escape(f"estimator.coulomb_model = {bad!r}")):
        _validate(replace_section(cfg, "estimator", coulomb_model=bad))


def test_a_width_with_the_stick_model_is_named(cfg):
    with pytest.raises(ConfigError, match=r"estimator.coulomb_width = 0.05: must be 0 with "
                                          r'coulomb_model = "stick"'):
        _validate(replace_section(cfg, "estimator", coulomb_model="stick", coulomb_width=0.05))

"""The angle step's plausibility gate (issue 18, item 4): genuine motion passes, a
sample no motion explains is predicted through, too many in a row take the safe
path; C = Python on a glitchy sequence; the configuration's errors; balancing
survives single bad samples."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import built_library, replace_section

from pendubot.cside.build import build
from pendubot.cside.cbinding import CController
from pendubot.reference.controller import Controller
from pendubot.reference.estimator import AngleEstimator
from pendubot.reference.mpc import Status
from pendubot.reference.supervisor import BALANCING, SWINGUP
from pendubot_codegen.config import ConfigError, config_from_dict, default_config_path
from pendubot_codegen.design import make_design
from pendubot_codegen.model import X_MID, build_model

REPO = Path(__file__).resolve().parents[1]
RES = 2 * math.pi / 8000      # one count of the paper rig's encoders

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def _counts(q):
    return RES * np.floor(np.asarray(q, float) / RES)


@pytest.fixture(scope="module")
def c_default(tmp_path_factory):
    lib = build(REPO / "generated", tmp_path_factory.mktemp("build-gate"))
    return lib, json.loads((REPO / "generated" / "design.json").read_text())["hash"]


# --- genuine motion passes ------------------------------------------------------------

def _free_motion(cfg, x0, steps, kicks):
    """The model's own motion with u = 0 (an independent truth: no controller), rate
    impulses kicks[k] = (dq1, dq2) added at sample k: the true states."""
    m = build_model(cfg.plant)
    x = np.array(x0, float)
    xs = []
    for k in range(steps):
        if k in kicks:
            x = x + np.array([0.0, kicks[k][0], 0.0, kicks[k][1]])
        xs.append(x.copy())
        x = np.asarray(m.step(x, 0.0, cfg.mpc.T)).reshape(4)
    return np.array(xs)


#: a 25 rad/s impulse on the pendulum (within one sample of the gate's 30 rad/s), later
#: a hard kick of 40 rad/s over 40 ms that sends it over the top at 30+ rad/s
KICKS = {20: (0.0, 25.0), 120: (0.0, 10.0), 121: (0.0, 10.0), 122: (0.0, 10.0), 123: (0.0, 10.0)}


@pytest.mark.parametrize("kind", ["difference", "kf", "ekf"])
@pytest.mark.parametrize("reading", ["multi-turn", "wrapped", "turns-offset"])
def test_fast_genuine_motion_is_never_rejected(cfg, kind, reading):
    """The pendulum kicked to 25 rad/s, then over the top at 30+ rad/s (its free motion,
    KICKS), read by multi-turn encoders, wrapped ones (crossing +pi -> -pi) and ones off
    by whole turns: the gate takes every sample."""
    c = replace_section(cfg, "estimator", kind=kind)
    est = AngleEstimator(make_design(c))
    xs = _free_motion(c, [-math.pi / 2, 0.0, 0.3, 0.0], 300, KICKS)
    q = _counts(xs[:, [0, 2]])
    if reading == "wrapped":
        q = _wrap(q)
    elif reading == "turns-offset":
        q = q + np.array([6 * math.pi, -40 * math.pi])
    assert np.abs(xs[21:, 3]).max() > 20.0 and np.abs(xs[124:, 3]).max() > 30.0   # fast
    if reading == "wrapped":
        assert np.sum(np.abs(np.diff(q[:, 1])) > math.pi) >= 1    # and wraps
    est.reset()
    for k in range(len(q)):
        est.measure(q[k], SWINGUP, 0.0)
        assert est.missing == 0, (k, q[k])
        est.after_step(0.0, SWINGUP, 0.0)


# --- what it rejects ------------------------------------------------------------------

def _balanced(ctrl, cfg, steps, glitch):
    """Balancing from a small offset (set_history: balancing), 8000-count angles, with
    glitch(k, q) -> q changing the angles the step gets; true states, results, estimates."""
    m = build_model(cfg.plant)
    x = X_MID + np.array([0.01, 0.0, -0.01, 0.0])
    ctrl.reset()
    ctrl.set_history(BALANCING, 0.0, 0.0)
    xs, rs, es = [], [], []
    for k in range(steps):
        q = glitch(k, _counts([x[0], x[2]]))
        r = ctrl.step_angles(q)
        xs.append(x.copy())
        rs.append(r)
        es.append(ctrl.estimate())
        x = np.asarray(m.step(x, r.u, cfg.mpc.T)).reshape(4)
    return np.array(xs), rs, np.array(es)


BAD = {"arm jump 1 rad": lambda q: q + [1.0, 0.0],
       "pendulum jump -1 rad": lambda q: q + [0.0, -1.0],
       "1e300": lambda q: np.array([1e300, q[1]]),
       "-1e300": lambda q: np.array([q[0], -1e300]),
       "NaN": lambda q: np.array([math.nan, q[1]]),
       "inf": lambda q: np.array([q[0], math.inf]),
       "out of range": lambda q: q + [2e6, 0.0]}


@pytest.mark.parametrize("bad", list(BAD))
def test_an_implausible_sample_is_predicted_through(cfg, design, bad):
    """One bad sample at k = 50 while balancing: rejected (rejected = 1), the law goes
    on (status ok, balancing) on an estimate within 0.01 rad and 0.2 rad/s of the truth."""
    xs, rs, es = _balanced(Controller(design), cfg, 80,
                           lambda k, q: BAD[bad](q) if k == 50 else q)
    assert [r.rejected for r in rs[48:53]] == [0, 0, 1, 0, 0]
    assert all(r.status == Status.OK and r.mode == BALANCING for r in rs)
    e = es[50] - xs[50]
    assert abs(e[0]) < 0.01 and abs(e[2]) < 0.01 and abs(e[1]) < 0.2 and abs(e[3]) < 0.2, e


def test_a_plausible_jump_is_taken(cfg, design):
    """0.3 rad (below 30 rad/s x T + 0.1 rad) is a reading the gate cannot refuse."""
    _, rs, _ = _balanced(Controller(design), cfg, 60, lambda k, q: q + [0.3, 0] if k == 50 else q)
    assert all(r.rejected == 0 for r in rs)


@pytest.mark.parametrize("kind", ["difference", "ekf"])
def test_more_than_max_missing_take_the_safe_path_then_restart(cfg, kind):
    """gate_max_missing = 3 and a lasting 1 rad shift of the arm's reading from k = 50
    (an encoder that slipped): 3 samples bridged, the 4th takes the non-finite ramp (the
    torque moved toward 0 by at most du_max), the 5th is taken and the estimate
    restarts from it; without the gate the shift is taken at once."""
    c = replace_section(cfg, "estimator", kind=kind, gate_max_missing=3)
    d = make_design(c)
    xs, rs, es = _balanced(Controller(d), c, 60, lambda k, q: q + [1.0, 0] if k >= 50 else q)
    assert [r.rejected for r in rs[49:56]] == [0, 1, 2, 3, 4, 0, 0]
    assert [int(r.status) for r in rs[49:56]] == [0, 0, 0, 0, 1, 0, 0]
    assert np.all(np.isnan(es[53])) and np.all(np.isfinite(es[54:]))
    u52, u53 = rs[52].u, rs[53].u
    m = c.mpc
    assert u53 == min(max(0.0, u52 + m.du_min), u52 + m.du_max)   # the ramp toward 0
    assert abs(es[54][0] - (xs[54][0] + 1.0)) < 0.01             # on the shifted reading
    off = replace_section(c, "estimator", gate=False)
    _, rs, _ = _balanced(Controller(make_design(off)), off, 52,
                         lambda k, q: q + [1.0, 0] if k >= 50 else q)
    assert all(r.rejected == 0 for r in rs)


def test_nan_beyond_max_missing_is_the_nonfinite_ramp(cfg, design):
    """gate_max_missing NaN pairs bridged, the next one is PDB_ERR_NONFINITE; the
    controller then takes the first finite pair again."""
    M = cfg.estimator.gate_max_missing
    _, rs, es = _balanced(Controller(design), cfg, 50 + M + 10,
                          lambda k, q: np.array([math.nan, math.nan]) if 50 <= k <= 50 + M else q)
    assert [r.rejected for r in rs[50:52 + M]] == list(range(1, M + 2)) + [0]
    assert all(r.status == Status.OK for r in rs[:50 + M])
    assert rs[50 + M].status == Status.NONFINITE_MEASUREMENT
    assert all(r.status == Status.OK and r.mode == BALANCING for r in rs[51 + M:])


# --- C = Python ---------------------------------------------------------------------

def _glitchy(k, q):
    """Every kind of bad sample, and a lasting shift, over 400 steps of balancing."""
    g = {60: lambda q: q + [1.0, 0.0], 90: lambda q: np.array([1e300, q[1]]),
         120: lambda q: np.array([q[0], math.nan]), 150: lambda q: np.array([-math.inf, q[1]]),
         180: lambda q: q + [0.0, -0.8], 210: lambda q: q + [3e6, 0.0]}
    if k in g:
        return g[k](q)
    if 240 <= k < 252:                        # beyond gate_max_missing: the safe path
        return np.array([math.nan, math.nan])
    if k >= 300:                              # a slipped encoder: the restart
        return q + [0.0, 0.7]
    return q


def _c_equals_python(c, d, lib, h, glitch, steps=400):
    """The C angle step in closed loop, the Python reference fed the same angles."""
    m = build_model(c.plant)
    cc, py = CController(lib, h), Controller(d)
    for ctrl in (cc, py):
        ctrl.reset()
        ctrl.set_history(BALANCING, 0.0, 0.0)
    x = X_MID + np.array([0.01, 0.0, -0.01, 0.0])
    gap, statuses, rejected = 0.0, set(), []
    for k in range(steps):
        q = glitch(k, _counts([x[0], x[2]]))
        rc, rp = cc.step_angles(q), py.step_angles(q)
        assert (int(rc.status), rc.mode, rc.rejected) == (int(rp.status), rp.mode, rp.rejected), k
        ec, ep = cc.estimate(), py.estimate()
        assert np.array_equal(np.isnan(ec), np.isnan(ep)), k
        gap = max(gap, abs(rc.u - rp.u), float(np.max(np.abs(np.nan_to_num(ec - ep)))))
        statuses.add(int(rc.status))
        rejected.append(rc.rejected)
        x = np.asarray(m.step(x, rc.u, c.mpc.T)).reshape(4)
    return gap, statuses, rejected, x


def test_c_gate_equals_the_python_reference(cfg, design, c_default):
    gap, statuses, rejected, x = _c_equals_python(cfg, design, *c_default, _glitchy)
    assert gap <= 1e-9
    assert 1 in statuses and max(rejected) == 12     # the 12 NaN pairs (beyond 10: the ramp)
    assert sum(r > 0 for r in rejected) >= 6 + 12 + 1
    # (the slipped pendulum encoder then has it balance the wrong angle: it falls, and the
    # two go on together through the swing-up)


@pytest.fixture(scope="module")
def difference_delay1(cfg, tmp_path_factory):
    c = replace_section(cfg, "estimator", kind="difference", delay=1, gate_max_missing=4)
    return (c,) + built_library(c, tmp_path_factory, "gate-difference")


def test_c_gate_equals_the_python_reference_differences_delay1(difference_delay1):
    c, d, lib, h = difference_delay1
    gap, statuses, rejected, _ = _c_equals_python(c, d, lib, h, _glitchy, steps=320)
    assert gap <= 1e-9 and 1 in statuses and max(rejected) >= 5


# --- balancing survives single bad samples, C and Python ----------------------------

@pytest.mark.parametrize("side", ["python", "c"])
def test_balancing_survives_a_1_rad_jump_and_a_1e300_sample(cfg, design, c_default, side):
    ctrl = Controller(design) if side == "python" else CController(*c_default)

    def glitch(k, q):
        if k == 100:
            return q + [1.0, 0.0]
        if k == 200:
            return np.array([q[0], 1e300])
        return q
    xs, rs, _ = _balanced(ctrl, cfg, 400, glitch)
    assert all(r.mode == BALANCING and r.status == Status.OK for r in rs)
    assert [k for k, r in enumerate(rs) if r.rejected] == [100, 200]
    e = _wrap(xs[-100:, [0, 2]] - X_MID[[0, 2]])
    assert np.abs(e).max() < 1e-2


# --- the configuration ------------------------------------------------------------------

def _raw():
    with open(default_config_path(), "rb") as fh:
        return tomllib.load(fh)


@pytest.mark.parametrize("key,value,expected", [
    ("gate", 1, "estimator.gate = 1: must be true or false"),
    ("gate_rate", [30.0], "estimator.gate_rate = [30.0]: must be 2 finite numbers"),
    ("gate_rate", [0.0, 30.0], "estimator.gate_rate = [0.0, 30.0]: each rate must be in (0, 1e4]"),
    ("gate_rate", [30.0, -1.0], "estimator.gate_rate = [30.0, -1.0]: each rate"),
    ("gate_rate", [30.0, 2e4], "estimator.gate_rate = [30.0, 20000.0]: each rate"),
    ("gate_margin", -0.1, "estimator.gate_margin = -0.1: out of range"),
    ("gate_margin", 4.0, "estimator.gate_margin = 4.0: out of range"),
    ("gate_max_missing", -1, "estimator.gate_max_missing = -1: out of range"),
    ("gate_max_missing", 2.5, "estimator.gate_max_missing = 2.5: must be an integer"),
    ("angle_range", 3.0, "estimator.angle_range = 3.0: out of range: a range from 2 pi rad"),
    ("angle_range", math.inf, "estimator.angle_range = inf: must be finite"),
])
def test_bad_gate_keys_are_named(key, value, expected):
    raw = _raw()
    raw["estimator"][key] = value
    with pytest.raises(ConfigError) as e:
        config_from_dict(raw)
    assert expected in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_a_configuration_without_the_gate_keys_gets_the_documented_defaults(cfg):
    raw = _raw()
    for k in ("gate", "gate_rate", "gate_margin", "gate_max_missing", "angle_range"):
        del raw["estimator"][k]
    e = config_from_dict(raw).estimator
    assert (e.gate, e.gate_rate.v, e.gate_margin, e.gate_max_missing, e.angle_range) == (
        True, (30.0, 30.0), 0.1, 10, 1e6)
    assert e == cfg.estimator                 # the default configuration says the same
    data = (REPO / "generated" / "pdb_data.h").read_text()
    for line in ("#define PDB_EST_GATE 1", "#define PDB_EST_GATE_MAX_MISSING 10",
                 "#define PDB_EST_GATE_MARGIN (0.1)", "#define PDB_EST_ANGLE_RANGE (1000000.0)"):
        assert line in data

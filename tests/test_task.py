"""The task as data (issue 18, item 1): the [task] equilibrium, and the design at each
of Fig. 2's equilibria, against independent truths: a numpy model written from the
Lagrangian (mass matrix, Coriolis, gravity of the centres of mass; not eqs. 4-5 as
the code transcribes them), central finite differences of it, the matrix exponential,
the Riccati equation (15) written out here, LP certificates over the terminal
polytope itself (test_design's), and the planned swing-ups re-integrated by a finer
numpy RK4."""
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

from pendubot_codegen import task
from pendubot_codegen.config import ConfigError, config_from_dict, load_config
from pendubot_codegen.contract import design_json
from pendubot_codegen.design import make_design
from pendubot_codegen.export import task_scalars

from conftest import replace_section
from test_design import _certify

REPO = Path(__file__).resolve().parents[1]
CONFIGS = {"mid": REPO / "configs" / "paper.toml", "up-up": REPO / "configs" / "top.toml",
           "up-down": REPO / "configs" / "up_down.toml"}
ALL = ("mid", "up-up", "up-down", "down-down")
HALF_PI = math.pi / 2


# --- the independent model -----------------------------------------------------

def lagrange_f(p, x, u):
    """xdot of the pendubot from M(q) ddq + C(q, dq) dq + G(q) + F dq = (u, 0): link 1
    of mass m1 (centre lc1 from the shoulder, inertia I1 about it), link 2 of mass m2
    (centre lc2 from the elbow, I2), q1 from the horizontal, q2 relative to link 1."""
    q1, dq1, q2, dq2 = x
    a = p.m1 * p.lc1 ** 2 + p.I1 + p.m2 * p.l1 ** 2     # link 1 about the shoulder, + m2 l1^2
    b = p.m2 * p.lc2 ** 2 + p.I2                         # link 2 about the elbow
    c = p.m2 * p.l1 * p.lc2
    c2, s2 = math.cos(q2), math.sin(q2)
    M = np.array([[a + b + 2 * c * c2, b + c * c2], [b + c * c2, b]])
    cor = c * s2 * np.array([-2 * dq1 * dq2 - dq2 ** 2, dq1 ** 2])
    # gravity: the derivative of the centres' height g (m1 lc1 + m2 l1) sin q1 + g m2 lc2 sin(q1 + q2)
    grav = p.g * np.array([(p.m1 * p.lc1 + p.m2 * p.l1) * math.cos(q1) + p.m2 * p.lc2 * math.cos(q1 + q2),
                           p.m2 * p.lc2 * math.cos(q1 + q2)])
    fric = np.array([p.b1 * dq1, p.b2 * dq2])
    ddq = np.linalg.solve(M, np.array([u, 0.0]) - cor - grav - fric)
    return np.array([dq1, ddq[0], dq2, ddq[1]])


def rk4(p, x, u, h, steps):
    x = np.array(x, float)
    dt = h / steps
    for _ in range(steps):
        k1 = lagrange_f(p, x, u)
        k2 = lagrange_f(p, x + dt / 2 * k1, u)
        k3 = lagrange_f(p, x + dt / 2 * k2, u)
        k4 = lagrange_f(p, x + dt * k3, u)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def wrap(a):
    return (np.asarray(a, float) + np.pi) % (2 * np.pi) - np.pi


# --- the configuration key -------------------------------------------------------

def _raw(**task_table):
    import tomllib
    raw = tomllib.loads(CONFIGS["mid"].read_text())
    raw["task"] = task_table
    return raw


@pytest.mark.parametrize("value,expected", [
    ("top", r"task\.equilibrium = 'top': must be one of \"down-down\", \"mid\", \"up-down\", \"up-up\""),
    ("Mid", r"task\.equilibrium = 'Mid': must be one of"),
    ("", r"task\.equilibrium = '': must be one of"),
    (3, r"task\.equilibrium = 3: must be a string"),
    (True, r"task\.equilibrium = True: must be a string"),
    (["mid"], r"task\.equilibrium = \['mid'\]: must be a string"),
])
def test_bad_equilibrium_is_named(value, expected):
    with pytest.raises(ConfigError, match=expected) as e:
        config_from_dict(_raw(equilibrium=value))
    assert "\n" not in str(e.value)


def test_task_table_errors_are_named():
    with pytest.raises(ConfigError, match=r"task\.target: unknown key \(known here: equilibrium\)"):
        config_from_dict(_raw(equilibrium="mid", target="up"))
    raw = _raw()
    raw["task"] = "up-up"
    with pytest.raises(ConfigError, match=r"^task = 'up-up': must be a table$"):
        config_from_dict(raw)
    # down-down is where the plan starts: refused with the plan on, plain regulation without
    with pytest.raises(ConfigError, match=r"task\.equilibrium = 'down-down': is where the swing-up "
                                          r"plan starts .* swingup\.plan\.enabled = false"):
        config_from_dict(_raw(equilibrium="down-down"))
    raw = _raw(equilibrium="down-down")
    raw["swingup"]["plan"]["enabled"] = False
    assert config_from_dict(raw).task.equilibrium == "down-down"


def test_default_task_is_mid_and_the_shipped_files_say_so():
    import tomllib
    assert load_config().task.equilibrium == "mid"
    assert config_from_dict({k: v for k, v in _raw().items() if k != "task"}).task.equilibrium == "mid"
    for name, path in CONFIGS.items():
        assert tomllib.loads(path.read_text())["task"]["equilibrium"] == name
    packaged = REPO / "codegen" / "pendubot_codegen" / "configs" / "paper.toml"
    assert packaged.read_text() == CONFIGS["mid"].read_text()


# --- the design at each equilibrium (no plan: fast) ---------------------------------

@pytest.fixture(scope="module")
def designs():
    base = replace_section(load_config(), "swingup.plan", enabled=False)
    return {name: make_design(replace_section(base, "task", equilibrium=name)) for name in ALL}


@pytest.mark.parametrize("name", ALL)
def test_x_ref_is_an_equilibrium_of_the_lagrangian_model(designs, name):
    d = designs[name]
    # Fig. 2 by geometry: the arm up or down (q1 = +-pi/2), the pendulum along it or folded back
    assert abs(d.x_ref[0]) == HALF_PI and d.x_ref[2] in (0.0, math.pi) and d.u_ref == 0.0
    assert d.x_ref[1] == 0.0 and d.x_ref[3] == 0.0
    np.testing.assert_allclose(lagrange_f(d.config.plant, d.x_ref, 0.0), 0.0, atol=1e-12)
    assert d.equilibrium == name
    assert d.pendulum_ref == pytest.approx(d.x_ref[0] + d.x_ref[2], abs=0)
    assert d.pendulum_up == (math.sin(d.x_ref[0] + d.x_ref[2]) > 0.5)


@pytest.mark.parametrize("name", ALL)
def test_linearization_equals_central_differences(designs, name):
    d = designs[name]
    p, x0 = d.config.plant, d.x_ref
    h = 1e-6
    A = np.column_stack([(lagrange_f(p, x0 + h * e, 0.0) - lagrange_f(p, x0 - h * e, 0.0)) / (2 * h)
                         for e in np.eye(4)])
    B = (lagrange_f(p, x0, h) - lagrange_f(p, x0, -h)) / (2 * h)
    np.testing.assert_allclose(d.A, A, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(d.B.ravel(), B, rtol=1e-7, atol=1e-9)
    T = d.config.mpc.T
    np.testing.assert_allclose(d.Ad, expm(d.A * T), rtol=1e-12, atol=1e-14)
    # an unstable open loop except hanging (down-down: friction-damped oscillations)
    assert (np.linalg.eigvals(d.A).real.max() > 0) == (name != "down-down")


@pytest.mark.parametrize("name", ALL)
def test_riccati_equation_and_schur_stability(designs, name):
    d = designs[name]
    m = d.config.mpc
    for A, B, Q, P, K in ((d.Ad, d.Bd, m.Q_array, d.P_lq, d.K_lq),
                          (d.A_mpc, d.B_mpc, d.Q_mpc, d.P, d.K)):
        S = B.T @ P @ B + m.r
        rhs = Q + A.T @ P @ A - A.T @ P @ B @ np.linalg.solve(S, B.T @ P @ A)
        assert np.abs(rhs - P).max() <= 1e-9 * np.abs(P).max()
        np.testing.assert_allclose(K, -np.linalg.solve(S, B.T @ P @ A), rtol=1e-10, atol=1e-13)
        assert np.all(np.linalg.eigvalsh(P) > 0)
        assert np.abs(np.linalg.eigvals(A + B @ K)).max() < 1
    # the integrator is of q1 - q1* alone (eq. 27 with one output, paper-notes)
    np.testing.assert_array_equal(d.A_mpc[4], [1.0, 0, 0, 0, 1.0])
    np.testing.assert_array_equal(d.Phi, d.A_mpc + d.B_mpc @ d.K)


@pytest.mark.parametrize("name", ALL)
def test_terminal_set_is_invariant_and_admissible_by_lp(designs, name):
    d = designs[name]
    _certify(d.W, d.alpha_lo, d.alpha_hi, d.Phi, d.K, d.config.mpc)
    for mode in d.terminal_modes:   # a box where |Re| + |Im| <= 1, else a polygon
        lam = mode.eigenvalue
        if lam.imag != 0:
            assert (mode.sides == 4) == (abs(lam.real) + abs(lam.imag) <= 1)
    lo, hi = d.qp_bounds(np.zeros(d.n), 0.0)
    assert np.all(lo < 0) and np.all(hi > 0)       # f = 0 strictly feasible at x*
    assert d.n_rows == d.N + (d.N + 1) + d.W.shape[0]


def test_up_down_needs_the_polygon(designs):
    """Up-down's lightly damped pair (|Re| + |Im| > 1) takes the polygon fallback."""
    assert max(m.sides for m in designs["up-down"].terminal_modes) > 4


@pytest.mark.parametrize("name", ALL)
def test_the_runtimes_numbers_from_the_centres_heights(designs, name):
    """PDB_PEND_REF, PDB_PEND_E_REF, PDB_E_TOTAL_REF against heights: the pendulum's
    energy (zero upright) is -m2 g lc2 (1 - cos of its angle from upright); the total's
    potential g (m1 lc1 + m2 l1) sin q1 + g m2 lc2 sin(q1 + q2)."""
    d = designs[name]
    p = d.config.plant
    got = dict(task_scalars(d))
    up = d.x_ref[0] + d.x_ref[2]
    assert got["PEND_REF"] == up
    hang = 0.0 if math.sin(up) > 0 else 2.0
    assert got["PEND_E_REF"] == pytest.approx(-p.m2 * p.g * p.lc2 * hang, abs=1e-15)
    h = (p.m1 * p.lc1 + p.m2 * p.l1) * math.sin(d.x_ref[0]) + p.m2 * p.lc2 * math.sin(up)
    assert got["E_TOTAL_REF"] == pytest.approx(p.g * h, rel=1e-14)
    assert (got["START_Q1"], got["START_Q2"]) == (-HALF_PI, 0.0)     # hanging, at every task


def test_design_json_names_the_task_and_keeps_mids_bytes(designs):
    body = json.loads(design_json(designs["up-down"]))
    assert body["task"] == {"equilibrium": "up-down", "pendulum_ref": 1.5 * math.pi,
                            "pendulum_up": False}
    assert body["config"]["task"] == {"equilibrium": "up-down"}
    assert body["x_ref"] == [HALF_PI, 0.0, math.pi, 0.0]
    mid = json.loads(design_json(designs["mid"]))
    assert "task" not in mid and "task" not in mid["config"]     # the default: as before
    committed = (REPO / "generated" / "pdb_data.h").read_text()
    assert '#define PDB_TASK "mid"' in committed and "#define PDB_PEND_UP 1" in committed
    assert f"#define PDB_PEND_REF ({HALF_PI!r})" in committed


# --- the planned swing-ups (the shipped files: IPOPT, seconds each) ------------------

@pytest.fixture(scope="module")
def planned():
    return {name: make_design(load_config(path)) for name, path in CONFIGS.items()}


@pytest.mark.parametrize("name", list(CONFIGS))
def test_plan_goes_from_hanging_to_x_ref_within_its_bounds(planned, name):
    """Each sample where 40 RK4 steps of the Lagrangian model take the last one (the
    plan's b2); x_0 down-down, x_M x_ref at rest (angles by whole turns); the torque,
    rate and arm bounds hold."""
    d = planned[name]
    cfg, pl, m = d.config, d.config.swingup.plan, d.config.mpc
    p = dataclasses.replace(cfg.plant, b2=pl.pendulum_friction)
    X, U, L = d.plan_x, d.plan_u, d.plan_length
    assert L == round(pl.duration / m.T) and X.shape == (L + 1, 4)
    np.testing.assert_allclose(X[0], task.EQUILIBRIA["down-down"], atol=1e-10)
    end = X[-1] - d.x_ref
    np.testing.assert_allclose(wrap(end[[0, 2]]), 0.0, atol=1e-10)
    np.testing.assert_allclose(end[[1, 3]], 0.0, atol=1e-10)
    np.testing.assert_allclose(end[[0, 2]] / (2 * np.pi), np.round(end[[0, 2]] / (2 * np.pi)), atol=1e-10)
    for k in range(L):
        z = rk4(p, X[k], float(U[k]), m.T, 40)
        assert np.max(np.abs(z - X[k + 1])) < 1e-5, k      # RK4 with 4 vs 40 steps
    tol = 1e-7
    assert np.all(U <= pl.torque * m.u_max + tol) and np.all(U >= pl.torque * m.u_min - tol)
    du = np.diff(np.concatenate([[0.0], U, [0.0]]))
    assert np.all(du <= pl.rate * m.du_max + tol) and np.all(du >= pl.rate * m.du_min - tol)
    line = X[0, 0] + (X[-1, 0] - X[0, 0]) * np.linspace(0.0, 1.0, L + 1)
    assert np.max(np.abs(X[:, 0] - line)) <= pl.arm_range + tol
    # a swing-up, not a drift: the torque is used, and for the arm's equilibria the arm rose by pi
    assert np.max(np.abs(U)) > 0.5 * pl.torque * m.u_max
    assert X[-1, 0] - X[0, 0] == pytest.approx(d.x_ref[0] - X[0, 0], abs=1e-10)


def test_up_down_is_reached_with_the_pendulum_hanging(planned):
    """The plan's target is x_ref by whole turns nearest the start (task.plan_target): up-down
    ends at q2 = -pi, its pendulum's absolute angle back where it started, not turned over."""
    X = planned["up-down"].plan_x
    assert X[-1, 2] == pytest.approx(-math.pi, abs=1e-10)
    assert X[-1, 0] + X[-1, 2] == pytest.approx(X[0, 0] + X[0, 2], abs=1e-10)
    np.testing.assert_array_equal(task.plan_target(task.x_ref("down-down"), task.x_ref("mid")),
                                  task.x_ref("mid"))
    np.testing.assert_array_equal(task.plan_target(task.x_ref("down-down"), task.x_ref("up-up")),
                                  task.x_ref("up-up"))

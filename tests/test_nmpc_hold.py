"""The NMPC's route options for a rig off its model (docs/nmpc.md, "Holding and the plan's
margin"): stage weights changed at run time (pdb_nmpc_set_weights), the plan's torque
margin ([nmpc] u_tighten), the interior-point method's stop at the rounding floor, and the
route controller's switch to the hold weights. Each against the Python reference or a
truth independent of the code under test (the DARE, the bounds themselves, the KKT
residuals)."""
from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from pendubot_codegen.config import ConfigError, config_from_dict, load_config
from pendubot_codegen.model import build_model

from pendubot.cside.nmpc_cbinding import CNmpc, build_for
from pendubot.nmpc import riccati_ipm
from pendubot.nmpc.dynamics import stage_functions, terminal_weight
from pendubot.nmpc.problem import equilibrium_reference, ocp_from_config
from pendubot.nmpc.route import RouteSpec
from pendubot.nmpc.route_controller import RouteController
from pendubot.nmpc.rti import Rti

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_nmpc import MID, PAPER, random_qp  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TOL = 1e-9
HOLD_Q = np.diag([10.0, 1.0, 10.0, 0.1])


@pytest.fixture(scope="module")
def lib20(tmp_path_factory):
    """The paper's plant, N = 20 intervals of 0.02 s, a plan's margin of 0.3 N m."""
    ocp = ocp_from_config(load_config(PAPER), N=20, dt=0.02, u_tighten=0.3)
    lib, _ = build_for(ocp, equilibrium_reference("up-up"), tmp_path_factory.mktemp("hold"))
    return ocp, lib


def _loop(ocp, lib, samples, switch_at=None, Q=HOLD_Q, R=1.0):
    """The Python RTI on the model (RK4, 20 substeps) from mid towards the top, the C RTI fed
    the same states; at switch_at both get the weights (Q, R) and the DARE's P for them."""
    ref = equilibrium_reference("up-up")
    plant = build_model(ocp.plant, substeps=20)
    py, c = Rti(ocp, ref), CNmpc(lib)
    P0 = terminal_weight(ocp, stage_functions(ocp), ref)
    x, u = np.array(MID, float), 0.0
    py.reset(x, u)
    assert c.reset(x, u, ref) == 0 and c.set_terminal(P0) == 0
    us_py, us_c, plans = [], [], []
    for k in range(samples):
        if k == switch_at:
            py.set_weights(Q, R)
            py.rebuild()
            A, B = (np.array(m) for m in py.fns.F_jac(ref.x, ref.u))
            P = solve_discrete_are(A, B.reshape(4, 1), Q, np.array([[R]]))   # scipy's, not ours
            assert np.abs(P - py.P).max() <= 1e-8 * np.abs(P).max()
            assert c.set_weights(Q, R) == 0 and c.set_terminal(P) == 0
        s = py.step(x, u)
        sc = c.step(x, ref)
        us_py.append(s.u)
        us_c.append(sc.u)
        plans.append(c.plan_u)
        u = s.u
        x = plant.step(x, u, ocp.dt)
    return np.array(us_py), np.array(us_c), np.array(plans)


def test_set_weights_with_sqp_iterations_c_equals_python(tmp_path):
    """[nmpc] sqp_iterations = 3 with the weights switched at run time: the switch rebuilds the
    prepared QP (no extra Gauss-Newton steps on it, in the C as in the Python) and the two stay
    together."""
    ocp = ocp_from_config(load_config(PAPER), N=20, dt=0.02, u_tighten=0.3, sqp_iterations=3)
    lib, _ = build_for(ocp, equilibrium_reference("up-up"), tmp_path)
    up, uc, _ = _loop(ocp, lib, 120, switch_at=60)
    assert np.abs(up - uc).max() <= TOL


def test_set_weights_c_equals_python_and_changes_the_law(lib20):
    ocp, lib = lib20
    up, uc, _ = _loop(ocp, lib, 120, switch_at=60)
    assert np.abs(up - uc).max() <= TOL
    base, _, _ = _loop(ocp, lib, 120)
    assert np.array_equal(base[:60], up[:60])
    assert np.abs(base[60:] - up[60:]).max() > 1e-3   # the weights act


@pytest.mark.parametrize("Q, R", [
    (np.array([[1.0, 0.5, 0, 0], [0.4, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]), 1.0),  # not symmetric
    (np.diag([1.0, -1.0, 1.0, 1.0]), 1.0),                                        # a negative weight
    (HOLD_Q, 0.0),
    (HOLD_Q, -1.0),
    (np.diag([1.0, np.nan, 1.0, 1.0]), 1.0),
    (HOLD_Q, np.inf),
    (np.array([[1.0, 2, 0, 0], [2, 1.0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]), 1.0),   # indefinite
])
def test_set_weights_refuses_and_changes_nothing(lib20, Q, R):
    ocp, lib = lib20
    ref = equilibrium_reference("up-up")
    a, b = CNmpc(lib), CNmpc(lib)
    for c in (a, b):
        assert c.reset(MID, 0.0, ref) == 0
    assert a.set_weights(Q, R) == 5                          # PDB_NMPC_ERR_ARG
    assert a.step(MID, ref).u == b.step(MID, ref).u
    with pytest.raises(ValueError, match="set_weights"):     # the Python refuses the same
        Rti(ocp, ref).set_weights(Q, R)


def test_semidefinite_weights_with_zeros_are_taken(lib20):
    _, lib = lib20
    c = CNmpc(lib)
    assert c.set_weights(np.diag([1.0, 0.0, 1.0, 0.0]), 1.0) == 0


def test_the_margin_ramps_in_from_a_torque_at_its_bound(tmp_path):
    """u_tighten = 0.3 with rate bounds of 0.1 a stage and u_prev at u_max: a plain margin at
    stage 1 (u_1 <= 0.7, u_1 >= u_0 - 0.1 >= 0.9 - ...) would be infeasible; ramped in it is
    min(0.3, 0.1 k), every QP solves, the C equals the Python."""
    ocp = ocp_from_config(load_config(PAPER), N=20, dt=0.02, u_tighten=0.3, du_min=-0.1,
                          du_max=0.1)
    ref = equilibrium_reference("up-up")
    lib, _ = build_for(ocp, ref, tmp_path)
    py, c = Rti(ocp, ref), CNmpc(lib)
    x = np.array(MID, float) + [0.0, 0.0, 0.05, 0.0]
    py.reset(x, ocp.u_max)
    assert c.reset(x, ocp.u_max, ref) == 0
    c.set_terminal(py.P)
    s, sc = py.step(x, ocp.u_max), c.step(x, ref)
    assert s.qp_status == 0 and sc.status == 0 and abs(s.u - sc.u) <= TOL
    plan = c.plan_u
    for k in range(1, len(plan)):
        assert abs(plan[k]) <= ocp.u_max - min(0.3, 0.1 * k) + 1e-8


def test_the_plans_margin(lib20):
    """u_0 may use the whole range, u_1..u_N-1 stay u_tighten inside it; the C's plans are the
    Python's."""
    ocp, lib = lib20
    up, uc, plans = _loop(ocp, lib, 80)
    assert np.abs(up - uc).max() <= TOL
    m = ocp.u_max - ocp.u_tighten
    assert np.abs(plans[:, 1:]).max() <= m + 1e-8
    assert np.abs(up).max() > m + 0.05          # the applied torque went past the plans' bound
    assert np.abs(up).max() <= ocp.u_max + 1e-12


def test_ipm_stops_at_the_rounding_floor_with_an_accurate_iterate(lib20):
    """res_tol = 0 cannot be met: the iterations stop once mu < 1e-3 tol (status 1, before
    the cap) with the iterate the solution's (the KKT residuals of a converged solve), and the
    C stops at the same iteration."""
    _, lib = lib20
    qp, z0 = random_qp(np.random.default_rng(3))
    ok = riccati_ipm.solve(qp, z0)
    stop = riccati_ipm.solve(qp, z0, res_tol=0.0, max_iter=200)
    assert ok.status == 0 and stop.status == 1 and stop.iterations < 200
    assert np.abs(stop.v - ok.v).max() <= 1e-8 and np.abs(stop.z - ok.z).max() <= 1e-8
    c = lib.qp_solve(qp, z0, res_tol=0.0, max_iter=200)
    assert c["status"] == 1 and c["iterations"] == stop.iterations


class _FakeRti:
    """Records the weights the route controller asks for; steps to 0 N m."""

    def __init__(self, ocp):
        self.ocp, self.fails, self.status, self.calls = ocp, 0, 0, []

    def set_weights(self, Q, R, ref):
        self.calls.append(("hold" if np.array_equal(Q, HOLD_Q) else "transfer", R))

    def reset(self, x, u_prev, ref):
        pass

    def step(self, x, ref):
        return 0.0


def test_route_controller_holds_from_the_first_sample_inside_until_the_next_leg():
    ocp = ocp_from_config(load_config(PAPER), dt=0.01)
    rti = _FakeRti(ocp)
    spec = RouteSpec(("mid", "up-up", "mid"), dwell=0.05, settle=0.05, leg_timeout=5.0)
    ctl = RouteController(rti, spec, 0.01, 0.01, None, hold=(HOLD_Q, 2.0))
    assert rti.calls == [("transfer", ocp.R)]            # reset: the transfer's
    far = np.array(MID) + [0.3, 0.0, 0.0, 0.0]
    top = np.array(equilibrium_reference("up-up").x)
    log = []
    for k in range(40):                                    # far from the top, then at it
        ctl.step(far if k < 10 else top)
        log.append(list(rti.calls))
    assert log[9] == [("transfer", ocp.R)]
    assert log[10][-1] == ("hold", 2.0) and len(log[10]) == 2   # the first sample inside
    assert ctl.seq.leg == 1 and rti.calls[-1] == ("transfer", ocp.R)   # the next leg: back
    assert ctl.hold_switches == 2


@pytest.mark.parametrize("nmpc, key", [
    ({"hold_Q": [[1.0, 0.0], [0.0, 1.0]]}, "nmpc.hold_Q"),
    ({"hold_Q": [[1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}, "nmpc.hold_Q"),
    ({"hold_R": -1.0}, "nmpc.hold_R"),
    ({"u_tighten": -0.1}, "nmpc.u_tighten"),
    ({"u_tighten": 1.0}, "nmpc.u_tighten"),                # half of the paper's +-1 N m range
])
def test_configuration_refuses(nmpc, key):
    import tomllib
    raw = tomllib.loads(PAPER.read_text(encoding="utf-8"))
    raw["nmpc"] = nmpc
    with pytest.raises(ConfigError, match=key):
        config_from_dict(raw)


def test_hold_weights_resolve():
    import tomllib
    raw = tomllib.loads(PAPER.read_text(encoding="utf-8"))
    raw["nmpc"] = {"R": 3.0}
    assert config_from_dict(raw).nmpc.hold_weights is None           # no switch
    raw["nmpc"] = {"R": 3.0, "hold_R": 0.5}
    Q, R = config_from_dict(raw).nmpc.hold_weights
    assert R == 0.5 and np.array_equal(Q, config_from_dict(raw).nmpc.Q_array)
    Q, R = load_config(ROOT / "configs" / "route.toml").nmpc.hold_weights
    assert np.array_equal(Q, HOLD_Q) and R == 1.0

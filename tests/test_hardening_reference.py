"""Finding 1 of issue 13: the Python reference on absurd but finite measurements does
exactly what the generated C does (same status, same torque), and stays usable."""
import json
from pathlib import Path

import numpy as np
import pytest

from pendubot.cside.build import build
from pendubot.cside.cbinding import CController
from pendubot.reference.controller import Controller
from pendubot.reference.mpc import Status

REPO = Path(__file__).resolve().parents[1]
GEN = REPO / "generated"


@pytest.fixture(scope="module")
def c_lib(tmp_path_factory):
    lib = build(GEN, tmp_path_factory.mktemp("build-hardening"))
    return lib, json.loads((GEN / "design.json").read_text())["hash"]


def _huge_states(n, seed):
    """Rates from 1e12 to 1.8e308 with dq2 = -dq1 (the pendulum's rate stays ~0, so the
    state stays inside the exit box and the QP sees the rates)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        r = 10 ** rng.uniform(12, 308.25) * rng.choice([-1.0, 1.0])
        out.append(([-np.pi / 2 + rng.normal() * 0.05, r, np.pi + rng.normal() * 0.05, -r],
                    float(rng.uniform(-1, 1))))
    return out


def test_review_case_gives_the_c_status_and_stays_usable(design, c_lib):
    lib, h = c_lib
    x = [-1.5707963, 1e20, 3.14159, -1e20]
    py, c = Controller(design), CController(lib, h)
    for ctrl in (py, c):
        ctrl.set_history(1, 0.5, 0.0)
    rp, rc = py.step(x), c.step(x)
    assert rc.status == Status.QP_INFEASIBLE
    assert (rp.status, rp.u, rp.fallback) == (rc.status, rc.u, rc.fallback)
    assert rp.iterations == rc.iterations
    # and the next, ordinary, step is solved again, as the C's
    x2 = [-1.5707963, 0.0, 3.14159, 0.0]
    rp, rc = py.step(x2), c.step(x2)
    assert (rp.status, rp.mode) == (rc.status, rc.mode) == (Status.OK, 1)
    assert abs(rp.u - rc.u) <= 1e-9


@pytest.mark.parametrize("cap", [None, 1, 2, 5])
def test_huge_finite_states_match_the_c(design, c_lib, cap):
    lib, h = c_lib
    c = CController(lib, h)
    py = Controller(design) if cap is None else Controller(design, max_iter=cap)
    c.set_max_iter(cap or design.config.solver.max_iter)
    try:
        for x, up in _huge_states(60, seed=13 + (cap or 0)):
            for ctrl in (py, c):
                ctrl.reset()
                ctrl.set_history(1, up, 0.0)
            rp, rc = py.step(x), c.step(x)
            assert np.isfinite(rp.u) and design.config.mpc.u_min <= rp.u <= design.config.mpc.u_max
            assert (rp.status, rp.mode, rp.fallback) == (rc.status, rc.mode, rc.fallback), (x, up)
            assert rp.u == pytest.approx(rc.u, abs=1e-9), (x, up)
            assert rp.iterations == rc.iterations, (x, up)
    finally:
        c.set_max_iter(design.config.solver.max_iter)

"""The structured QP backend (solver.backend = "riccati", docs/qp_riccati.md): the stage
form against the generated condensed rows, the method (Python and the generated C) against
independent truths: DAQP's solution, the KKT conditions checked directly, a closed form."""
import ctypes
import json
import os
import shutil

import numpy as np
import pytest

from conftest import built_library, replace_section
from qp_truth import kkt_residuals
from pendubot.cside.verify import random_cases
from pendubot.reference.qp_riccati import RiccatiIpm
from pendubot.reference.qpsolvers import DaqpQp, make_qp
from pendubot.reference.status import Status
from pendubot_codegen import qp_stages
from pendubot_codegen.design import make_design

EXACT = 1e-9
C_SOLVED, C_MAXITER, C_INFEASIBLE = 0, 1, 2


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def qp_bounds_of_cases(design, n, seed):
    """(lo, hi) of the cold balancing cases that need a QP (f = 0 infeasible)."""
    xs, ups, eps = random_cases(design, n, seed)
    out = []
    for x, up, e in zip(xs, ups, eps):
        dx = x - design.x_ref
        dx[0], dx[2] = _wrap(dx[0]), _wrap(dx[2])
        lo, hi = design.qp_bounds(np.r_[dx, e], up)
        if not (np.all(lo <= 0) and np.all(hi >= 0)):
            out.append((lo, hi))
    return out


@pytest.fixture(scope="module")
def cases(design):
    daqp = DaqpQp(design)
    out = []
    for lo, hi in qp_bounds_of_cases(design, 150, 7):
        daqp.reset()
        st, f, _ = daqp.solve(lo, hi)
        out.append((lo, hi, st, f))
    assert sum(st == Status.OK for *_, st, _ in out) > 40
    assert sum(st == Status.QP_INFEASIBLE for *_, st, _ in out) > 3
    return out


@pytest.mark.parametrize("modal", [False, True])
def test_the_stage_rows_condense_to_the_generated_qp(design, modal):
    sq = qp_stages.stage_form(design, modal=modal)
    C = qp_stages.condense(sq)
    assert C.shape == design.Aqp.shape
    assert np.abs(C - design.Aqp).max() <= 1e-12 * max(1.0, np.abs(design.Aqp).max())
    if modal:   # the modal A is sparse (Phi's blocks) and its last column zero
        assert np.count_nonzero(sq.A) < 0.5 * sq.A.size and not np.any(sq.A[:, -1])


def test_the_stage_form_without_integrator_or_junction_row(cfg):
    c = replace_section(cfg, "mpc.integral", enabled=False)
    c = replace_section(c, "mpc", junction_rate_row=False)
    c = replace_section(c, "swingup.plan", enabled=False)
    d = make_design(c)
    sq = qp_stages.stage_form(d, modal=True)
    assert sq.nz == d.n + 1 == 5
    assert np.abs(qp_stages.condense(sq) - d.Aqp).max() <= 1e-12


def test_the_python_method_is_exact_against_daqp_and_the_kkt_conditions(design, cases):
    ipm = RiccatiIpm(design.s, design.Aqp, 60)
    solved = 0
    for lo, hi, st_daqp, f_daqp in cases[:30]:
        st, f, it = ipm.solve(lo, hi)
        assert st == st_daqp, (st, st_daqp, it)
        if st == Status.OK:
            solved += 1
            assert np.abs(f - f_daqp).max() <= EXACT
            viol, stat, sign_err, _ = kkt_residuals(design.s, design.Aqp, lo, hi, f)
            assert viol <= 1e-11 and stat <= 1e-8 and sign_err <= 1e-8
    assert solved > 10


def test_a_closed_form_case(design):
    """One amplitude row moved off zero: argmin s f'f s.t. 0.05 <= f_0 <= 0.1 (the other rows
    loose) is f = 0.05 e_0."""
    lo, hi = design.lo.copy(), design.hi.copy()
    lo[0], hi[0] = 0.05, 0.1
    f_star = np.zeros(design.N)
    f_star[0] = 0.05
    r = design.Aqp @ f_star
    assert np.all(r >= lo) and np.all(r <= hi)
    st, f, _ = make_qp(design, "riccati").solve(lo, hi)
    assert st == Status.OK and np.abs(f - f_star).max() <= 1e-12


@pytest.fixture(scope="module")
def clib(cfg, tmp_path_factory):
    c = replace_section(cfg, "solver", backend="riccati", max_iter=60)
    d, lib, h = built_library(c, tmp_path_factory, "riccati")
    so = ctypes.CDLL(str(lib))
    so.pdb_qp_backend.restype = ctypes.c_char_p
    assert so.pdb_qp_backend() == b"riccati"
    return d, so, lib, h


def c_solve(so, lo, hi, n):
    dp = ctypes.POINTER(ctypes.c_double)
    lo = np.ascontiguousarray(lo, float)
    hi = np.ascontiguousarray(hi, float)
    f = np.full(n, np.nan)
    it = ctypes.c_int(-1)
    st = so.pdb_qp_solve(lo.ctypes.data_as(dp), hi.ctypes.data_as(dp), f.ctypes.data_as(dp),
                         ctypes.byref(it))
    return st, f, it.value


def test_the_c_backend_equals_daqp_and_the_python_method(clib, cases):
    d, so, _, _ = clib
    ipm = RiccatiIpm(d.s, d.Aqp, 60)
    for i, (lo, hi, st_daqp, f_daqp) in enumerate(cases):
        st, f, it = c_solve(so, lo, hi, d.N)
        if st_daqp == Status.OK:
            assert st == C_SOLVED and np.abs(f - f_daqp).max() <= EXACT, (i, st, it)
        else:
            assert st == C_INFEASIBLE, (i, st, it)
            assert np.all(np.isnan(f))      # not written unless solved
        if i % 10 == 0:                     # the same iterations as the Python method
            st_py, f_py, it_py = ipm.solve(lo, hi)
            assert it == it_py and (st == C_SOLVED) == (st_py == Status.OK)


def test_the_c_backend_on_inconsistent_bounds_and_at_the_cap(clib, cases):
    d, so, _, _ = clib
    # amplitude row 0 and rate row 0 are both f_0: [0.7, 0.8] against [du_min, du_max] = [-0.5, 0.5]
    lo, hi = d.lo.copy(), d.hi.copy()
    lo[0], hi[0] = 0.7, 0.8
    st, f, it = c_solve(so, lo, hi, d.N)
    assert st in (C_INFEASIBLE, C_MAXITER) and np.all(np.isnan(f))
    # crossed bounds on one row
    lo, hi = d.lo.copy(), d.hi.copy()
    lo[3], hi[3] = 0.3, 0.2
    st, f, it = c_solve(so, lo, hi, d.N)
    assert st != C_SOLVED and np.all(np.isnan(f))
    hard = max((c for c in cases if c[2] == Status.OK), key=lambda c: c_solve(so, c[0], c[1], d.N)[2])
    assert so.pdb_qp_set_max_iter(0) == -1
    assert so.pdb_qp_set_max_iter(2) == 0
    try:
        st, f, it = c_solve(so, hard[0], hard[1], d.N)
        assert st == C_MAXITER and it == 2 and np.all(np.isnan(f))
    finally:
        assert so.pdb_qp_set_max_iter(60) == 0
    st, f, it = c_solve(so, hard[0], hard[1], d.N)
    assert st == C_SOLVED and np.abs(f - hard[3]).max() <= EXACT


def test_the_c_controller_with_the_backend_equals_the_python_reference(clib):
    """Through the controller (pdb_step): verify's random-state and transient checks, the
    statuses equal, the QP solutions exact against qpOASES (1e-9)."""
    from pendubot.cside import verify as V
    d, _, lib, h = clib
    r = V.check_random(lib, d, h, n=40, seed=5)
    assert r["passed"], r
    assert r["outcomes"]["solved"] > 5 and r["max_solution_gap_vs_exact"] <= EXACT
    t = V.check_transients(lib, d, h, n=1, duration=1.0)
    assert t["passed"] and t["qp_steps"] > 0, t


HAVE_PIL = shutil.which("arm-none-eabi-gcc") is not None and shutil.which("qemu-system-arm") is not None


@pytest.mark.skipif(not HAVE_PIL and os.environ.get("PDB_REQUIRE_PIL") != "1",
                    reason="needs gcc-arm-none-eabi, libnewlib-arm-none-eabi, qemu-system-arm")
def test_pil_of_the_structured_backend_fits_T_at_480_MHz(tmp_path, capsys):
    """configs/riccati.toml on the M7: the torques of the host C and the Python reference, and
    every step of the cold cases within T = 10 ms at 480 MHz (4.8 M instructions)."""
    from pathlib import Path

    from pendubot.cli import main
    cfg_file = str(Path(__file__).resolve().parents[1] / "configs" / "riccati.toml")
    gen = tmp_path / "gen"
    assert main(["generate", "--config", cfg_file, "--out", str(gen)]) == 0
    out = tmp_path / "pil.json"
    rc = main(["pil", "--config", cfg_file, "--generated", str(gen), "--build-dir", str(tmp_path / "pil"),
               "--cases", "40", "--json", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    r = json.loads(out.read_text())
    assert r["passed"] and r["host"]["max_abs_difference_to_pil"] == 0.0
    assert r["cases"]["max_torque_gap"] <= EXACT and r["closed_loop"]["max_torque_gap"] <= EXACT
    ins = r["instructions"]
    assert ins["cases"]["max"] <= ins["budget_at_mhz"] == 4_800_000
    assert "pil" in text and r["cases"]["qp_iterations_max"] > 5


def test_failed_polishes_count_against_the_cap(clib):
    """A polish that fails costs qp_stages.POLISH_COST iterations of the budget, so a solve's
    work is bounded by max_iter (plus one last polish) however often it polishes: a state
    that polishes three times and is solved at iteration k with cap 60 ends at the cap of
    k - 1 + 2 POLISH_COST (MAXITER, nothing written; without the count it would be solved),
    and is solved with one more; C and Python alike."""
    d, so, _, _ = clib

    class Counting(RiccatiIpm):
        def _polish(self, *a, **k):
            self.polishes += 1
            return super()._polish(*a, **k)
    ipm = Counting(d.s, d.Aqp, 60)
    for lo, hi in qp_bounds_of_cases(d, 400, 11):
        ipm.polishes = 0
        st, f, it = ipm.solve(lo, hi)
        if st == Status.OK and ipm.polishes == 3:
            break
    else:
        pytest.fail("no state of the 400 polishes three times")
    # the budget after the last interior-point iteration before the passing polish: it - 1
    # iterations and the two failed polishes
    spent = it - 1 + 2 * qp_stages.POLISH_COST
    try:
        for cap, want in ((spent, C_MAXITER), (spent + 1, C_SOLVED)):
            assert so.pdb_qp_set_max_iter(cap) == 0
            st_c, f_c, it_c = c_solve(so, lo, hi, d.N)
            st_py, f_py, it_py = RiccatiIpm(d.s, d.Aqp, cap).solve(lo, hi)
            assert st_c == want and (st_py == Status.OK) == (want == C_SOLVED), (cap, st_c, st_py)
            assert it_c == it_py
            if want == C_MAXITER:
                assert np.all(np.isnan(f_c))
            else:
                assert np.abs(f_c - f_py).max() <= EXACT
    finally:
        assert so.pdb_qp_set_max_iter(60) == 0

"""The generated C beside the Python reference: model functions, controller replay,
random states against an exact solve, failure paths, sanitizers, and the
no-allocation rule. Every controller test runs for both QP backends: the
committed generated/ (DAQP, the default) and an OSQP folder generated here."""
import dataclasses
import importlib.metadata
import json
import subprocess
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from pendubot.cside import verify as V
from pendubot.cside.build import build
from pendubot.cside.cbinding import CController, CModel, StaleLibraryError
from pendubot.reference.controller import Controller
from pendubot.reference.mpc import Status
from pendubot.sim.simulate import initial_state, metrics, simulate
from pendubot_codegen.config import load_config
from pendubot_codegen.design import make_design
from pendubot_codegen.export import generate

from conftest import built_library

REPO = Path(__file__).resolve().parents[1]
GEN = REPO / "generated"


VARIANTS = {"daqp": dict(backend="daqp", warm_start="keep"),
            "daqp-shift": dict(backend="daqp", warm_start="shift"),
            # OSQP with the iteration cap it needs to converge on the random states
            "osqp": dict(backend="osqp", warm_start="keep", max_iter=4000)}


@pytest.fixture(scope="module", params=list(VARIANTS))
def variant(request, cfg, design, tmp_path_factory):
    """A generated folder of one backend (and warm start), built: design, lib, hash, folder."""
    solver = dataclasses.replace(cfg.solver, **VARIANTS[request.param])
    if solver == cfg.solver:
        d, gen = design, GEN
    else:
        d = make_design(dataclasses.replace(cfg, solver=solver))
        gen = tmp_path_factory.mktemp(request.param) / "generated"
        generate(d, gen)
    lib = build(gen, tmp_path_factory.mktemp("build-" + request.param))
    h = json.loads((gen / "design.json").read_text())["hash"]
    return SimpleNamespace(backend=solver.backend, name=request.param, design=d, lib=lib, hash=h,
                           gen=gen, reference=V.reference_run(d))


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    return build(GEN, tmp_path_factory.mktemp("build"))


def test_default_backend_is_daqp_and_pinned_to_the_vendored_core(cfg):
    assert cfg.solver.backend == "daqp"
    vendored = (REPO / "runtime_c" / "vendor" / "daqp" / "VERSION").read_text().strip()
    assert importlib.metadata.version("daqp") == vendored
    assert "QP backend: daqp" in (GEN / "pdb_data.h").read_text()
    assert not (GEN / "osqp").exists()


def test_c_selftest_passes(variant):
    p = subprocess.run([str(variant.lib.parent / "pdb_selftest")], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert "0 failed" in p.stdout


def test_model_functions_match_casadi(lib, design):
    """f, Jacobians, RK4 step and both energies, C vs CasADi, 1000 seeded states."""
    r = V.check_model(lib, design, n=1000, seed=3)
    assert r["passed"], r["max_rel_gap"]


def test_c_jacobian_matches_finite_differences_of_c_f(lib, rng):
    c = CModel(lib)
    for _ in range(20):
        x, u, h = rng.uniform(-3, 3, 4), rng.uniform(-1, 1), 1e-6
        A, B = c.jac(x, u)
        A_fd = np.column_stack([(c.f(x + h * e, u) - c.f(x - h * e, u)) / (2 * h) for e in np.eye(4)])
        B_fd = (c.f(x, u + h) - c.f(x, u - h)) / (2 * h)
        assert np.allclose(A, A_fd, rtol=1e-6, atol=1e-5) and np.allclose(B, B_fd, rtol=1e-6, atol=1e-5)
    with pytest.raises(ValueError, match=r"x has shape \(5,\)"):
        c.jac(np.zeros(5), 0.0)
    with pytest.raises(ValueError, match="u = nan"):
        c.f(np.zeros(4), float("nan"))


def test_replay_matches_python(variant):
    """The Python closed loop's measured states, fed to the C controller step by step."""
    r = V.check_replay(variant.lib.parent / "pdb_replay", variant.reference)
    assert r["mode_mismatches"] == 0 and r["max_torque_gap"] <= 1e-6, r
    assert r["steps"] == len(variant.reference.u)


def test_replay_tool_names_the_bad_line(lib):
    p = subprocess.run([str(lib.parent / "pdb_replay")], input="0 0 0 0\n# c\n1 2 x\n",
                       capture_output=True, text=True)
    assert p.returncode == 2 and "line 3" in p.stderr
    p = subprocess.run([str(lib.parent / "pdb_replay")], input="history 1 7.5 0\n0 0 0 0\n",
                       capture_output=True, text=True)
    assert p.returncode == 2 and "history 1 7.5 0 refused" in p.stderr


def test_random_states_match_python_and_exact(variant):
    """1000 seeded states in and near the balancing region, u(k-1) and integrator
    random: C torque = Python torque, C QP solution = the qpOASES solution (to the
    backend's tolerance), torques within bounds (also where the QP is infeasible),
    and every kind of row (amplitude, rate, terminal) active in some of them."""
    d = variant.design
    r = V.check_random(variant.lib, d, variant.hash, n=1000, seed=0)
    assert r["status_mismatches"] == 0 and r["torques_out_of_bounds"] == 0
    assert r["max_torque_gap"] <= 1e-6
    assert r["exact_solve_failures"] == 0
    assert r["max_solution_gap_vs_exact"] <= V.qp_tolerance(d) <= (1e-9 if variant.backend == "daqp" else 1e-5)
    assert min(r["states_with_active_rows"].values()) >= 50, r["states_with_active_rows"]
    assert r["outcomes"]["solved"] >= 300 and r["outcomes"]["shortcut"] >= 50, r["outcomes"]
    assert r["outcomes"].get("qp_infeasible", 0) >= 20, r["outcomes"]


def test_consecutive_warm_started_qps_match_python(variant):
    """Balancing transients: hundreds of consecutive QPs, each warm-started from the
    last (kept or shifted working set, OSQP iterates), C against Python."""
    r = V.check_transients(variant.lib, variant.design, variant.hash, n=20, seed=1)
    assert r["qp_steps"] >= 100 and r["max_torque_gap"] <= 1e-6, r


def test_multi_turn_angle_does_not_wind_up_the_integrator(variant):
    """q1 one turn away from q1* is the same equilibrium: the integrator (of the
    wrapped deviation) stays at 0 and the torque at 0, in C and in Python."""
    d = variant.design
    x = d.x_ref.copy()
    x[0] += 2 * np.pi
    c, py = CController(variant.lib, variant.hash), Controller(d)
    for ctrl in (c, py):
        ctrl.reset()
        ctrl.set_history(1, 0.0, 0.0)
        for _ in range(200):
            r = ctrl.step(x)
            assert r.mode == 1 and r.status == Status.OK and abs(r.u) < 1e-9
    assert py.eps == 0.0


def test_c_daqp_equals_the_daqp_package(lib, design):
    """The generated DAQP step (the default generated/) against the daqp Python
    package on the same QPs."""
    import daqp
    d = design
    c = CController(lib, json.loads((GEN / "design.json").read_text())["hash"])
    ref = Controller(d)
    xs, ups, eps = V.random_cases(d, 300, seed=9)
    compared = 0
    for x, up, ep in zip(xs, ups, eps):
        c.reset()
        c.set_history(1, up, ep)
        ref.set_history(1, up, ep)
        lo, hi = d.qp_bounds(ref.mpc_state(x), up)
        r = c.step(x)
        if r.status != Status.OK or r.shortcut:
            continue
        f, _, flag, _ = daqp.solve(2 * d.s * np.eye(d.N), np.zeros(d.N), d.Aqp, hi, lo,
                                   np.zeros(d.n_rows, dtype=np.intc), primal_tol=1e-10)
        assert flag == 1
        assert np.abs(c.perturbations() - f).max() <= 1e-9
        compared += 1
    assert compared >= 100


def test_exact_qp_agrees_with_quadprog(design):
    """The verifier's own truth (qpOASES) against a second, unrelated one."""
    from qp_truth import exact_solve, kkt_residuals
    ex = V.ExactQp(design)
    xs, ups, eps = V.random_cases(design, 60, seed=5)
    checked = 0
    for x, up, ep in zip(xs, ups, eps):
        c = Controller(design)
        c.set_history(1, up, ep)
        lo, hi = design.qp_bounds(c.mpc_state(x), up)
        try:
            f_q = exact_solve(design.s, design.Aqp, lo, hi)
        except ValueError:      # infeasible: quadprog says so by raising
            continue
        f_o = ex.solve(lo, hi)
        assert f_o is not None and np.abs(f_o - f_q).max() <= 1e-9
        viol, stat, sign, _ = kkt_residuals(design.s, design.Aqp, lo, hi, f_o)
        assert viol <= 1e-9 and stat <= 1e-8 and sign <= 1e-9
        checked += 1
    assert checked >= 30


def test_set_history_refuses_bad_values(variant):
    c, py = CController(variant.lib, variant.hash), Controller(variant.design)
    for bad in [(3, 0.0, 0.0), (-1, 0.0, 0.0), (1, 1.5, 0.0), (1, np.nan, 0.0), (1, 0.0, np.inf)]:
        with pytest.raises(ValueError, match="u_prev|mode|eps"):
            c.set_history(*bad)
        with pytest.raises(ValueError, match="u_prev|mode|eps"):
            py.set_history(*bad)


def test_closed_loop_c_and_python_agree(variant):
    r = V.check_closed_loop(variant.lib, variant.design, variant.hash, variant.reference)
    assert r["passed"], r
    assert r["max_state_gap_before_switch"] <= 1e-9


def test_c_closed_loop_balances(variant):
    cfg = variant.design.config
    traj = simulate(cfg, CController(variant.lib, variant.hash), initial_state(cfg), 10.0)
    m = metrics(traj, cfg)
    assert m["balanced"] and m["max_abs_final_angle_error"] < 1e-3
    assert m["max_abs_u"] <= cfg.mpc.u_max


def test_a_smaller_cap_falls_back_as_in_python(variant):
    """The cap a slower processor needs (README, PIL section): the capped states take
    the same fallback, with the same torque, in C and in the Python reference."""
    from pendubot.reference.supervisor import BALANCING
    cap = {"osqp": 50}.get(variant.backend, 20)
    c = CController(variant.lib, variant.hash)
    py = Controller(variant.design, max_iter=cap)
    c.set_max_iter(cap)
    capped = 0
    try:
        for x, up, ep in zip(*V.random_cases(variant.design, 150, seed=7)):
            for ctrl in (c, py):
                ctrl.reset()
                ctrl.set_history(BALANCING, up, ep)
            rc, rp = c.step(x), py.step(x)
            assert rc.status == rp.status and abs(rc.u - rp.u) <= 1e-9
            capped += int(rc.status == Status.QP_MAX_ITER)
    finally:
        c.set_max_iter(variant.design.config.solver.max_iter)
    assert capped >= 10


def test_nonfinite_far_and_capped_in_c(variant):
    c = CController(variant.lib, variant.hash)
    r = c.step([np.nan, 0, 0, 0])
    assert r.status == Status.NONFINITE_MEASUREMENT and np.isfinite(r.u) and "non-finite" in r.message
    # far outside the balancing region: the swing-up law, bounded
    c.reset()
    c.set_history(1, 0.0, 0.0)
    r = c.step([2.0, 30.0, -1.0, -40.0])
    assert r.mode == 0 and r.status == Status.OK and -1 <= r.u <= 1
    c.reset()
    c.set_max_iter(1)
    try:
        r = c.step([-np.pi / 2 + 0.2, 1.0, np.pi - 0.2, -0.5])
        assert r.status == Status.QP_MAX_ITER and -0.5 <= r.u <= 0.5 and "iteration cap" in r.message
    finally:
        c.set_max_iter(variant.design.config.solver.max_iter)
    with pytest.raises(ValueError, match="max_iter = 0"):
        c.set_max_iter(0)
    with pytest.raises(ValueError, match=r"measured state x has shape \(3,\)"):
        c.step([0.0, 0.0, 0.0])


def test_stale_library_is_refused(lib):
    with pytest.raises(StaleLibraryError, match="regenerate"):
        CController(lib, "0" * 64)


def test_controller_objects_reference_no_allocation_or_printing(variant):
    """Every object of libpdb.a (model, data, runtime, QP solver): exactly what a
    firmware or the target links."""
    archive = variant.lib.parent / "libpdb.a"
    members = subprocess.run(["ar", "t", str(archive)], capture_output=True, text=True, check=True).stdout.split()
    assert len(members) >= (7 if variant.backend == "daqp" else 10)
    assert any(m.startswith("pdb_qp_" + variant.backend) for m in members)
    p = subprocess.run(["nm", "-u", str(archive)], capture_output=True, text=True, check=True)
    undefined = {line.split()[-1] for line in p.stdout.splitlines() if line.strip() and ":" not in line}
    for sym in ("malloc", "calloc", "realloc", "free", "printf", "puts", "fprintf", "putchar"):
        assert sym not in undefined, sym


def test_selftest_and_replay_clean_under_asan_ubsan(variant, tmp_path):
    lib = build(variant.gen, tmp_path / "san", sanitize=True)
    p = subprocess.run([str(lib.parent / "pdb_selftest")], capture_output=True, text=True)
    assert p.returncode == 0 and "0 failed" in p.stdout, p.stderr[-3000:]
    assert "runtime error" not in p.stderr and "AddressSanitizer" not in p.stderr
    r = V.check_replay(lib.parent / "pdb_replay", variant.reference, name="ASan/UBSan")
    assert r["passed"] and r["tool_reports"] == 0, r
    # the random cases too: every row kind active, infeasible QPs, fallbacks
    xs, ups, eps = V.random_cases(variant.design, 200, seed=2)
    from pendubot.cside.bench import case_lines
    rows, err = V.replay_run(lib.parent / "pdb_replay", case_lines(xs, ups, eps))
    assert rows.shape[0] == 200 and not err.strip(), err[-3000:]


def test_selftest_and_replay_clean_under_valgrind(variant):
    vg = V.valgrind_wrapper()
    assert vg is not None, "valgrind is not installed (.ci/run installs it)"
    p = subprocess.run([*vg, str(variant.lib.parent / "pdb_selftest")], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr[-3000:]
    r = V.check_replay(variant.lib.parent / "pdb_replay", variant.reference, wrapper=vg, name="valgrind")
    assert r["passed"] and r["tool_reports"] == 0, r


@pytest.mark.parametrize("name", sorted(p.stem for p in (REPO / "configs").glob("*.toml")
                                        if p.stem != "paper"))
def test_every_shipped_configuration_builds_and_steps(name, tmp_path_factory):
    """Each configs/*.toml compiles under -Werror (its own #if branches: no plan, no
    recovery, the paper's law, another equilibrium or plant) and its C controller runs the
    first second of the swing-up as the Python reference does."""
    c = load_config(REPO / "configs" / f"{name}.toml")
    d, lib, h = built_library(c, tmp_path_factory, name)
    tc = simulate(c, CController(lib, h), initial_state(c), 1.0)
    tp = simulate(c, Controller(d), initial_state(c), 1.0)
    np.testing.assert_array_equal(tc.mode, tp.mode)
    assert np.max(np.abs(tc.u - tp.u)) <= 1e-9

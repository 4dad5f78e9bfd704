"""The generated C beside the Python reference: model functions, controller replay,
failure paths, and the no-allocation rule."""
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pendubot.build import build
from pendubot.cbinding import CController, CModel, StaleLibraryError
from pendubot.controller import Controller
from pendubot.mpc import Status
from pendubot.simulate import initial_state, metrics, simulate
from pendubot_codegen.model import build_model

REPO = Path(__file__).resolve().parents[1]
GEN = REPO / "generated"


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    return build(GEN, tmp_path_factory.mktemp("build"))


@pytest.fixture(scope="module")
def design_hash():
    return json.loads((GEN / "design.json").read_text())["hash"]


def test_c_selftest_passes(lib):
    p = subprocess.run([str(lib.parent / "pdb_selftest")], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert "0 failed" in p.stdout


def test_model_functions_match_casadi(lib, cfg, rng):
    c = CModel(lib)
    m = build_model(cfg.plant, substeps=cfg.simulation.substeps)
    worst_f = worst_step = 0.0
    for _ in range(1000):
        x = rng.uniform([-np.pi, -8, -np.pi, -15], [np.pi, 8, np.pi, 15])
        u = rng.uniform(-1, 1)
        f_py = np.asarray(m.f(x, u)).ravel()
        worst_f = max(worst_f, np.abs(c.f(x, u) - f_py).max() / max(1.0, np.abs(f_py).max()))
        s_py = m.step(x, u, cfg.mpc.T)
        worst_step = max(worst_step, np.abs(c.rk4(x, u, cfg.mpc.T) - s_py).max() / max(1.0, np.abs(s_py).max()))
    assert worst_f <= 1e-12 and worst_step <= 1e-12


def test_replay_matches_python(lib, cfg, design, design_hash):
    """The Python closed loop's measured states, fed to the C controller step by step."""
    py = Controller(design)
    traj = simulate(cfg, py, initial_state(cfg), 10.0)
    c = CController(lib, design_hash)
    c.reset()
    gaps = []
    for k in range(len(traj.u)):
        r = c.step(traj.x[k])
        assert r.mode == traj.mode[k], f"mode differs at step {k}"
        gaps.append(abs(r.u - traj.u[k]))
    assert max(gaps) <= 1e-6


def test_c_closed_loop_balances(lib, cfg, design_hash):
    traj = simulate(cfg, CController(lib, design_hash), initial_state(cfg), 10.0)
    m = metrics(traj, cfg)
    assert m["balanced"] and m["max_abs_final_angle_error"] < 1e-3
    assert m["max_abs_u"] <= cfg.mpc.u_max


def test_nonfinite_and_capped_in_c(lib, design_hash):
    c = CController(lib, design_hash)
    r = c.step([np.nan, 0, 0, 0])
    assert r.status == Status.NONFINITE_MEASUREMENT and np.isfinite(r.u) and "non-finite" in r.message
    c.reset()
    c.set_max_iter(2)
    try:
        r = c.step([-np.pi / 2 + 0.2, 1.0, np.pi - 0.2, -0.5])
        assert r.status == Status.QP_MAX_ITER and -1 <= r.u <= 1
    finally:
        c.set_max_iter(4000)
    with pytest.raises(ValueError, match="max_iter = 0"):
        c.set_max_iter(0)
    with pytest.raises(ValueError, match=r"measured state x has shape \(3,\)"):
        c.step([0.0, 0.0, 0.0])


def test_stale_library_is_refused(lib):
    with pytest.raises(StaleLibraryError, match="regenerate"):
        CController(lib, "0" * 64)


def test_controller_objects_reference_no_allocation_or_printing(lib):
    objs = [p for p in lib.parent.rglob("*.o") if "pdb_osqp" in str(p) or "pdb_model" in str(p)
            or "pdb_runtime" in str(p)]
    assert len(objs) > 10
    p = subprocess.run(["nm", "-u", *map(str, objs)], capture_output=True, text=True, check=True)
    undefined = {line.split()[-1] for line in p.stdout.splitlines() if line.strip() and ":" not in line}
    for sym in ("malloc", "calloc", "realloc", "free", "printf", "puts", "fprintf", "putchar"):
        assert sym not in undefined, sym


def test_selftest_clean_under_asan_ubsan(tmp_path):
    lib = build(GEN, tmp_path / "san", sanitize=True)
    p = subprocess.run([str(lib.parent / "pdb_selftest")], capture_output=True, text=True)
    assert p.returncode == 0 and "0 failed" in p.stdout, p.stderr[-3000:]
    assert "runtime error" not in p.stderr and "AddressSanitizer" not in p.stderr


def test_selftest_clean_under_valgrind(lib):
    p = subprocess.run(["valgrind", "--error-exitcode=3", "--leak-check=full", "-q",
                        str(lib.parent / "pdb_selftest")], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr[-3000:]

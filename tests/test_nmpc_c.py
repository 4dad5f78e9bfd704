"""The generated C NMPC (runtime_c/pdb_nmpc.c, pdb_riccati.c; docs/nmpc_c.md) against the
Python reference (python/pendubot/nmpc/), the independent implementation:

- generation is deterministic, the data header holds the OCP's constants;
- the C Riccati IPM equals the Python IPM on the same QP data (random feasible instances
  with active rows: z, v, multipliers, iterations, status);
- the C RTI step equals the Python RTI step along closed loops (mid -> top on the paper's
  plant, N = 50 as tests/test_nmpc.py; a forced reference and back), in u and in the states;
- failure paths: an infeasible QP, a non-finite measurement, calls out of order: the
  documented status and a bounded torque;
- everything compiled with -Wall -Wextra -Werror -pedantic, and a closed loop under
  -fsanitize=address,undefined.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pendubot_codegen.config import load_config
from pendubot_codegen.model import build_model

from pendubot.cside.nmpc_cbinding import CNmpc, build_for, sanitizer_env
from pendubot.nmpc import riccati_ipm
from pendubot.nmpc.closed_loop import run_closed_loop
from pendubot.nmpc.dynamics import stage_functions, terminal_weight
from pendubot.nmpc.problem import Reference, equilibrium_reference, forced_reference, ocp_from_config
from pendubot.nmpc.rti import Rti

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_nmpc import MID, PAPER, TOP, random_qp  # noqa: E402

TOL = 1e-9


@pytest.fixture(scope="module")
def cfg():
    return load_config(PAPER)


@pytest.fixture(scope="module")
def lib50(cfg, tmp_path_factory):
    """The paper's plant, the settings of tests/test_nmpc.py's closed loop (N = 50)."""
    ocp = ocp_from_config(cfg, N=50)
    lib, _ = build_for(ocp, equilibrium_reference("up-up"), tmp_path_factory.mktemp("n50"))
    return ocp, lib


def test_generation_is_deterministic(cfg, tmp_path):
    from pendubot_codegen.nmpc_export import export_nmpc
    ocp = ocp_from_config(cfg, N=20)
    ref = equilibrium_reference("up-up")
    export_nmpc(ocp, ref, tmp_path / "a")
    export_nmpc(ocp, ref, tmp_path / "b")
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == ["pdb_nmpc_data.c", "pdb_nmpc_data.h", "pdb_nmpc_model.c", "pdb_nmpc_model.h"]
    for n in names:
        assert (tmp_path / "a" / n).read_bytes() == (tmp_path / "b" / n).read_bytes()
    h = (tmp_path / "a" / "pdb_nmpc_data.h").read_text()
    c = (tmp_path / "a" / "pdb_nmpc_data.c").read_text()
    assert "#define PDB_NMPC_N 20 " in h and "#define PDB_NMPC_R 10.0 " in h
    assert "extern const double pdb_nmpc_P[16];" in h and "const double pdb_nmpc_P[16] = {" in c
    P = terminal_weight(ocp, stage_functions(ocp), ref)
    body = c.split("pdb_nmpc_P[16] = {")[1].split("}")[0]
    assert np.array_equal(np.array([float(v) for v in body.split(",")]), P.reshape(-1))
    assert "malloc" not in (tmp_path / "a" / "pdb_nmpc_model.c").read_text()


@pytest.mark.parametrize("substeps", [1, 3])
def test_generated_map_is_the_pythons(cfg, substeps):
    """pdb_nmpc_F_jac's expression (the RK4 stages' variational equations, the quotient rule
    with one reciprocal): F bit for bit nmpc.dynamics' F, J its AD Jacobian to rounding."""
    import casadi as ca
    from pendubot_codegen.nmpc_export import f_jac_function
    ocp = ocp_from_config(cfg, N=20, substeps=substeps)
    fn, fns = f_jac_function(ocp), stage_functions(ocp)
    assert sum(fn.instruction_id(i) == ca.OP_DIV for i in range(fn.n_instructions())) == 12 * substeps
    rng = np.random.default_rng(7)
    for _ in range(50):
        x, u = 2 * rng.standard_normal(4), rng.standard_normal()
        xn, J = fn(x, u)
        A, B = fns.F_jac(x, u)
        assert np.array_equal(np.array(xn), np.array(fns.F(x, u)))
        ref = np.hstack([np.array(A), np.array(B)])
        assert np.abs(np.array(J).T - ref).max() <= 1e-14 * max(1.0, np.abs(ref).max())


def test_generation_from_an_nmpc_configuration(tmp_path):
    """controller.kind = "nmpc" with an [nmpc] table: its N, dt and bounds in the data."""
    import tomllib
    from types import SimpleNamespace
    from pendubot_codegen.config import config_from_dict
    from pendubot_codegen.nmpc_export import export_from_design
    raw = tomllib.loads(PAPER.read_text())
    raw.update(controller={"kind": "nmpc"}, nmpc={"N": 20, "dt": 0.02, "u_max": 0.8})
    n_cfg = config_from_dict(raw)
    out = export_from_design(SimpleNamespace(config=n_cfg), tmp_path, ref=equilibrium_reference("up-up"))
    assert out["N"] == 20
    h = (tmp_path / "pdb_nmpc_data.h").read_text()
    assert "#define PDB_NMPC_N 20 " in h and "#define PDB_NMPC_DT 0.02 " in h
    assert "#define PDB_NMPC_U_MAX 0.8 " in h and "#define PDB_NMPC_U_MIN -1.0 " in h
    with pytest.raises(ValueError, match="controller.kind = 'lmpc'"):
        export_from_design(SimpleNamespace(config=load_config(PAPER)), tmp_path)


# --- the QP solver ------------------------------------------------------------------------

def _compare_qp(lib, qp, z0, tol=1e-12):
    py = riccati_ipm.solve(qp, z0, tol=tol)
    c = lib.qp_solve(qp, z0, tol=tol)
    assert c["status"] == py.status == 0
    assert c["iterations"] == py.iterations
    dz = np.abs(c["z"] - py.z).max()
    dv = np.abs(c["v"] - py.v).max()
    dlam = max(np.abs(a - b).max() / max(1.0, np.abs(b).max()) for a, b in zip(c["lam"], py.lam) if len(b))
    return dz, dv, dlam, py


@pytest.mark.parametrize("seed", range(6))
def test_c_qp_equals_python_ipm(lib50, seed):
    _, lib = lib50
    qp, z0 = random_qp(np.random.default_rng(seed))
    dz, dv, dlam, py = _compare_qp(lib, qp, z0)
    assert sum(int(np.sum(l > 1e-7)) for l in py.lam) >= 2      # rows active
    assert dz <= TOL and dv <= TOL and dlam <= TOL


@pytest.mark.parametrize("seed", range(3))
def test_c_qp_equals_python_ipm_longer(lib50, seed):
    _, lib = lib50
    qp, z0 = random_qp(np.random.default_rng(100 + seed), N=25)
    dz, dv, dlam, _ = _compare_qp(lib, qp, z0)
    assert dz <= TOL and dv <= TOL and dlam <= TOL


def structured_qp(rng, N=30):
    """random_qp's instance made of the NMPC's stage shape, so that the C takes its structured
    path (A = [A11 a; 0 1], B = [a; 1]; rows on u = z[4] + v, on v and a box on z[1]), rows
    tight by a strong linear cost."""
    qp, z0 = random_qp(rng, N=N)
    A, B, Gz, Gv, h = [], [], [], [], []
    for k in range(N):
        Ak = np.eye(5)
        Ak[:4, :] = np.eye(4, 5) + 0.1 * rng.standard_normal((4, 5))
        A.append(Ak)
        B.append(Ak[:, 4:5].copy())
    zs, vs = [z0], 0.3 * rng.standard_normal((N, 1))
    for k in range(N):
        zs.append(A[k] @ zs[k] + B[k] @ vs[k] + qp.b[k])
    for k in range(N + 1):
        Cz = [np.eye(5)[4:5], np.zeros((1, 5))] if k < N else []
        Cv = [np.ones((1, 1)), np.ones((1, 1))] if k < N else []
        if k >= 1:
            Cz.append(np.eye(5)[1:2])
            Cv.append(np.zeros((1, 1)))
        Czm = np.vstack(Cz + [-c for c in Cz])
        Cvm = np.vstack(Cv + [-c for c in Cv]) if k < N else np.zeros((len(Czm), 1))
        w = Czm @ zs[k] + (Cvm @ vs[k] if k < N else 0)
        Gz.append(Czm)
        Gv.append(Cvm)
        h.append(w + 0.3 * rng.random(len(w)))
    return type(qp)(Q=qp.Q, q=qp.q, R=qp.R, S=qp.S, r=qp.r, A=A, B=B, b=qp.b, Gz=Gz, Gv=Gv, h=h), z0


@pytest.mark.parametrize("seed", range(4))
def test_c_qp_structured_path_equals_python_ipm(seed):
    """The augmented-stage path (what the NMPC's QPs take) on random instances."""
    from pendubot.cside.nmpc_cbinding import CNmpcLib
    qp, z0 = structured_qp(np.random.default_rng(200 + seed))
    assert max(len(h) for h in qp.h) == 6
    lib = CNmpcLib(_box_lib(), 30, 6)
    dz, dv, dlam, py = _compare_qp(lib, qp, z0)
    assert sum(int(np.sum(l > 1e-7)) for l in py.lam) >= 2
    assert dz <= TOL and dv <= TOL and dlam <= TOL


_BOX_LIB = {}


def _box_lib():
    """A build with N = 30 and 6 rows a stage (a two-sided box on dq1), once per session."""
    if "lib" not in _BOX_LIB:
        import tempfile
        cfg = load_config(PAPER)
        ocp = ocp_from_config(cfg, N=30, x_min=np.array([-np.inf, -5.0, -np.inf, -np.inf]),
                              x_max=np.array([np.inf, 5.0, np.inf, np.inf]))
        d = Path(tempfile.mkdtemp(prefix="nmpc_box_"))
        _, _BOX_LIB["lib"] = build_for(ocp, equilibrium_reference("up-up"), d)
    return _BOX_LIB["lib"]


def test_c_qp_resolve_equals_solve():
    """pdb_ocp_qp_resolve (the NMPC's call: the rows' analysis of the last solve kept) on a QP
    whose A, B, b, q, r, h, Q_N changed: the same as a fresh pdb_ocp_qp_solve and the Python; a
    non-finite A refused (4); then a QP of another shape (generic A) analysed anew."""
    from pendubot.cside.nmpc_cbinding import CNmpcLib
    lib = CNmpcLib(_box_lib(), 30, 6)
    rng = np.random.default_rng(300)
    qp, z0 = structured_qp(rng)
    lib.qp_solve(qp, z0, tol=1e-12)
    qp2, z02 = structured_qp(rng)                 # the same rows' shape, new data
    qp2 = type(qp2)(Q=qp.Q[:-1] + [qp2.Q[-1]], q=qp2.q, R=qp.R, S=qp.S, r=qp2.r, A=qp2.A, B=qp2.B,
                    b=qp2.b, Gz=qp.Gz, Gv=qp.Gv, h=qp2.h)
    again = lib.qp_solve(qp2, z02, tol=1e-12, resolve=True)
    fresh = lib.qp_solve(qp2, z02, tol=1e-12)
    py = riccati_ipm.solve(qp2, z02, tol=1e-12)
    assert again["status"] == fresh["status"] == py.status == 0
    assert again["iterations"] == fresh["iterations"] == py.iterations
    assert np.array_equal(again["z"], fresh["z"]) and np.array_equal(again["v"], fresh["v"])
    assert np.abs(again["z"] - py.z).max() <= TOL
    qp2.A[4][1, 2] = np.nan
    assert lib.qp_solve(qp2, z02, resolve=True)["status"] == 4
    qp3, z03 = random_qp(np.random.default_rng(301), N=30, m=6)     # generic stages
    d = lib.qp_solve(qp3, z03, tol=1e-12, resolve=True)
    py3 = riccati_ipm.solve(qp3, z03, tol=1e-12)
    assert d["status"] == py3.status == 0 and d["iterations"] == py3.iterations
    assert np.abs(d["z"] - py3.z).max() <= TOL


def test_c_qp_refuses_bad_data(lib50):
    _, lib = lib50
    qp, z0 = random_qp(np.random.default_rng(1))
    qp.h[3][0] = np.nan
    assert lib.qp_solve(qp, z0)["status"] == 4                   # PDB_OCP_QP_BADARG


# --- the RTI along closed loops -----------------------------------------------------------

def c_closed_loop(lib, ocp, x0, reference, samples, P_of=None, substeps=20):
    """run_closed_loop's loop with the C RTI (the same plant, the same order of calls)."""
    plant = build_model(ocp.plant, substeps=substeps)
    c = CNmpc(lib)
    x, u = np.array(x0, float), 0.0
    ref = reference(0)
    if P_of is not None:
        assert c.set_terminal(P_of(ref)) == 0
    assert c.reset(x, u, ref) == 0
    xs, us, st, it, plans = [x], [], [], [], []
    for k in range(samples):
        r = reference(k)
        if r is not ref and P_of is not None:
            assert c.set_terminal(P_of(r)) == 0
        ref = r
        s = c.step(x, r)
        us.append(s.u)
        st.append(s.status)
        it.append(s.qp_iterations)
        plans.append(c.plan_u)
        u = s.u
        x = plant.step(x, u, ocp.dt)
        xs.append(x)
    return np.array(xs), np.array(us), np.array(st), np.array(it), np.array(plans)


def test_c_rti_equals_python_mid_to_top(lib50):
    ocp, lib = lib50
    ref = equilibrium_reference("up-up")
    run = run_closed_loop(ocp, MID, lambda k: ref, 500)
    xs, us, st, it, plans = c_closed_loop(lib, ocp, MID, lambda k: ref, 500)
    assert np.all(st == 0) and np.all(run.qp_status == 0)
    assert np.array_equal(it, run.qp_iterations)
    du, dx = np.abs(us - run.u).max(), np.abs(xs - run.x).max()
    dplan = np.abs(plans - run.plan_u).max()
    print(f"C vs Python along mid -> top (500 samples): max |du| {du:.2e}, max |dx| {dx:.2e}, "
          f"max |d plan_u| {dplan:.2e}")
    assert du <= TOL and dx <= TOL and dplan <= TOL
    assert np.abs(us).max() <= 1.0 + 1e-12
    err = np.abs((xs[-1] - TOP + np.pi) % (2 * np.pi) - np.pi).max()
    assert err <= 1e-2                                             # it got there


def test_c_rti_equals_python_forced_reference_and_back(cfg, lib50):
    """The reference moves between samples (test_nmpc's forced equilibrium), the terminal
    weight handed to the C by pdb_nmpc_set_terminal (the DARE is offline)."""
    ocp, lib = lib50
    _forced_reference_and_back(cfg, ocp, lib)


def _forced_reference_and_back(cfg, ocp, lib):
    """Both RTIs 150 samples on a forced reference, then 150 on the top: the same torques,
    states and iterations, and the forced one's torque reached."""
    forced = forced_reference(cfg.plant, np.pi / 2 - 0.4)
    top = Reference(TOP, 0.0)
    fns = stage_functions(ocp)
    reference = lambda k: forced if k < 150 else top                 # noqa: E731
    run = run_closed_loop(ocp, TOP, reference, 300)
    xs, us, st, it, _ = c_closed_loop(lib, ocp, TOP, reference, 300,
                                      P_of=lambda r: terminal_weight(ocp, fns, r))
    assert np.all(st == 0) and np.array_equal(it, run.qp_iterations)
    assert np.abs(us - run.u).max() <= TOL and np.abs(xs - run.x).max() <= TOL
    assert abs(us[149] - forced.u) <= 5e-2


def test_c_tangent_rti_equals_python_mid_to_top(cfg, tmp_path):
    """[nmpc] feedback = "tangent" generated (PDB_NMPC_FEEDBACK 1): the C's advanced step (the
    QP solved in the preparation at the predicted z_0, the measurement taken to first order)
    equals the Python's along mid -> top, torques, states, plans and iterations."""
    import dataclasses
    ocp = dataclasses.replace(ocp_from_config(cfg, N=50), feedback="tangent")
    ref = equilibrium_reference("up-up")
    lib, _ = build_for(ocp, ref, tmp_path)
    header = "".join(p.read_text() for p in tmp_path.rglob("pdb_nmpc_data.h"))
    assert "#define PDB_NMPC_FEEDBACK 1 " in header
    run = run_closed_loop(ocp, MID, lambda k: ref, 500)
    xs, us, st, it, plans = c_closed_loop(lib, ocp, MID, lambda k: ref, 500)
    assert np.all(st == 0) and np.all(run.qp_status == 0)
    assert np.array_equal(it, run.qp_iterations)
    du, dx, dplan = np.abs(us - run.u).max(), np.abs(xs - run.x).max(), np.abs(plans - run.plan_u).max()
    print(f"tangent, C vs Python along mid -> top: max |du| {du:.2e}, |dx| {dx:.2e}, |d plan| {dplan:.2e}")
    assert du <= TOL and dx <= TOL and dplan <= TOL


@pytest.mark.parametrize("feedback", ["qp", "tangent"])
def test_c_sqp_iterations_equal_python_mid_to_top(cfg, tmp_path, feedback):
    """[nmpc] sqp_iterations = 3 generated (PDB_NMPC_SQP_ITERATIONS): the C's preparation takes
    the Python's two extra Gauss-Newton steps at z_0 (pdb_nmpc_sqp_steps), and the closed
    loop from mid to the top has the Python's torques, states, plans and iterations."""
    import dataclasses
    ocp = dataclasses.replace(ocp_from_config(cfg, N=50), feedback=feedback, sqp_iterations=3)
    ref = equilibrium_reference("up-up")
    lib, _ = build_for(ocp, ref, tmp_path)
    header = "".join(p.read_text() for p in tmp_path.rglob("pdb_nmpc_data.h"))
    assert "#define PDB_NMPC_SQP_ITERATIONS 3 " in header
    c = CNmpc(lib)
    assert c.reset(MID, 0.0, ref) == 0 and c.sqp_steps == 3
    run = run_closed_loop(ocp, MID, lambda k: ref, 500)
    xs, us, st, it, plans = c_closed_loop(lib, ocp, MID, lambda k: ref, 500)
    assert np.all(st == 0) and np.all(run.qp_status == 0)
    assert np.array_equal(it, run.qp_iterations)
    du, dx, dplan = np.abs(us - run.u).max(), np.abs(xs - run.x).max(), np.abs(plans - run.plan_u).max()
    print(f"sqp_iterations 3, {feedback}, C vs Python along mid -> top: max |du| {du:.2e}, "
          f"|dx| {dx:.2e}, |d plan| {dplan:.2e}")
    assert du <= TOL and dx <= TOL and dplan <= TOL
    err = np.abs((xs[-1] - TOP + np.pi) % (2 * np.pi) - np.pi).max()
    assert err <= 1e-2


def test_c_sqp_iterations_with_a_moving_reference_as_the_python(cfg, tmp_path):
    """sqp_iterations = 3, tangent feedback, the reference moved between samples (a forced
    equilibrium, then the top): a new reference rebuilds the prepared QP on both sides, no
    extra steps on it, and the C keeps the Python's torques and iterations."""
    import dataclasses
    ocp = dataclasses.replace(ocp_from_config(cfg, N=50), feedback="tangent", sqp_iterations=3)
    lib, _ = build_for(ocp, equilibrium_reference("up-up"), tmp_path)
    _forced_reference_and_back(cfg, ocp, lib)


def test_c_tangent_set_at_run_time_with_a_moving_reference(cfg, lib50):
    """pdb_nmpc_set_feedback on a QP-feedback build; the reference moving between samples
    (its QP solved again at the feedback, the terminal weight by pdb_nmpc_set_terminal
    before): the Python's torques and iterations. Another kind is refused, nothing changed."""
    import dataclasses
    ocp, lib = lib50
    ocp_t = dataclasses.replace(ocp, feedback="tangent")
    forced = forced_reference(cfg.plant, np.pi / 2 - 0.4)
    top = Reference(TOP, 0.0)
    fns = stage_functions(ocp)
    reference = lambda k: forced if k < 150 else top                 # noqa: E731
    run = run_closed_loop(ocp_t, TOP, reference, 300)
    c = CNmpc(lib)
    assert c.set_feedback("sensitivity") == 5 and c.set_feedback("tangent") == 0
    plant = build_model(ocp.plant, substeps=20)
    x, ref, us, it = TOP.copy(), reference(0), [], []
    assert c.set_terminal(terminal_weight(ocp, fns, ref)) == 0 and c.reset(x, 0.0, ref) == 0
    for k in range(300):
        r = reference(k)
        if r is not ref:
            assert c.set_terminal(terminal_weight(ocp, fns, r)) == 0
        ref = r
        s = c.step(x, r)
        assert s.status == 0
        us.append(s.u)
        it.append(s.qp_iterations)
        x = plant.step(x, s.u, ocp.dt)
    assert np.array_equal(it, run.qp_iterations)
    assert np.abs(np.array(us) - run.u).max() <= TOL
    assert abs(us[149] - forced.u) <= 5e-2


def test_c_ipm_cold_start_at_the_gradients_scale_as_the_python(cfg, tmp_path):
    """[nmpc] qp_lam_scale = 1 generated (PDB_NMPC_QP_LAM_SCALE): cold samples from far states
    under large angle weights (gradients of 1e4 and more) take the Python's iterations and
    torques, and fewer iterations than from multipliers of 1."""
    import dataclasses
    from pendubot.cside.nmpc_record import stress_states
    base = ocp_from_config(cfg, N=30, Q=np.diag([300.0, 1.0, 300.0, 1.0]), R=1.0)
    ocp = dataclasses.replace(base, qp_lam_scale=1.0)
    ref = equilibrium_reference("up-up")
    lib, _ = build_for(ocp, ref, tmp_path)
    header = "".join(p.read_text() for p in tmp_path.rglob("pdb_nmpc_data.h"))
    assert "#define PDB_NMPC_QP_LAM_SCALE 1.0 " in header
    xs, ups = stress_states(ocp, 20, 3)
    c, py, py0 = CNmpc(lib), Rti(ocp, ref), Rti(base, ref)
    its, its0 = [], []
    for x, up in zip(xs, ups):
        assert c.reset(x, float(up), ref) == 0
        sc = c.step(x, ref)
        py.reset(x, float(up))
        sp = py.step(x, float(up))
        py0.reset(x, float(up))
        its0.append(py0.step(x, float(up)).qp_iterations)
        assert sc.qp_iterations == sp.qp_iterations and abs(sc.u - sp.u) <= TOL
        its.append(sp.qp_iterations)
    assert sum(its) < sum(its0), (its, its0)


# --- failure paths ------------------------------------------------------------------------

@pytest.mark.parametrize("feedback", ["qp", "tangent"])
def test_infeasible_qp_takes_the_previous_plan_as_the_python(cfg, tmp_path, feedback):
    """test_nmpc's infeasible case (a state the box cannot hold): status 3 on both sides,
    the same torque, within the rate and torque bounds. With the tangent feedback the QP was
    solved for the predicted state, feasible: its first-order step leaves the box, so the QP
    is solved for the measurement there and then, and the failure is this sample's."""
    ocp = ocp_from_config(cfg, N=30, x_min=-np.full(4, np.inf),
                          x_max=np.array([np.inf, 0.5, np.inf, np.inf]), feedback=feedback)
    ref = equilibrium_reference("up-up")
    lib, _ = build_for(ocp, ref, tmp_path)
    x = TOP + np.array([0.1, 0.0, -0.1, 0.0])
    bad_x = x + np.array([0.0, 2.0, 0.0, 0.0])
    rti = Rti(ocp, ref)
    rti.reset(x, 0.0)
    first = rti.step(x, 0.0)
    bad = rti.step(bad_x, first.u)
    again = rti.step(x, bad.u)
    c = CNmpc(lib)
    assert c.reset(x, 0.0, ref) == 0
    cf = c.step(x, ref)
    cb = c.step(bad_x, ref)
    ca_ = c.step(x, ref)
    assert (cf.status, cb.status, cb.qp_status) == (0, 3, 3) and bad.qp_status == 3
    assert abs(cf.u - first.u) <= TOL and abs(cb.u - bad.u) <= TOL
    assert abs(ca_.u - again.u) <= TOL and ca_.status == again.qp_status
    assert first.u + ocp.du_min - 1e-12 <= cb.u <= first.u + ocp.du_max + 1e-12
    assert ocp.u_min <= cb.u <= ocp.u_max


@pytest.mark.parametrize("feedback", ["qp", "tangent"])
def test_sqp_iterations_through_a_failed_qp_as_the_python(cfg, tmp_path, feedback):
    """sqp_iterations = 3 on the infeasible case above: each side takes the same number of
    Gauss-Newton steps a preparation (pdb_nmpc_sqp_steps against Rti.sqp_steps), the same
    torques and statuses; with the tangent feedback the preparation after the bad sample
    predicts a state the box cannot hold, so its first extra QP fails and ends the steps."""
    ocp = ocp_from_config(cfg, N=30, x_min=-np.full(4, np.inf), x_max=np.array([np.inf, 0.5, np.inf, np.inf]),
                          feedback=feedback, sqp_iterations=3)
    ref = equilibrium_reference("up-up")
    lib, _ = build_for(ocp, ref, tmp_path)
    x = TOP + np.array([0.1, 0.0, -0.1, 0.0])
    states = [x, x + np.array([0.0, 2.0, 0.0, 0.0]), x, x]
    rti, c = Rti(ocp, ref), CNmpc(lib)
    rti.reset(x, 0.0)
    assert c.reset(x, 0.0, ref) == 0
    assert rti.sqp_steps == c.sqp_steps == 3
    u, steps = 0.0, []
    for xs in states:
        sp, sc = rti.step(xs, u), c.step(xs, ref)
        assert abs(sp.u - sc.u) <= TOL and sp.qp_status == sc.qp_status
        assert rti.sqp_steps == c.sqp_steps
        steps.append(c.sqp_steps)
        u = sp.u
    if feedback == "tangent":
        assert steps[1] == 1 and steps[-1] == 3, steps


def test_tangent_feedback_is_the_qp_feedback_to_first_order_in_c(lib50):
    """The C's tangent torque for a measurement eps off the prepared state against the C's
    QP torque from the same guess: equal but for O(eps^2) (test_nmpc's, on the C), and moved."""
    ocp, lib = lib50
    ref = equilibrium_reference("up-up")
    x = TOP + np.array([0.05, 0.1, -0.08, 0.0])
    d = np.array([1.0, -2.0, 0.5, 3.0])
    cq, ct = CNmpc(lib), CNmpc(lib)
    assert ct.set_feedback("tangent") == 0
    assert ct.reset(x, 0.0, ref) == 0
    u0 = ct.feedback(x, ref).u
    for eps in (1e-2, 1e-3):
        assert cq.reset(x, 0.0, ref) == 0 and ct.reset(x, 0.0, ref) == 0
        sq, st = cq.feedback(x + eps * d, ref), ct.feedback(x + eps * d, ref)
        assert sq.status == 0 and st.status == 0
        assert abs(st.u - sq.u) <= 1e-3 * abs(sq.u - u0) + 1e-9, (eps, st.u, sq.u, u0)
        assert abs(sq.u - u0) >= 10 * eps * 1e-3


def test_tangent_weights_and_a_nonfinite_measurement_as_the_python(cfg, lib50):
    """The tangent feedback through the route's wrappers (PythonRti, CRti): new stage weights
    mid-run (the QP changed after its preparation: solved again at the feedback) and a
    non-finite measurement (no QP, the previous plan's torque, the guess kept): the same
    torques; the NaN sample's torque finite and within the bounds on both."""
    import dataclasses
    from pendubot.nmpc.route import CRti, PythonRti
    ocp, lib = lib50
    ocp = dataclasses.replace(ocp, feedback="tangent")
    ref = equilibrium_reference("up-up")
    py, c = PythonRti(ocp, ref), CRti(ocp, ref, lib=lib)
    assert c.c.set_feedback("tangent") == 0
    plant = build_model(ocp.plant, substeps=20)
    x = TOP + np.array([0.3, 0.0, -0.3, 0.0])
    py.reset(x, 0.0, ref)
    c.reset(x, 0.0, ref)
    soft = (np.diag([0.5, 0.5, 0.5, 0.05]), 20.0)
    for k in range(120):
        if k == 40:
            py.set_weights(*soft, ref)
            c.set_weights(*soft, ref)
        xm = x * np.nan if k == 80 else x
        up, uc = py.step(xm, ref), c.step(xm, ref)
        assert abs(up - uc) <= TOL, (k, up, uc)
        assert np.isfinite(uc) and ocp.u_min <= uc <= ocp.u_max
        if k == 80:
            assert c.status == 4 and py.status == -1
        x = plant.step(x, uc, ocp.dt)


def test_nonfinite_measurement_and_bad_calls(lib50):
    ocp, lib = lib50
    ref = equilibrium_reference("up-up")
    c = CNmpc(lib)
    s = c.feedback(TOP, ref)                                   # before any reset
    assert s.status == 5 and np.isnan(s.u)
    assert c.prepare() == 5
    assert c.reset(TOP, 2.0, ref) == 5                         # u_prev out of the bounds
    x = TOP + np.array([0.2, 0.0, -0.2, 0.0])
    assert c.reset(x, 0.0, ref) == 0
    u_prev = 0.0
    for _ in range(5):
        u_prev = c.step(x, ref).u
    plan = c.plan_u[0]
    for bad in (np.array([np.nan, 0, 0, 0]), np.array([0, np.inf, 0, 0])):
        s = c.step(x + bad, ref)
        assert s.status == 4 and s.qp_status == -1
        assert np.isfinite(s.u) and ocp.u_min <= s.u <= ocp.u_max
        assert s.u == pytest.approx(min(max(plan, u_prev + ocp.du_min), u_prev + ocp.du_max), abs=1e-15)
        u_prev, plan = s.u, c.plan_u[0]
    nan_ref = Reference(np.array([np.nan, 0, 0, 0]), 0.0)
    assert c.step(x, nan_ref).status == 4
    s = c.step(x, ref)                                          # and back to normal
    assert s.status == 0 and np.isfinite(s.u)


SANITIZED_LOOP = r"""
import json, sys
import numpy as np
from pendubot_codegen.model import build_model
from pendubot_codegen.config import load_config
from pendubot.cside.nmpc_cbinding import CNmpc, CNmpcLib
from pendubot.nmpc.problem import equilibrium_reference, ocp_from_config
ocp = ocp_from_config(load_config(sys.argv[2]), N=50, sqp_iterations=int(sys.argv[4]))
lib = CNmpcLib(sys.argv[1], 50, 4)
ref = equilibrium_reference("up-up")
plant = build_model(ocp.plant, substeps=20)
c = CNmpc(lib)
assert c.set_feedback(sys.argv[3]) == 0
x = np.array([-np.pi / 2, 0.0, np.pi, 0.0])
c.reset(x, 0.0, ref)
us, st = [], []
for k in range(200):
    s = c.step(x if k != 100 else x * np.nan, ref)
    us.append(s.u); st.append(s.status)
    x = plant.step(x, s.u, ocp.dt)
print(json.dumps({"u": us, "status": st}))
"""


@pytest.mark.parametrize("feedback,sqp", [("qp", 1), ("tangent", 1), ("qp", 2), ("tangent", 2)])
def test_closed_loop_under_sanitizers(cfg, lib50, tmp_path, feedback, sqp):
    """The closed loop (with a non-finite sample) on a -fsanitize=address,undefined build,
    in a python with the sanitizers' runtimes preloaded; the same torques as the plain build
    (the RTI with both feedbacks, and two QPs a sample: [nmpc] sqp_iterations)."""
    import dataclasses
    ocp, lib = lib50
    ref = equilibrium_reference("up-up")
    if sqp != 1:
        ocp = dataclasses.replace(ocp, sqp_iterations=sqp)
        lib, _ = build_for(ocp, ref, tmp_path / "plain")
    _, san = build_for(ocp, ref, tmp_path, sanitize=True, opt="-O1")
    script = tmp_path / "loop.py"
    script.write_text(SANITIZED_LOOP)
    out = subprocess.run([sys.executable, str(script), str(san), str(PAPER), feedback, str(sqp)],
                         env=sanitizer_env(), capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "runtime error" not in out.stderr and "AddressSanitizer" not in out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    # the plain build on the same loop
    plant = build_model(ocp.plant, substeps=20)
    c = CNmpc(lib)
    assert c.set_feedback(feedback) == 0
    x = MID.copy()
    c.reset(x, 0.0, ref)
    us = []
    for k in range(200):
        us.append(c.step(x if k != 100 else x * np.nan, ref).u)
        x = plant.step(x, us[-1], ocp.dt)
    assert got["status"][100] == 4 and all(s == 0 for i, s in enumerate(got["status"]) if i != 100)
    assert np.abs(np.array(got["u"]) - us).max() <= 1e-12

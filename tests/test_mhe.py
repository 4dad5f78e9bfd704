"""The moving-horizon estimator ([estimator] kind = "mhe", python/pendubot/reference/mhe.py)
against independent truths: the Kalman filter on a linear model, finite-difference
Jacobians of the window's residuals, IPOPT on the same window; its configuration keys;
the angle step closed on it through a kick."""
import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

from pendubot.reference.controller import Controller
from pendubot.reference.supervisor import BALANCING
from pendubot.reference.mhe import (MovingHorizon, arrival_update, evaluate, gn_step,
                                    huber_variances, model_step, window_cost)
from pendubot_codegen.config import ConfigError, config_from_dict
from pendubot_codegen.design import make_design
from pendubot_codegen.export import generate
from pendubot_codegen.model import estimator_step_function


def _linear_system(rng, n=5):
    A = np.eye(n) + 0.05 * rng.standard_normal((n, n))
    B = rng.standard_normal(n)

    def step(z, u):
        return A @ z + B * u, A
    return A, B, step


def _kf(x, P, y, A, B, u, q, R):
    """The Kalman filter, written out: (filtered x, P) and (predicted x, P)."""
    C = np.zeros((2, len(x)))
    C[0, 0] = C[1, 2] = 1.0
    if y is not None:
        S = C @ P @ C.T + np.diag(R)
        K = P @ C.T @ np.linalg.inv(S)
        x = x + K @ (np.asarray(y) - C @ x)
        P = (np.eye(len(x)) - K @ C) @ P
    xf = x.copy()
    return xf, A @ x + B * u, A @ P @ A.T + np.diag(q)


@pytest.mark.parametrize("M", [1, 3, 8])
def test_linear_mhe_with_its_arrival_cost_is_the_kalman_filter(M):
    rng = np.random.default_rng(M)
    n = 5
    A, B, step = _linear_system(rng, n)
    q = np.array([1e-4, 3e-3, 1e-4, 3e-3, 1e-3]) ** 2
    R = np.array([2e-3, 2e-3]) ** 2
    x0 = 0.1 * rng.standard_normal(n)
    P0 = np.diag([1e-2, 1.0, 1e-2, 1.0, 0.05 ** 2])
    mhe = MovingHorizon(step, q, R, M, iterations=1, huber=0.0)
    mhe.start(x0, P0)
    x_true = x0 + rng.multivariate_normal(np.zeros(n), P0)
    xk, Pk = x0.copy(), P0.copy()
    worst = 0.0
    for k in range(40):
        y = None if k in (7, 8, 20) else x_true[[0, 2]] + np.sqrt(R) * rng.standard_normal(2)
        u = float(np.sin(0.3 * k))
        z = mhe.measure(y)
        xf, xk, Pk = _kf(xk, Pk, y, A, B, u, q, R)
        worst = max(worst, float(np.max(np.abs(z - xf))))
        mhe.predict(u)
        x_true = A @ x_true + B * u + np.sqrt(q) * rng.standard_normal(n)
    assert worst <= 1e-10
    # the arrival cost is the filter's prior of the window's first node
    assert len(mhe.U) == M


def _residuals(X, U, Y, zbar, P, step, Qs, R):
    """The window's whitened residuals r(X) (cost = |r|^2), written out."""
    Lp = np.linalg.cholesky(np.linalg.inv(P))
    r = [Lp.T @ (X[0] - zbar)]
    for j in range(len(X)):
        if Y[j] is not None:
            r.append(np.array([X[j][0] - Y[j][0], X[j][2] - Y[j][1]]) / np.sqrt(R))
        if j < len(U):
            r.append((X[j + 1] - step(X[j], U[j])[0]) / np.sqrt(Qs[j]))
    return np.concatenate(r)


def _window(cfg, n, L, rng, noise=1e-3):
    """A window of L intervals of the model's free swing with torques, noisy nodes."""
    step = model_step(estimator_step_function(cfg.plant, cfg.mpc.T, 2), n)
    z = np.array([-1.2, 0.5, 2.8, -1.0, 0.02][:n])
    X, U, Y = [z.copy()], [], []
    for j in range(L):
        U.append(0.3 * math.sin(0.4 * j))
        X.append(step(X[-1], U[-1])[0])
    Y = [(x[0] + 1e-3 * rng.standard_normal(), x[2] + 1e-3 * rng.standard_normal()) for x in X]
    Y[3] = None
    X = [x + noise * rng.standard_normal(n) for x in X]
    zbar = X[0] + 1e-3 * rng.standard_normal(n)
    P = np.diag([1e-4, 1e-2, 1e-4, 1e-2, 1e-3][:n])
    Qs = [np.array([1e-6, 1e-4, 1e-6, 1e-4, 1e-6][:n]) for _ in U]
    R = np.array([1e-6, 1e-6])
    return step, X, U, Y, zbar, P, Qs, R


@pytest.mark.parametrize("n", [4, 5])
def test_gauss_newton_step_against_finite_difference_jacobians(cfg, n):
    rng = np.random.default_rng(3)
    step, X, U, Y, zbar, P, Qs, R = _window(cfg, n, 6, rng)
    a, A = evaluate(X, U, step)
    dz = gn_step(X, U, Y, zbar, P, a, A, Qs, R)
    # the dense Gauss-Newton step by central differences of the residuals
    x = np.concatenate(X)

    def res(v):
        return _residuals(list(v.reshape(len(X), n)), U, Y, zbar, P, step, Qs, R)
    h = 1e-7
    J = np.column_stack([(res(x + h * e) - res(x - h * e)) / (2 * h) for e in np.eye(len(x))])
    ref = np.linalg.lstsq(J, -res(x), rcond=None)[0].reshape(len(X), n)
    assert np.max(np.abs(dz - ref)) <= 1e-6 * max(1.0, np.abs(ref).max())
    # and the step lowers the cost
    c0 = window_cost(X, U, Y, zbar, P, step, Qs, R)
    c1 = window_cost([x + d for x, d in zip(X, dz)], U, Y, zbar, P, step, Qs, R)
    assert c1 < c0


def test_iterated_mhe_converges_to_ipopt_on_the_same_window(cfg):
    n = 5
    rng = np.random.default_rng(5)
    step, X, U, Y, zbar, P, Qs, R = _window(cfg, n, 10, rng, noise=5e-3)
    for _ in range(30):
        a, A = evaluate(X, U, step)
        X = [x + d for x, d in zip(X, gn_step(X, U, Y, zbar, P, a, A, Qs, R))]
    fn = estimator_step_function(cfg.plant, cfg.mpc.T, 2)
    Z = ca.SX.sym("Z", n, len(X))
    r = Z[:, 0] - zbar
    J = ca.mtimes([r.T, ca.DM(np.linalg.inv(P)), r])
    for j in range(len(X)):
        if Y[j] is not None:
            J += (Z[0, j] - Y[j][0]) ** 2 / R[0] + (Z[2, j] - Y[j][1]) ** 2 / R[1]
        if j < len(U):
            xn = fn(Z[:4, j], U[j] + Z[4, j])[0]
            w = Z[:, j + 1] - ca.vertcat(xn, Z[4, j])
            J += ca.sum1(w * w / ca.DM(Qs[j]))
    solver = ca.nlpsol("s", "ipopt", {"x": ca.vec(Z), "f": J},
                       {"ipopt.print_level": 0, "print_time": 0, "ipopt.tol": 1e-14})
    x0 = np.concatenate(X) + 1e-3 * rng.standard_normal(n * len(X))
    sol = np.array(solver(x0=x0)["x"]).reshape(len(X), n)   # column-major: node by node
    assert solver.stats()["success"]
    assert np.max(np.abs(np.array(X) - sol)) <= 1e-7


def test_huber_weights_inflate_only_large_rate_residuals():
    q = np.array([1e-12, 9e-6, 1e-12, 9e-6, 9e-6])
    w = np.array([1.0, 3e-3 * 2, 1.0, 3e-3 * 30, 1.0])
    h = huber_variances(q, w, 3.0)
    assert np.array_equal(h[[0, 1, 2, 4]], q[[0, 1, 2, 4]])    # below c, and not a rate: as they are
    assert h[3] == pytest.approx(9e-6 * 10)                      # 30 stds over c = 3: x10
    assert np.array_equal(huber_variances(q, w, 0.0), q)


def test_arrival_update_is_the_kalman_filters_step():
    rng = np.random.default_rng(2)
    A, B, step = _linear_system(rng)
    q, R = np.full(5, 1e-4), np.array([1e-4, 1e-4])
    zbar, P = rng.standard_normal(5), np.eye(5)
    z0 = rng.standard_normal(5)    # the linearization point: irrelevant for a linear model
    m, S = arrival_update(zbar, P, z0, 0.4, (0.3, -0.2), step, q, R)
    _, xp, Pp = _kf(zbar, P, (0.3, -0.2), A, B, 0.4, q, R)
    assert np.max(np.abs(m - xp)) <= 1e-12 and np.max(np.abs(S - Pp)) <= 1e-12


def _raw(kw):
    import tomllib

    from pendubot_codegen.config import default_config_path
    raw = tomllib.loads(default_config_path().read_text())
    raw["estimator"].update(kw)
    return raw


@pytest.mark.parametrize("kw, message", [
    ({"kind": "mhe", "mhe_window": 0}, "estimator.mhe_window = 0: must be an integer from 1 to 50"),
    ({"kind": "mhe", "mhe_window": 51}, "estimator.mhe_window = 51: must be an integer from 1 to 50"),
    ({"kind": "mhe", "mhe_window": 2.5}, "estimator.mhe_window = 2.5: must be an integer"),
    ({"kind": "mhe", "mhe_iterations": 0}, "estimator.mhe_iterations = 0: must be an integer from 1 to 20"),
    ({"kind": "mhe", "mhe_huber": 0.01}, "estimator.mhe_huber = 0.01: must be 0"),
    ({"kind": "mhe", "mhe_huber": -1.0}, "estimator.mhe_huber = -1.0: must be 0"),
    ({"kind": "ekf", "mhe_window": 10}, "estimator.mhe_window = 10: is for kind = \"mhe\" only"),
    ({"kind": "kf", "disturbance_noise": 0.0, "mhe_huber": 0.0}, "estimator.mhe_huber = 0.0: is for kind = \"mhe\" only"),
    ({"kind": "mhx"}, "estimator.kind = 'mhx': must be \"difference\", \"kf\", \"ekf\" or \"mhe\""),
])
def test_mhe_keys_are_validated_with_their_names(kw, message):
    with pytest.raises(ConfigError) as e:
        config_from_dict(_raw(kw))
    assert message in str(e.value)


def test_mhe_keys_leave_other_designs_hash_and_data_alone(cfg, tmp_path):
    from pendubot_codegen.contract import design_json
    c = config_from_dict(_raw({"kind": "mhe", "mhe_window": 12}))
    assert (c.estimator.kind, c.estimator.mhe_window, c.estimator.mhe_huber) == ("mhe", 12, 10.0)
    assert '"mhe_window"' not in design_json(make_design(cfg))
    d = make_design(c)
    assert '"mhe_window": 12' in design_json(d)
    generate(d, tmp_path / "g")
    h = (tmp_path / "g" / "pdb_data.h").read_text()
    assert "#define PDB_EST_KIND 3" in h and "#define PDB_EST_MHE_M 12" in h
    generate(make_design(cfg), tmp_path / "d")
    assert "MHE" not in (tmp_path / "d" / "pdb_data.h").read_text()


def _kick_run(cfg, kind, kick=(0.0, 0.0, 0.0, 2.0), seconds=3.0, **kw):
    """Balancing from the equilibrium on 8000-count angles, a kick at 0.3 s: the rate
    errors (dq1, dq2) of the angle step's estimate 0.1 s after it, and whether it held.
    The angles come without delay here, so the estimator is told none; the noises are the
    default's of before 2026-12-24 (quiet rates, where the MHE's Huber weights matter: with
    the default's rates of 1e-2 the EKF alone recovers from this kick, 0.0049 rad/s)."""
    pn = type(cfg.estimator.process_noise)((1e-6, 3e-3, 1e-6, 3e-3))
    e = dataclasses.replace(cfg.estimator, kind=kind,
                            **{"delay": 0, "process_noise": pn, "disturbance_noise": 3e-3, **kw})
    d = make_design(dataclasses.replace(cfg, estimator=e))
    c = Controller(d)
    c.set_history(BALANCING, 0.0, 0.0)
    x = np.array(d.x_ref[:4], float)
    res = 2 * math.pi / 8000
    fn = estimator_step_function(cfg.plant, cfg.mpc.T, 20)
    err, kk = None, int(0.3 / cfg.mpc.T)
    for k in range(int(seconds / cfg.mpc.T)):
        if k == kk:
            x = x + np.array(kick)
        q = res * np.floor(np.array([x[0], x[2]]) / res + 0.5)
        r = c.step_angles(q)
        if k == kk + 10:
            err = c.estimate()[[1, 3]] - x[[1, 3]]
        x = np.asarray(fn(x, r.u)[0]).ravel()
    return err, abs(x[2] - d.x_ref[2]) < 0.1 and abs(x[0] - d.x_ref[0]) < 0.5


def test_mhe_closes_the_loop_and_halves_the_ekfs_rate_error_after_a_kick(cfg):
    e_ekf, ok_ekf = _kick_run(cfg, "ekf")
    e_mhe, ok_mhe = _kick_run(cfg, "mhe", mhe_window=20)
    assert ok_ekf and ok_mhe
    assert np.max(np.abs(e_mhe)) <= 0.5 * np.max(np.abs(e_ekf))


# --- the generated C (runtime_c/pdb_mhe.c behind pdb_est_*) against the Python reference ---

RES = 2 * math.pi / 8000


def _loop_angles(ctrl, plant_step, T, x0, steps, delay=0, nan_at=(), kick_at=None, kick=None):
    """The controller on the plant from x0 on quantized angles (delayed, a NaN pair, a kick);
    (true states, estimates, torques, statuses, missing counts)."""
    x = np.array(x0, float)
    xs, est, us, st, rej, hist = [], [], [], [], [], []
    ctrl.reset()
    for k in range(steps):
        if k == kick_at:
            x = x + np.array(kick)
        hist.append(RES * np.floor(np.array([x[0], x[2]]) / RES))
        qk = hist[max(0, k - delay)].copy()
        if k in nan_at:
            qk[1] = math.nan
        r = ctrl.step_angles(qk)
        xs.append(x.copy())
        est.append(ctrl.estimate())
        us.append(r.u)
        st.append(int(r.status))
        rej.append(r.rejected)
        x = plant_step(x, r.u)
    return np.array(xs), np.array(est), np.array(us), np.array(st), np.array(rej)


@pytest.fixture(scope="module", params=[("mhe", 0, 3.0, 0.003), ("mhe", 1, 3.0, 0.003),
                                        ("mhe", 0, 0.0, 0.0)],
                ids=lambda p: f"delay{p[1]}-huber{p[2]:g}-n{5 if p[3] else 4}")
def c_mhe(request, cfg, tmp_path_factory):
    from pendubot.cside.build import build
    from pendubot.cside.cbinding import CController
    import json
    kind, delay, huber, dn = request.param
    e = dataclasses.replace(cfg.estimator, kind=kind, delay=delay, mhe_huber=huber,
                            disturbance_noise=dn, mhe_window=15)
    c = dataclasses.replace(cfg, estimator=e)
    d = make_design(c)
    gen = tmp_path_factory.mktemp(f"gen-mhe-{delay}-{huber}-{dn}")
    generate(d, gen)
    return c, d, gen, CController(build(gen), json.loads((gen / "design.json").read_text())["hash"])


def test_c_mhe_equals_the_python_reference_along_closed_loops(c_mhe):
    """Swing-up, catch, balancing, a 2.5 rad/s kick and a NaN gap on angles only, 9 s: the C
    angle step (the MHE in C) in its own closed loop and the Python reference fed the
    same angles: torques and estimates within 1e-9, statuses and missing counts equal."""
    c, d, _, cc = c_mhe
    fn = estimator_step_function(c.plant, c.mpc.T, 20)

    def plant(x, u):
        return np.asarray(fn(x, u)[0]).ravel()
    x0 = np.array([-math.pi / 2, 0, 0.05, 0.5])
    steps, kick_at, nan_at = 900, 600, (400, 401, 750)
    xs, est_c, u_c, st_c, rej_c = _loop_angles(cc, plant, c.mpc.T, x0, steps, c.estimator.delay,
                                               nan_at, kick_at, (0.0, 0.3, 0.0, 2.5))
    p = Controller(d)
    p.reset()
    hist, gap = [], 0.0
    for k in range(steps):
        hist.append(RES * np.floor(np.array([xs[k][0], xs[k][2]]) / RES))
        qk = hist[max(0, k - c.estimator.delay)].copy()
        if k in nan_at:
            qk[1] = math.nan
        r = p.step_angles(qk)
        assert int(r.status) == st_c[k] and r.rejected == rej_c[k], k
        e = p.estimate()
        gap = max(gap, abs(r.u - u_c[k]),
                  float(np.max(np.abs(e - est_c[k]))) if np.isfinite(est_c[k]).all() else 0.0)
    assert gap <= 1e-9
    assert list(rej_c[399:403]) == [0, 1, 2, 0]
    assert p.mode == BALANCING      # swung up, caught, held through the kick or caught again
    assert abs((xs[-1][2] - d.x_ref[2] + math.pi) % (2 * math.pi) - math.pi) < 0.1


def test_the_estimator_binding_runs_the_mhe(c_mhe):
    """cside/estimator_binding.CEstimator on an MHE library (the NMPC routes' estimator): its
    pdb_est_t is the other kinds' fields and the window (pdb_est_kind 3, a larger size); fed
    the angles and torques of the Python reference's closed loop, its estimates and
    torque-disturbance estimate are the reference MHE's (1e-9)."""
    from pendubot.cside.build import build
    from pendubot.cside.estimator_binding import CEstimator
    c, d, gen, _ = c_mhe
    if c.estimator.delay or c.estimator.mhe_huber == 0:
        pytest.skip("one variant is enough")
    est = CEstimator(build(gen))
    assert est.kind == 3
    fn = estimator_step_function(c.plant, c.mpc.T, 20)
    p = Controller(d)
    p.reset()
    est.reset()
    x = np.array([-math.pi / 2, 0, 0.05, 0.5])
    gap = gap_d = 0.0
    for k in range(500):
        q = RES * np.floor(np.array([x[0], x[2]]) / RES)
        u_prev = p.u_prev
        r = p.step_angles(q)
        x_c = est.measure(q, u_prev)
        est.after_step(r.u, u_prev, int(r.mode))
        gap = max(gap, float(np.max(np.abs(x_c - p.estimate()))))
        gap_d = max(gap_d, abs(est.d - float(p.estimator.d)))
        x = np.asarray(fn(x, r.u)[0]).ravel()
    assert gap <= 1e-9 and gap_d <= 1e-9
    assert p.mode == BALANCING


def test_c_mhe_clean_under_asan_ubsan_and_malloc_free(c_mhe, tmp_path):
    """The MHE build's angle step replayed by pdb_replay under ASan/UBSan against the Python
    reference (verify's angle-step check), and no allocation or printing in libpdb.a."""
    import subprocess

    from pendubot.cside import verify as V
    from pendubot.cside.build import build
    c, d, gen, _ = c_mhe
    if c.estimator.delay or c.estimator.mhe_huber == 0:
        pytest.skip("one variant is enough")
    lib = build(gen, tmp_path / "san", sanitize=True)
    run = V.reference_angle_run(d)
    r = V.check_replay_angles(lib.parent / "pdb_replay", run, name="ASan/UBSan")
    assert r["passed"] and r["tool_reports"] == 0, r
    nm = subprocess.run(["nm", "-u", str(lib.parent / "libpdb.a")], capture_output=True, text=True,
                        check=True).stdout.split()
    for sym in ("malloc", "calloc", "realloc", "free", "printf", "puts", "fprintf"):
        assert sym not in nm, sym

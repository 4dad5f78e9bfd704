"""The generated C beside the Python reference: every gap `pendubot verify` reports.

Each check is a pure-ish function returning a small dict (figures + pass/fail)
so the command and the tests use the same code and the same thresholds:

  model       C f, Jacobians, RK4 step and energies vs CasADi on seeded random states
  replay      the Python closed loop's measured states fed to the C step (pdb_replay),
              plain, under ASan/UBSan and under valgrind memcheck
  random      seeded states in and near the balancing region with random u(k-1) and
              integrator: C vs Python torque, and the C QP solution vs an independent
              active-set solve (qpOASES through CasADi)
  closed loop the whole scenario with the Python and with the C controller
"""
from __future__ import annotations

import contextlib
import io
import json
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pendubot_codegen.design import Design

from pendubot.reference import supervisor
from pendubot.cside.cbinding import CController, CModel
from pendubot.reference.controller import Controller
from pendubot.reference.mpc import Status
from pendubot.sim.simulate import initial_state, metrics, simulate

MODEL_REL_GAP = 1e-12     # C model functions vs CasADi, relative to max(1, |value|)
TORQUE_GAP = 1e-6         # |u_C - u_Py|, replay and random states
ACTIVE_TOL = 1e-9         # a row is active at the exact solution when this close to a bound


EXACT_GAP = 1e-9          # an exact backend's |f - f*|_inf


def qp_tolerance(design: Design) -> float:
    """What "within the solver tolerance" means for the QP solution |f - f*|_inf.

    DAQP is exact: 1e-9, and so is the structured backend (riccati: its polish). OSQP stops on residuals, each below eps_abs + eps_rel *
    (a norm of order 1 here), not on the distance to f*; that distance is the
    residual times the conditioning of the active rows. We allow ten times
    eps_abs + eps_rel."""
    s = design.config.solver
    if s.backend in ("daqp", "riccati"):
        return EXACT_GAP
    return 10.0 * (s.eps_abs + s.eps_rel)


@dataclass(frozen=True)
class Libraries:
    """A generated folder built for verification: plain, and (optionally) sanitized."""
    lib: Path
    replay: Path
    replay_san: Path | None
    design_hash: str


def replay_run(exe: Path, lines: list[str], extra_args=(), wrapper=()) -> tuple[np.ndarray, str]:
    """Run pdb_replay on the given input lines; return its rows and its stderr."""
    with tempfile.NamedTemporaryFile("w", suffix=".txt", delete=False) as fh:
        fh.write("\n".join(lines) + "\n")
        name = fh.name
    try:
        with open(name) as inp:
            p = subprocess.run([*wrapper, str(exe), *extra_args], stdin=inp,
                               capture_output=True, text=True)
    finally:
        Path(name).unlink()
    if p.returncode != 0:
        raise RuntimeError(f"{exe.name} exited with {p.returncode}:\n{p.stderr[-3000:]}")
    rows = [ln.split() for ln in p.stdout.splitlines() if ln and not ln.startswith("model ")]
    return np.array(rows, float).reshape(-1, 7), p.stderr


def state_lines(xs: np.ndarray) -> list[str]:
    return [" ".join(repr(float(v)) for v in x) for x in xs]


# --- model -----------------------------------------------------------------------

def check_model(lib: Path, design: Design, n: int = 1000, seed: int = 0) -> dict:
    """Largest relative gap of each generated model function over n seeded states."""
    from pendubot_codegen.model import build_model
    cfg = design.config
    c = CModel(lib)
    m = build_model(cfg.plant, substeps=cfg.simulation.substeps, energy_variant=cfg.swingup.energy)
    rng = np.random.default_rng(seed)

    def rel(a, b):
        a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
        return float(np.abs(a - b).max() / max(1.0, np.abs(b).max()))

    gaps = dict(f=0.0, jac=0.0, rk4=0.0, energy_total=0.0, energy_pendulum=0.0)
    for _ in range(n):
        x = rng.uniform([-np.pi, -8, -np.pi, -15], [np.pi, 8, np.pi, 15])
        u = rng.uniform(cfg.mpc.u_min, cfg.mpc.u_max)
        A_py, B_py = (np.asarray(v) for v in m.jac(x, u))
        A_c, B_c = c.jac(x, u)
        gaps["f"] = max(gaps["f"], rel(c.f(x, u), m.f(x, u)))
        gaps["jac"] = max(gaps["jac"], rel(np.concatenate([A_c.ravel(), B_c]),
                                           np.concatenate([A_py.ravel(), B_py.ravel()])))
        gaps["rk4"] = max(gaps["rk4"], rel(c.rk4(x, u, cfg.mpc.T), m.step(x, u, cfg.mpc.T)))
        gaps["energy_total"] = max(gaps["energy_total"], rel(c.energy_total(x), m.energy_total(x)))
        gaps["energy_pendulum"] = max(gaps["energy_pendulum"],
                                      rel(c.energy_pendulum(x), m.energy_pendulum(x)))
    return dict(states=n, seed=seed, max_rel_gap=gaps, threshold=MODEL_REL_GAP,
                passed=all(g <= MODEL_REL_GAP for g in gaps.values()))


# --- replay ----------------------------------------------------------------------

def reference_run(design: Design):
    """The Python closed loop of the configured scenario (the replay's input)."""
    cfg = design.config
    return simulate(cfg, Controller(design), initial_state(cfg), cfg.simulation.duration)


def check_replay(exe: Path, traj, wrapper=(), name="plain") -> dict:
    """Feed the recorded measured states to pdb_replay; compare torques and modes."""
    K = len(traj.u)
    rows, err = replay_run(exe, state_lines(traj.x[:K]), wrapper=wrapper)
    if rows.shape[0] != K:
        raise RuntimeError(f"{exe.name} returned {rows.shape[0]} steps for {K} states")
    gap = float(np.abs(rows[:, 0] - traj.u).max())
    modes_differ = int(np.count_nonzero(rows[:, 1] != traj.mode))
    reports = [ln for ln in err.splitlines() if ln.strip()]
    return dict(run=name, steps=K, max_torque_gap=gap, mode_mismatches=modes_differ,
                tool_reports=len(reports), first_report=reports[0] if reports else "",
                threshold=TORQUE_GAP,
                passed=gap <= TORQUE_GAP and modes_differ == 0 and not reports)


ESTIMATOR_GAP = 1e-9      # |u_C - u_Py| of the angle step (estimator, then controller)
ENCODER_COUNTS = 8000     # the angle replay's quantization (the paper rig's pendulum encoder)


def reference_angle_run(design: Design):
    """The Python closed loop of the configured scenario on angles only: the plant's
    angles quantized to ENCODER_COUNTS per revolution, through the reference angle
    step (its estimator). Returns (angles K x 2, torques, modes)."""
    from pendubot_codegen.model import build_model
    cfg = design.config
    m = build_model(cfg.plant, substeps=cfg.simulation.substeps)
    res = 2 * np.pi / ENCODER_COUNTS
    ctrl = Controller(design)
    ctrl.reset()
    x = initial_state(cfg)
    K = int(round(cfg.simulation.duration / cfg.mpc.T))
    qs, us, modes = np.zeros((K, 2)), np.zeros(K), np.zeros(K, int)
    for k in range(K):
        qs[k] = res * np.floor(np.array([x[0], x[2]]) / res)
        r = ctrl.step_angles(qs[k])
        us[k], modes[k] = r.u, r.mode
        x = m.step(x, r.u, cfg.mpc.T)
    return qs, us, modes


def check_replay_angles(exe: Path, run, wrapper=(), name="plain") -> dict:
    """The angle run's angles to pdb_replay's angle step; torques and modes compared."""
    qs, us, modes = run
    lines = [f"angles {float(a)!r} {float(b)!r}" for a, b in qs]
    rows, err = replay_run(exe, lines, wrapper=wrapper)
    if rows.shape[0] != len(us):
        raise RuntimeError(f"{exe.name} returned {rows.shape[0]} steps for {len(us)} angle pairs")
    gap = float(np.abs(rows[:, 0] - us).max())
    modes_differ = int(np.count_nonzero(rows[:, 1] != modes))
    reports = [ln for ln in err.splitlines() if ln.strip()]
    return dict(run=name, steps=len(us), max_torque_gap=gap, mode_mismatches=modes_differ,
                tool_reports=len(reports), first_report=reports[0] if reports else "",
                threshold=ESTIMATOR_GAP, counts=ENCODER_COUNTS,
                passed=gap <= ESTIMATOR_GAP and modes_differ == 0 and not reports)


def valgrind_wrapper() -> tuple[str, ...] | None:
    exe = shutil.which("valgrind")
    if exe is None:
        return None
    return (exe, "--error-exitcode=3", "--leak-check=full", "--errors-for-leak-kinds=all", "-q")


# --- random states ---------------------------------------------------------------

def random_cases(design: Design, n: int = 1000, seed: int = 0):
    """n seeded cases (measured state, u(k-1), integrator) inside the balancing exit
    region, in three bands: near the equilibrium, farther, and up to the region's edge.
    The far bands make the amplitude, rate and terminal rows active."""
    sw = design.config.switching
    m = design.config.mpc
    rng = np.random.default_rng(seed)
    scales = [np.array([0.03, 0.2, 0.03, 0.3]), np.array([0.1, 0.8, 0.08, 1.2]),
              np.array([0.4, 3.0, 0.3, 5.0])]
    xs, ups, eps = [], [], []
    while len(xs) < n:
        band = len(xs) % 3
        e = rng.normal(0.0, scales[band])
        x = design.x_ref + e
        if not supervisor.in_exit_region(x, sw, design.x_ref):
            continue
        xs.append(x)
        ups.append(rng.uniform(m.u_min, m.u_max))
        eps.append(rng.normal(0.0, 0.02 * (band + 1)))
    return np.array(xs), np.array(ups), np.array(eps)


@contextlib.contextmanager
def _quiet_stdout():
    """Swallow what CasADi prints (it writes its plugins' output to sys.stdout)."""
    with contextlib.redirect_stdout(io.StringIO()):
        yield


class ExactQp:
    """argmin s f'f s.t. lo <= A f <= hi by qpOASES (an active-set method, unlike
    OSQP's ADMM), through CasADi: the independent high-accuracy solve."""

    def __init__(self, design: Design):
        import casadi as ca
        self.ca = ca
        self.H = ca.DM(2.0 * design.s * np.eye(design.N))
        self.A = ca.DM(design.Aqp)
        self.g = np.zeros(design.N)
        with _quiet_stdout():   # qpOASES prints its licence banner once per process
            self.solver = ca.conic("exact", "qpoases", {"h": self.H.sparsity(), "a": self.A.sparsity()},
                                   {"printLevel": "none", "sparse": False, "error_on_fail": False})
            self.solve(design.lo, design.hi)

    def solve(self, lo, hi) -> np.ndarray | None:
        # qpOASES reports some infeasible QPs through CasADi's output (sys.stdout)
        # despite printLevel "none": bench and verify print tables there
        with _quiet_stdout():
            r = self.solver(h=self.H, a=self.A, g=self.g, lba=lo, uba=hi)
        if not self.solver.stats()["success"]:
            return None
        return np.asarray(r["x"], float).ravel()


def check_random(lib: Path, design: Design, design_hash: str, n: int = 1000, seed: int = 0) -> dict:
    """C vs Python torque on n random cases; the C QP solution vs the exact one."""
    xs, ups, eps = random_cases(design, n, seed)
    c = CController(lib, design_hash)
    py = Controller(design)
    exact = ExactQp(design)
    kinds = design.row_kinds
    tol = qp_tolerance(design)
    u_gap = f_gap = 0.0
    status_mismatch = 0
    outcome = {"shortcut": 0, "solved": 0}
    active = {k: 0 for k in kinds}
    no_exact = 0
    out_of_bounds = 0
    m = design.config.mpc
    for x, up, ep in zip(xs, ups, eps):
        for ctrl in (c, py):
            ctrl.reset()
            ctrl.set_history(supervisor.BALANCING, up, ep)
        lo, hi = design.qp_bounds(py.mpc_state(x), up)
        rc, rp = c.step(x), py.step(x)
        f_c = c.perturbations()
        u_gap = max(u_gap, abs(rc.u - rp.u))
        out_of_bounds += int(not (np.isfinite(rc.u) and m.u_min <= rc.u <= m.u_max
                                  and up + m.du_min - 1e-12 <= rc.u <= up + m.du_max + 1e-12))
        status_mismatch += int(rc.status != rp.status or rc.mode != rp.mode)
        if rc.status != Status.OK:
            key = Status(rc.status).name.lower()
            outcome[key] = outcome.get(key, 0) + 1
            continue
        outcome["shortcut" if rc.shortcut else "solved"] += 1
        f_star = np.zeros(design.N) if rc.shortcut else exact.solve(lo, hi)
        if f_star is None:
            no_exact += 1
            continue
        f_gap = max(f_gap, float(np.abs(f_c - f_star).max()))
        r = design.Aqp @ f_star
        on = (r - lo <= ACTIVE_TOL * (1 + np.abs(lo))) | (hi - r <= ACTIVE_TOL * (1 + np.abs(hi)))
        for k, sl in kinds.items():
            active[k] += int(on[sl].any())
    passed = (u_gap <= TORQUE_GAP and f_gap <= tol and status_mismatch == 0 and no_exact == 0
              and out_of_bounds == 0 and all(v > 0 for v in active.values()))
    return dict(states=n, seed=seed, max_torque_gap=u_gap, torque_threshold=TORQUE_GAP,
                max_solution_gap_vs_exact=f_gap, solution_threshold=tol,
                status_mismatches=status_mismatch, outcomes=outcome,
                torques_out_of_bounds=out_of_bounds,
                states_with_active_rows=active, exact_solve_failures=no_exact, passed=passed)


# --- balancing transients ----------------------------------------------------------

def check_transients(lib: Path, design: Design, design_hash: str, n: int = 20, seed: int = 0,
                     duration: float = 2.0) -> dict:
    """Consecutive QPs, where the warm start matters: the C controller balances from
    n seeded perturbed states on the Python plant; its measured states are then fed to
    the Python reference with the same history, and the torques compared."""
    cfg = design.config
    rng = np.random.default_rng(seed)
    c, py = CController(lib, design_hash), Controller(design)

    class FromBalancing:
        """The C controller, started in balancing with u(k-1) = 0 at each reset."""
        def reset(self):
            c.reset()
            c.set_history(supervisor.BALANCING, 0.0, 0.0)

        def step(self, x):
            return c.step(x)

    gap, qp_steps, runs_to_end = 0.0, 0, 0
    for _ in range(n):
        # far enough out that the constraints bind for runs of consecutive steps (with
        # the default weights the LQ law is inside the bounds from smaller states)
        x0 = design.x_ref + rng.normal(0.0, [0.2, 1.5, 0.12, 2.5])
        tr = simulate(cfg, FromBalancing(), x0, duration)
        py.reset()
        py.set_history(supervisor.BALANCING, 0.0, 0.0)
        for k in range(len(tr.u)):
            gap = max(gap, abs(py.step(tr.x[k]).u - tr.u[k]))
        qp_steps += int(np.count_nonzero(tr.iterations > 0))
        runs_to_end += int(np.all(tr.mode == supervisor.BALANCING))
    return dict(runs=n, seed=seed, qp_steps=qp_steps, runs_balancing_throughout=runs_to_end,
                max_torque_gap=gap, threshold=TORQUE_GAP, passed=gap <= TORQUE_GAP and qp_steps > 0)


def check_catch(lib: Path, design: Design, design_hash: str, n: int = 400, seed: int = 0) -> dict:
    """The hand-over decision (enter box, LQ-cost test, predictive catch check) in C
    and in Python: n states drawn inside the enter box, each stepped once from the
    swing-up with a random last torque; modes must be identical and torques equal."""
    cfg = design.config
    sw, m = cfg.switching, cfg.mpc
    rng = np.random.default_rng(seed)
    c, py = CController(lib, design_hash), Controller(design)
    gap, mismatches, caught = 0.0, 0, 0
    for _ in range(n):
        phi = rng.uniform(-1, 1) * sw.enter_q1
        defl = rng.uniform(-1, 1) * sw.enter_pendulum
        w = rng.uniform(-1, 1) * sw.enter_dpendulum
        dq1 = rng.uniform(-4, 4)
        q1 = design.x_ref[0] + phi
        # the pendulum deflected from its absolute angle at the equilibrium
        x = np.array([q1, dq1, design.x_ref[0] + design.x_ref[2] + defl - q1, w - dq1])
        up = float(rng.uniform(m.u_min, m.u_max))
        for ctl in (c, py):
            ctl.reset()
            ctl.set_history(supervisor.SWINGUP, up, 0.0)
        rc, rp = c.step(x), py.step(x)
        mismatches += int(rc.mode != rp.mode)
        caught += int(rp.mode == supervisor.BALANCING)
        gap = max(gap, abs(rc.u - rp.u))
    both = caught > 0 and (caught < n or sw.catch_steps == 0)
    return dict(states=n, caught=caught, refused=n - caught, mode_mismatches=mismatches,
                max_torque_gap=gap, threshold=TORQUE_GAP, catch_steps=sw.catch_steps,
                passed=mismatches == 0 and gap <= TORQUE_GAP and both)


# --- closed loop -----------------------------------------------------------------

def check_closed_loop(lib: Path, design: Design, design_hash: str, traj_py=None) -> dict:
    """The scenario with each controller on the Python plant."""
    cfg = design.config
    traj_py = traj_py if traj_py is not None else reference_run(design)
    traj_c = simulate(cfg, CController(lib, design_hash), initial_state(cfg), cfg.simulation.duration)
    m_py, m_c = metrics(traj_py, cfg), metrics(traj_c, cfg)

    def first_switch(tr):
        on = np.flatnonzero(tr.mode == supervisor.BALANCING)
        return int(on[0]) if on.size else len(tr.u)

    k = min(first_switch(traj_py), first_switch(traj_c))
    # both start from the same state and run the same law until the first switch
    gap = float(np.abs(traj_c.x[: k + 1] - traj_py.x[: k + 1]).max())
    return dict(switch_time_python_s=m_py["switch_time_s"], switch_time_c_s=m_c["switch_time_s"],
                balanced_python=m_py["balanced"], balanced_c=m_c["balanced"],
                max_state_gap_before_switch=gap,
                final_error_c=m_c["final_error"], max_abs_u_c=m_c["max_abs_u"],
                passed=bool(m_c["balanced"] and m_py["balanced"]
                            and m_c["switch_time_s"] == m_py["switch_time_s"]))



# --- the campaign's simulated rig -------------------------------------------------

#: A rig with every imperfection at once, for verify: spreads, viscous and Coulomb
#: friction, offset, deadband, both delays, noisy encoders whose angles go to the
#: controller's angle step (its configured estimator), sensor zero errors.
VERIFY_RIG = {"campaign": {"seed": 2024, "duration": 4.0},
              "success": {"hold": 1.0},
              "truth": {"spread": 0.1, "spreads": {"b1": 0.1},
                        "friction": {"viscous2": [0, 2e-3], "coulomb1": [0, 0.03],
                                     "coulomb2": [0, 1e-3]},
                        "actuator": {"offset": [-0.02, 0.02], "deadband": 0.002, "delay": 1}},
              "measurement": {"kind": "encoder", "counts": [8000, 4096],
                              "noise": [1e-4, 0, 2e-4, 0], "delay": 1,
                              "angle_offset1": [-2e-3, 2e-3], "angle_offset2": [-1e-3, 1e-3]}}
#: The same rig with every glitch of the encoder angles, often (the angle step's gate:
#: jumps, non-finite samples, dropouts up to 50 ms, frozen spans). Not longer dropouts:
#: after one beyond gate_max_missing in the fast swing-up, the EKF's covariance is so
#: large that its next updates amplify C's and numpy's different rounding (1e-16) to
#: 1e-11 in the rates, which the chaotic swing-up grows past 1e-9 within 2 s (the safe
#: path's C = Python is in tests/test_gate.py, while balancing).
VERIFY_GLITCH_RIG = {**VERIFY_RIG, "campaign": {"seed": 2025, "duration": 4.0},
                     "measurement": {**VERIFY_RIG["measurement"], "glitch_rate": 2.0,
                                     "nonfinite_rate": 2.0, "dropout_rate": 1.0,
                                     "dropout_length": 0.05, "freeze_rate": 1.0}}
PLANT_STEP_GAP = 1e-12    # pdb_truth_rk4 in C vs the CasADi function, relative


def check_rig(exe: Path, design: Design, n: int = 5, san_exe: Path | None = None) -> dict:
    """pdb_campaign against the Python reference on n runs of VERIFY_RIG and n of
    VERIFY_GLITCH_RIG: the
    trajectories (true state, measurement, torque) over the first 2 s, every traced
    plant step against CasADi's RK4, and the run figures where the runs agree to
    the end; with san_exe, the sanitized build must print the same result lines."""
    from pendubot_codegen.model import truth_functions

    from pendubot.sim.replay import TRAJECTORY_GAP, compare, reference_run, trace_run
    from pendubot.sim.rig import draw_run
    from pendubot.sim.campaign import run_chunk
    from pendubot.sim.scenario import scenario_from_dict
    cfg = design.config
    sc = scenario_from_dict(VERIFY_RIG, name="verify-rig")
    _, rk4 = truth_functions(cfg.simulation.substeps)
    T = cfg.mpc.T
    worst = dict(state=0.0, measurement=0.0, torque=0.0, plant=0.0)
    same_class = agreeing = 0
    scg = scenario_from_dict(VERIFY_GLITCH_RIG, name="verify-glitch-rig")
    specs = [draw_run(sc, cfg, i) for i in range(n)] + [draw_run(scg, cfg, i) for i in range(n)]
    glitches = 0
    for spec in specs:
        row, ctr = trace_run(exe, spec)
        pym, pytr = reference_run(spec, design)
        g = compare(ctr, pytr, T)
        worst["state"] = max(worst["state"], g["state_gap"])
        worst["measurement"] = max(worst["measurement"], g["measurement_gap"])
        worst["torque"] = max(worst["torque"], g["torque_gap"])
        for k in range(len(ctr.u) - 1):
            if k + 1 == spec.kick_k:   # the trace shows x after the kick was added
                continue
            want = np.asarray(rk4(ctr.x[k], ctr.u_applied[k], np.array(spec.p), T)).ravel()
            worst["plant"] = max(worst["plant"], float(np.abs(ctr.x[k + 1] - want).max()
                                                       / max(1.0, np.abs(want).max())))
        if g["parted_at_s"] is None:
            agreeing += 1
            same_class += (row["class"] == pym["class"]
                           and (row["glitches"], row["glitch_falls"]) == (pym["glitches"],
                                                                          pym["glitch_falls"]))
        glitches += row["glitches"]
    san = None
    if san_exe is not None and san_exe.is_file():
        a = run_chunk(exe, specs, 600)
        b = run_chunk(san_exe, specs, 600)
        san = json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)   # NaN-safe
    passed = (max(worst["state"], worst["measurement"], worst["torque"]) <= TRAJECTORY_GAP
              and worst["plant"] <= PLANT_STEP_GAP and same_class == agreeing and san is not False)
    return dict(runs=len(specs), glitches=glitches, seconds=2.0, max_gap=worst, threshold=TRAJECTORY_GAP,
                plant_threshold=PLANT_STEP_GAP, agreeing_runs=agreeing, same_class=same_class,
                sanitized_same=san, passed=passed)

"""`pendubot verify` for controller.kind = "nmpc": the generated NMPC (the folder's pdb_nmpc_*
files with runtime_c/pdb_nmpc.c) beside the Python RTI (python/pendubot/nmpc/rti.py) along a
closed-loop route on the nominal plant, plain and under ASan/UBSan; the RTI beside the
converged NLP (IPOPT, nmpc/nlp.py) at samples of that route (the gap reported, not asserted:
a real-time iteration is one Gauss-Newton step a sample, not the NLP's solution); and the
documented failure paths of the C (a non-finite measurement, calls out of order)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from pendubot.nmpc.route import CRti, PythonRti, RouteSpec, run_route

#: N m: the C against the Python RTI along closed loops (issue 20)
TORQUE_GAP = 1e-9
#: N m: a sanitized build against the plain one (the same code at -O1: rounding only)
SANITIZED_GAP = 1e-12


class SnapshotRti(PythonRti):
    """The Python RTI, remembering at every `every`-th sample what the NLP comparison needs:
    the weights in use, the reference, the state, the torque before, the guess the QP was
    built on, and the RTI's torque."""

    def __init__(self, ocp, ref, every: int):
        super().__init__(ocp, ref)
        self.every, self.k, self.snaps = every, 0, []

    def step(self, x, ref) -> float:
        take = self.k % self.every == 0
        if take:   # the guess this sample's QP is built on (the last plan, shifted): the NLP's start
            before = dict(ocp=self.rti.ocp, ref=ref, x=np.array(x, float), u_prev=self.u,
                          guess=(self.rti.plan_x, self.rti.plan_u) if self.rti.Zb is not None else None)
        u = super().step(x, ref)
        if take:
            before.update(u_rti=u, k=self.k)
            self.snaps.append(before)
        self.k += 1
        return u


def route_gap(cfg, generated: Path, build_dir: Path, legs, dwell: float, nlp_samples: int = 20):
    """C and Python along the route; the Python run's snapshots for the NLP check."""
    from pendubot.cside.nmpc_cbinding import load_generated
    from pendubot.nmpc.problem import ocp_from_config
    ocp = ocp_from_config(cfg)
    hold = cfg.nmpc.hold_weights
    spec = RouteSpec(tuple(legs), dwell=dwell)
    lib = load_generated(ocp, generated, build_dir)
    c = run_route(ocp, spec, hold=hold, rti=CRti(ocp, None, lib=lib))
    n_est = max(1, len(c.u) // max(1, nlp_samples))
    from pendubot.nmpc.problem import equilibrium_reference
    # (its reference until the route's first reset sets the first leg's)
    py_rti = SnapshotRti(ocp, equilibrium_reference(legs[1]), every=n_est)
    py = run_route(ocp, spec, hold=hold, rti=py_rti)
    n = min(len(c.u), len(py.u))
    return dict(samples=len(c.u), python_samples=len(py.u), complete_c=c.complete,
                complete_python=py.complete, max_torque_gap=float(np.abs(c.u[:n] - py.u[:n]).max()),
                max_state_gap=float(np.abs(c.x[:n] - py.x[:n]).max()), threshold=TORQUE_GAP,
                passed=bool(c.complete and py.complete and len(c.u) == len(py.u)
                            and np.abs(c.u[:n] - py.u[:n]).max() <= TORQUE_GAP),
                u_c=c.u), py_rti.snaps, ocp


#: the route campaign run the route supervisor's check flies (issue 18's up-up on the rig)
SUPERVISOR_SCENARIO = Path("configs") / "campaigns" / "route_rig_top.toml"


def supervisor_gap(cfg, generated: Path, est_lib: Path, nmpc_lib, index: int = 0) -> dict:
    """The route supervisor's C (libpdb_route.so, runtime_c/pdb_route.c) against its Python
    twin (nmpc/route_controller.py on the same C NMPC, estimator and linear MPC) along run
    `index` of route_rig_top.toml: a simulated rig, encoder angles, one sample of delay."""
    from pendubot_codegen.model import truth_functions
    from pendubot_codegen.route_export import unsupported
    from pendubot.cside.build import source_dir
    from pendubot.cside.route_cbinding import CRoute
    from pendubot.nmpc.route_campaign import draw_route_run, make_route_controller, route_library
    from pendubot.sim.rig import simulate_rig
    from pendubot.sim.scenario import load_scenario
    why = unsupported(cfg)
    if why:
        return dict(skipped=f"skipped ({why})", passed=None)
    sc = load_scenario(source_dir() / SUPERVISOR_SCENARIO)
    spec = draw_route_run(sc, cfg, index)
    rk4 = truth_functions(cfg.simulation.substeps)[1]
    py, _ = make_route_controller(cfg, nmpc_lib, est_lib, "c", generated)
    c = CRoute(route_library(est_lib), cfg.mpc.T)
    runs = []
    for ctl in (c, py):
        ctl.spec = spec.route
        runs.append(simulate_rig(spec.rig, ctl, rk4, cfg.mpc.T, until=lambda k, ctl=ctl: ctl.done()))
    tc, tp = runs
    n = min(len(tc.u), len(tp.u))
    gap = float(np.abs(tc.u[:n] - tp.u[:n]).max())
    same = bool(len(tc.u) == len(tp.u) and np.array_equal(tc.mode, tp.mode)
                and np.array_equal(tc.status, tp.status))
    return dict(scenario=str(SUPERVISOR_SCENARIO), index=index, samples=len(tc.u),
                python_samples=len(tp.u), legs_reached_c=sum(lg.k_reached is not None for lg in c.seq.legs),
                legs=len(spec.route.legs) - 1, max_torque_gap=gap, legs_and_statuses_identical=same,
                threshold=TORQUE_GAP, passed=bool(same and gap <= TORQUE_GAP))


def task_leg_gap(cfg, lib, ocp) -> dict:
    """The leg from hanging to the task's equilibrium on the folder's own constants (the C
    initialized, reset and stepped with no reference: its generated x_ref, u_ref, P, Q and
    R, which the route's calls all override) against the Python RTI on the configuration's."""
    from pendubot.cside.nmpc_cbinding import CNmpc
    from pendubot.cside.nmpc_record import python_task_leg, task_leg
    from pendubot_codegen.task import EQUILIBRIA
    c = CNmpc(lib)
    c.reset(np.array(EQUILIBRIA["down-down"], float), 0.0, None)
    _, u_c = task_leg(ocp, lambda x: c.step(x, None).u)
    _, u_py = python_task_leg(cfg, ocp)
    gap = float(np.abs(u_c - u_py).max())
    return dict(samples=len(u_c), max_torque_gap=gap, threshold=TORQUE_GAP,
                passed=bool(gap <= TORQUE_GAP))


def cold_gap(cfg, lib, ocp) -> dict:
    """Cold samples from random states (a reset, one sample: the QP from a held guess, often
    to its cap) on the folder's constants, C against the Python RTI."""
    from pendubot.cside.nmpc_cbinding import CNmpc
    from pendubot.cside.nmpc_record import python_stress, stress_states
    c = CNmpc(lib)
    xs, ups = stress_states(ocp)
    u_c, its = [], []
    for x, up in zip(xs, ups):
        c.reset(x, float(up), None)
        st = c.step(x, None)
        u_c.append(st.u)
        its.append(st.status)
    gap = float(np.abs(np.array(u_c) - python_stress(cfg, ocp)).max())
    return dict(samples=len(u_c), max_torque_gap=gap, threshold=TORQUE_GAP,
                capped=int(np.count_nonzero(np.array(its) == 1)),   # PDB_NMPC_QP_MAXITER
                passed=bool(gap <= TORQUE_GAP))


def nlp_gap(snaps: list, tol: float = 1e-10) -> dict:
    """At each snapshot the full NLP by IPOPT (the weights in use, started from the guess the
    RTI's QP was built on): |u_RTI - u_NLP| and the NLP's status; reported, not asserted."""
    from pendubot.nmpc.nlp import solve_nlp
    gaps, statuses = [], {}
    for s in snaps:
        sol = solve_nlp(s["ocp"], s["ref"], s["x"], s["u_prev"], guess=s["guess"], tol=tol)
        statuses[sol.status] = statuses.get(sol.status, 0) + 1
        if sol.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
            gaps.append(abs(s["u_rti"] - float(sol.u[0])))
    g = np.array(gaps)
    return dict(samples=len(snaps), converged=len(gaps), statuses=statuses,
                median_torque_gap=float(np.median(g)) if g.size else None,
                max_torque_gap=float(g.max()) if g.size else None)


SANITIZED_SCRIPT = "pendubot.cside.verify_nmpc"


def sanitized_route(cfg_path: str, generated: Path, build_dir: Path, legs, dwell: float,
                    u_plain: np.ndarray) -> dict:
    """The route again on an -fsanitize=address,undefined build (-O1), in a python with the
    sanitizers' runtimes preloaded: no report, the plain build's torques."""
    from pendubot.cside.nmpc_cbinding import build, sanitizer_env
    build_dir.mkdir(parents=True, exist_ok=True)
    san = build(generated, out=build_dir / "libpdb_nmpc_san.so", opt="-O1", sanitize=True)
    p = subprocess.run([sys.executable, "-m", SANITIZED_SCRIPT, str(san), cfg_path, ",".join(legs),
                        repr(dwell)], env=sanitizer_env(), capture_output=True, text=True,
                       timeout=1800)
    report = ("AddressSanitizer" in p.stderr or "runtime error" in p.stderr or p.returncode != 0)
    if p.returncode != 0 or not p.stdout.strip():
        return dict(passed=False, report=p.stderr[-600:], max_torque_gap=None, threshold=SANITIZED_GAP)
    u = np.array(json.loads(p.stdout.strip().splitlines()[-1])["u"])
    n = min(len(u), len(u_plain))
    gap = float(np.abs(u[:n] - u_plain[:n]).max()) if n else float("inf")
    return dict(passed=bool(not report and len(u) == len(u_plain) and gap <= SANITIZED_GAP),
                report=p.stderr[-600:] if report else "", max_torque_gap=gap,
                threshold=SANITIZED_GAP)


def failure_paths(lib, ocp) -> dict:
    """The C's documented statuses on bad input: a feedback before any reset
    (PDB_NMPC_ERR_ARG, u not written: the binding's NaN left as it was), a non-finite measurement (PDB_NMPC_ERR_NONFINITE, the
    fallback's torque: finite and within the bounds), and a good sample after it."""
    from pendubot.cside.nmpc_cbinding import CNmpc
    from pendubot.nmpc.problem import equilibrium_reference
    c = CNmpc(lib)
    ref = equilibrium_reference("mid")
    x = np.array(ref.x, float)
    before = c.feedback(x, ref)
    c.reset(x, 0.0, ref)
    bad = c.step(np.array([np.nan, 0.0, 0.0, 0.0]), ref)
    after = c.step(x, ref)
    return dict(before_reset=before.status, before_reset_u_written=bool(np.isfinite(before.u)),
                nan_step=bad.status, nan_torque=bad.u, after=after.status,
                passed=bool(before.status == 5 and not np.isfinite(before.u) and bad.status == 4
                            and np.isfinite(bad.u) and ocp.u_min <= bad.u <= ocp.u_max
                            and after.status in (0, 1)))


def main(argv=None) -> int:
    """The sanitized route, in the process sanitized_route starts: prints {"u": [...]}."""
    from pendubot_codegen.config import load_config
    from pendubot_codegen.nmpc_export import rows_per_stage
    from pendubot.cside.nmpc_cbinding import CNmpcLib
    from pendubot.nmpc.problem import ocp_from_config
    lib_path, cfg_path, legs, dwell = (argv or sys.argv[1:])[:4]
    cfg = load_config(cfg_path)
    ocp = ocp_from_config(cfg)
    lib = CNmpcLib(Path(lib_path), ocp.N, max(max(rows_per_stage(ocp)), 1))
    run = run_route(ocp, RouteSpec(tuple(legs.split(",")), dwell=float(dwell)),
                    hold=cfg.nmpc.hold_weights, rti=CRti(ocp, None, lib=lib))
    print(json.dumps({"u": [float(v) for v in run.u]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

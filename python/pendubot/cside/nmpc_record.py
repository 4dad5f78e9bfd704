"""The NMPC's calls along a closed-loop route, recorded (the generated C's pdb_nmpc_reset,
set_terminal, set_weights and step, as the route controller makes them), then a leg to the
task's equilibrium on the folder's own constants (pdb_nmpc_init, reset and steps with no
reference: the generated x_ref, u_ref, P, Q and R, which the route's calls all override), and
cold samples from random states (a reset, then one sample: the QP's hardest work):
replayed on the Cortex-M7 by the PIL firmware (target/pil_nmpc.py,
runtime_c/pil/pdb_pil_nmpc.c) and timed on the host by runtime_c/pdb_nmpc_replay.c
(cside/bench_nmpc.py)."""
from __future__ import annotations

import numpy as np

#: the event kinds (the firmware's and the replay harness's numbers); STEP_OWN and RESET_OWN:
#: with the generated reference (NULL), no table index
STEP, RESET, TERMINAL, WEIGHTS, INIT, STEP_OWN, RESET_OWN = 0, 1, 2, 3, 4, 5, 6
SAMPLES = (STEP, STEP_OWN)
#: s of the leg on the folder's own constants after the route (from hanging)
TASK_LEG_S = 4.0
#: cold samples after it: a reset at a random state, then one sample (no warm guess: the QP's
#: hardest work), on the folder's constants; their number and seed
STRESS_N, STRESS_SEED = 100, 0


class Recorder:
    """A CNmpc (cside/nmpc_cbinding.py) whose calls are recorded: events (kind, x, scalar,
    index, status) with the references, terminal weights and stage weights they name in
    tables of their own; the host's torque and statuses of each sample."""

    def __init__(self, c):
        self.c = c
        self.events: list[tuple] = []
        self.refs: list[tuple] = []
        self.Ps: list[np.ndarray] = []
        self.Ws: list[np.ndarray] = []
        self.u: list[float] = []          # the host's torque of each STEP event
        self.status: list[tuple] = []     # (status, qp_status, qp_iterations) of each

    def _ref(self, ref) -> int:
        key = tuple(float(v) for v in ref.x) + (float(ref.u),)
        if key not in self.refs:
            self.refs.append(key)
        return self.refs.index(key)

    def init(self) -> int:
        st = self.c.init()
        self.events.append((INIT, np.zeros(4), 0.0, 0, st))
        return st

    def reset(self, x, u_prev: float = 0.0, ref=None) -> int:
        st = self.c.reset(x, u_prev, ref)
        self.events.append((RESET, np.array(x, float), float(u_prev), self._ref(ref), st)
                           if ref is not None else
                           (RESET_OWN, np.array(x, float), float(u_prev), 0, st))
        return st

    def set_terminal(self, P) -> int:
        st = self.c.set_terminal(P)
        self.Ps.append(np.array(P, float).reshape(16))
        self.events.append((TERMINAL, np.zeros(4), 0.0, len(self.Ps) - 1, st))
        return st

    def set_weights(self, Q, R: float) -> int:
        st = self.c.set_weights(Q, R)
        self.Ws.append(np.concatenate([np.array(Q, float).reshape(16), [float(R)]]))
        self.events.append((WEIGHTS, np.zeros(4), float(R), len(self.Ws) - 1, st))
        return st

    def step(self, x, ref=None):
        s = self.c.step(x, ref)
        self.events.append((STEP, np.array(x, float), 0.0, self._ref(ref), s.status)
                           if ref is not None else (STEP_OWN, np.array(x, float), 0.0, 0, s.status))
        self.u.append(s.u)
        self.status.append((s.status, s.qp_status, s.qp_iterations))
        return s

    def arrays(self) -> tuple:
        """(events n x 7: kind, x[4], u_prev or R, index; refs x 5; Ps x 16; Ws x 17), an
        unused zero row where a table is empty (C99 has no empty array); the tables' row
        counts are len(refs) etc. (the harness and the firmware check each index)."""
        ev = np.array([[k, *x, s, i] for k, x, s, i, _ in self.events], float).reshape(-1, 7)
        refs = np.array(self.refs, float).reshape(-1, 5) if self.refs else np.zeros((1, 5))
        Ps = np.array(self.Ps).reshape(-1, 16) if self.Ps else np.zeros((1, 16))
        Ws = np.array(self.Ws).reshape(-1, 17) if self.Ws else np.zeros((1, 17))
        return ev, refs, Ps, Ws


def per_sample(kinds, call, prepare) -> dict:
    """Per sample (kinds STEP, STEP_OWN) of a recording, from each event's cost: the feedback
    (a sample's `call`), its preparation, the latency (the calls the sample's measurement set
    off before its feedback, a reset or new weights, and the feedback: from the measurement to
    the torque) and the whole work (the latency and the preparation). pdb_nmpc_init is
    start-up, counted in no sample. Arrays, in the costs' unit."""
    fb, prep, lat, total, pending = [], [], [], [], 0.0
    for kind, c, p in zip(kinds, call, prepare):
        if kind in SAMPLES:
            fb.append(c)
            prep.append(p)
            lat.append(pending + c)
            total.append(pending + c + p)
            pending = 0.0
        elif kind != INIT:
            pending += c
    return {k: np.array(v, float) for k, v in
            (("feedback", fb), ("prepare", prep), ("latency", lat), ("total", total))}


def task_leg(ocp, step, seconds: float = TASK_LEG_S, substeps: int = 20):
    """The closed loop from hanging at rest on the nominal plant (RK4, `substeps` a sample):
    step(x) -> u each sample; (states, torques)."""
    from pendubot_codegen.model import build_model
    from pendubot_codegen.task import EQUILIBRIA
    plant = build_model(ocp.plant, substeps=substeps)
    x = np.array(EQUILIBRIA["down-down"], float)
    xs, us = [], []
    for _ in range(int(round(seconds / ocp.dt))):
        xs.append(x.copy())
        us.append(step(x))
        x = plant.step(x, us[-1], ocp.dt)
    return np.array(xs), np.array(us)


def record_task_leg(rec: Recorder, ocp, seconds: float = TASK_LEG_S):
    """On the recorder's workspace: pdb_nmpc_init, then the task leg with no reference (the
    folder's constants); (states, torques)."""
    from pendubot_codegen.task import EQUILIBRIA
    rec.init()
    rec.reset(np.array(EQUILIBRIA["down-down"], float), 0.0, None)
    return task_leg(ocp, lambda x: rec.step(x, None).u, seconds)


def python_task_leg(cfg, ocp, seconds: float = TASK_LEG_S):
    """The same leg by the Python RTI tracking the task's equilibrium with the configuration's
    Q, R and its DARE terminal weight (what the folder's constants must be)."""
    from pendubot_codegen.task import EQUILIBRIA
    from pendubot.nmpc.problem import equilibrium_reference
    from pendubot.nmpc.rti import Rti
    rti = Rti(ocp, equilibrium_reference(cfg.task.equilibrium))
    rti.reset(np.array(EQUILIBRIA["down-down"], float), 0.0)
    last = [0.0]

    def step(x):
        last[0] = rti.step(x, last[0]).u
        return last[0]
    return task_leg(ocp, step, seconds)


def record_route(ocp, lib, spec, hold, progress=None):
    """The route on the nominal plant through the C of `lib` (a CNmpcLib), its calls recorded,
    then the task leg on the folder's constants on the same workspace: (RouteRun, Recorder,
    (states, torques) of the task leg)."""
    from pendubot.nmpc.route import CRti, run_route
    rti = CRti(ocp, None, lib=lib)
    rec = rti.c = Recorder(rti.c)
    run = run_route(ocp, spec, hold=hold, rti=rti, progress=progress)
    return run, rec, record_task_leg(rec, ocp)


def stress_states(ocp, n: int = STRESS_N, seed: int = STRESS_SEED):
    """n random states (angles over a turn, rates up to 3 and 6 rad/s) with a torque before
    each (within the bounds): (states n x 4, torques n)."""
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-3.0, 3.0, n),
                         rng.uniform(-np.pi, np.pi, n), rng.uniform(-6.0, 6.0, n)])
    return x, rng.uniform(ocp.u_min, ocp.u_max, n)


def record_stress(rec: Recorder, ocp, n: int = STRESS_N, seed: int = STRESS_SEED) -> np.ndarray:
    """The cold samples through the recorder (reset at the state with its torque, one sample,
    the folder's reference): the host's torques."""
    xs, ups = stress_states(ocp, n, seed)
    out = []
    for x, up in zip(xs, ups):
        rec.reset(x, float(up), None)
        out.append(rec.step(x, None).u)
    return np.array(out)


def python_stress(cfg, ocp, n: int = STRESS_N, seed: int = STRESS_SEED) -> np.ndarray:
    """The same cold samples by the Python RTI on the configuration's task reference."""
    from pendubot.nmpc.problem import equilibrium_reference
    from pendubot.nmpc.rti import Rti
    rti = Rti(ocp, equilibrium_reference(cfg.task.equilibrium))
    xs, ups = stress_states(ocp, n, seed)
    out = []
    for x, up in zip(xs, ups):
        rti.reset(x, float(up))
        out.append(rti.step(x, float(up)).u)
    return np.array(out)

"""The NMPC's calls along a closed-loop route, recorded (the generated C's pdb_nmpc_reset,
set_terminal, set_weights and step, as the route controller makes them): replayed on the
Cortex-M7 by the PIL firmware (target/pil_nmpc.py, runtime_c/pil/pdb_pil_nmpc.c) and timed
on the host by runtime_c/pdb_nmpc_replay.c (cside/bench_nmpc.py)."""
from __future__ import annotations

import numpy as np

#: the event kinds (the firmware's and the replay harness's numbers)
STEP, RESET, TERMINAL, WEIGHTS = 0, 1, 2, 3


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

    def reset(self, x, u_prev: float = 0.0, ref=None) -> int:
        st = self.c.reset(x, u_prev, ref)
        self.events.append((RESET, np.array(x, float), float(u_prev), self._ref(ref), st))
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
        self.events.append((STEP, np.array(x, float), 0.0, self._ref(ref), s.status))
        self.u.append(s.u)
        self.status.append((s.status, s.qp_status, s.qp_iterations))
        return s

    def arrays(self) -> tuple:
        """(events n x 7: kind, x[4], u_prev or R, index; refs x 5; Ps x 16; Ws x 17), an
        unused zero row where a table is empty (C99 has no empty array)."""
        ev = np.array([[k, *x, s, i] for k, x, s, i, _ in self.events], float).reshape(-1, 7)
        refs = np.array(self.refs, float).reshape(-1, 5) if self.refs else np.zeros((1, 5))
        Ps = np.array(self.Ps).reshape(-1, 16) if self.Ps else np.zeros((1, 16))
        Ws = np.array(self.Ws).reshape(-1, 17) if self.Ws else np.zeros((1, 17))
        return ev, refs, Ps, Ws


def record_route(ocp, lib, spec, hold, progress=None):
    """The route on the nominal plant through the C of `lib` (a CNmpcLib), its calls recorded:
    (RouteRun, Recorder)."""
    from pendubot.nmpc.route import CRti, run_route
    rti = CRti(ocp, None, lib=lib)
    rec = rti.c = Recorder(rti.c)
    return run_route(ocp, spec, hold=hold, rti=rti, progress=progress), rec

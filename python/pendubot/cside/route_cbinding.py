"""The route supervisor's C (runtime_c/pdb_route.c, libpdb_route.so of a folder generated for
controller.kind = "nmpc") through ctypes, behind the methods of
nmpc/route_controller.RouteController that sim/rig.simulate_rig and the route campaigns call
(reset, set_history, step_angles, step, estimate, done; spec, seq, T and the counters), so a
route campaign flies either (`pendubot campaign --supervisor c`)."""
from __future__ import annotations

import ctypes as C
from pathlib import Path

import numpy as np

from pendubot_codegen.config import ConfigError
from pendubot_codegen.task import EQUILIBRIA

from pendubot.nmpc.problem import Reference
from pendubot.nmpc.route import LegEvents, RouteSpec, check_spec
from pendubot.nmpc.route_controller import (REGULATOR_DWELL, REGULATOR_TIMEOUT, RouteController,
                                             RouteStep)

_DP = C.POINTER(C.c_double)
#: RouteController's counters (the Head's fields of the same names)
COUNTERS = RouteController.COUNTERS
LEGS_MAX = 8
#: pdb_route_state_t
STATES = ("running", "complete", "timeout")
#: pdb_route_status_t's messages come from pdb_route_status_str


class Spec(C.Structure):
    """pdb_route_spec_t."""
    _fields_ = [("n_legs", C.c_int), ("legs", C.c_int * (LEGS_MAX + 1)),
                ("dwell", C.c_double * LEGS_MAX), ("settle", C.c_double),
                ("tol_angle", C.c_double), ("tol_rate", C.c_double), ("leg_timeout", C.c_double),
                ("restart_bad_guess", C.c_int), ("lmpc_until_brake", C.c_int)]


class Leg(C.Structure):
    """pdb_route_leg_t."""
    _fields_ = [("target", C.c_int), ("ref_x", C.c_double * 4), ("ref_u", C.c_double),
                ("k_start", C.c_int64), ("k_reached", C.c_int64), ("k_end", C.c_int64)]


class Head(C.Structure):
    """pdb_route_t up to x_hat, field for field (the estimator and the two controllers'
    workspaces follow; the binding holds them as bytes). Checked at load against
    pdb_route_head_offsets (every field's offset), pdb_route_head_size and
    pdb_route_legs_max."""
    _fields_ = [("spec", Spec), ("next", Spec), ("initialized", C.c_int), ("have_spec", C.c_int),
                ("ready", C.c_int), ("settle_n", C.c_int64), ("timeout_n", C.c_int64),
                ("state", C.c_int), ("n_started", C.c_int), ("legs", Leg * LEGS_MAX),
                ("inside", C.c_int64), ("recentred", C.c_int), ("ref_version", C.c_int64),
                ("hold_leg", C.c_int), ("hold_switches", C.c_int), ("weights", C.c_int),
                ("term_version", C.c_int64), ("u", C.c_double), ("u_nmpc", C.c_double),
                ("d_f", C.c_double), ("k", C.c_int64), ("k0", C.c_int64), ("fresh", C.c_int),
                ("nmpc_fails", C.c_int), ("nmpc_status", C.c_int), ("lmpc_on", C.c_int),
                ("lmpc_done", C.c_int), ("lost_due", C.c_int), ("lost_on", C.c_int),
                ("restarts", C.c_int64),
                ("qp_failures", C.c_int64), ("no_state", C.c_int64), ("spins", C.c_int64),
                ("lmpc_samples", C.c_int64), ("diverged_guesses", C.c_int64),
                ("lost_takeovers", C.c_int64), ("x_hat", C.c_double * 4)]


def _offsets() -> list[int]:
    """pdb_route_head_offsets' list from the binding's structures: the head's fields, then the
    spec's and a leg's (inside spec and legs[0])."""
    top = [getattr(Head, f[0]).offset for f in Head._fields_]
    spec = [Head.spec.offset + getattr(Spec, f[0]).offset for f in Spec._fields_]
    leg = [Head.legs.offset + getattr(Leg, f[0]).offset for f in Leg._fields_]
    return top + spec + leg


class Out(C.Structure):
    """pdb_route_out_t."""
    _fields_ = [("u", C.c_double), ("leg", C.c_int), ("source", C.c_int), ("status", C.c_int),
                ("iterations", C.c_int)]


class _SeqView:
    """What route_campaign.judge reads of a Sequencer, from the C's leg events."""

    def __init__(self, head: Head, spec: RouteSpec, dt: float):
        names = tuple(EQUILIBRIA)
        self.spec, self.dt, self.settle_n = spec, dt, int(head.settle_n)
        self.state = STATES[head.state]
        self.legs = []
        for i in range(head.n_started):
            lg = head.legs[i]
            self.legs.append(LegEvents(
                names[lg.target], Reference(np.array(lg.ref_x, float), float(lg.ref_u)),
                int(lg.k_start), None if lg.k_reached < 0 else int(lg.k_reached),
                None if lg.k_end < 0 else int(lg.k_end)))
        self.recentred = int(head.recentred)

    @property
    def leg(self) -> int:
        return len(self.legs) - 1


class CRoute:
    """libpdb_route.so's supervisor (pdb_route.h): one per process (the linear MPC's QP
    workspace is the library's). restart_bad_guess, lmpc_until ("leg_end" or "brake"):
    pdb_route_spec_t's restart_bad_guess and lmpc_until_brake (RouteController's arguments),
    handed to the C with the route at each reset(), so a change takes effect there."""

    def __init__(self, lib_path, T: float, spec: RouteSpec | None = None,
                 restart_bad_guess: bool = False, lmpc_until: str = "leg_end"):
        lib_path = Path(lib_path)
        if not lib_path.is_file():
            raise ConfigError(f"{lib_path}: no route supervisor's library (generate with "
                              'controller.kind = "nmpc" and build)')
        self.lib = C.CDLL(str(lib_path))
        L = self.lib
        L.pdb_route_size.restype = C.c_size_t
        for fn in ("pdb_route_init", "pdb_route_reset"):
            getattr(L, fn).argtypes = [C.c_void_p]
        L.pdb_route_set.argtypes = [C.c_void_p, C.POINTER(Spec)]
        L.pdb_route_set_history.argtypes = [C.c_void_p, C.c_double]
        L.pdb_route_step_angles.argtypes = [C.c_void_p, _DP, C.POINTER(Out)]
        L.pdb_route_step.argtypes = [C.c_void_p, _DP, C.POINTER(Out)]
        L.pdb_route_done.argtypes = [C.c_void_p]
        L.pdb_route_status_str.restype = C.c_char_p
        L.pdb_route_head_size.restype = C.c_size_t
        if not hasattr(L, "pdb_route_head_offsets"):
            raise RuntimeError(f"{lib_path}: built from an older runtime_c/pdb_route.c (no "
                               "pdb_route_head_offsets): build the generated folder again")
        L.pdb_route_head_offsets.argtypes = [C.POINTER(C.c_size_t), C.c_int]
        size, head = L.pdb_route_size(), L.pdb_route_head_size()
        mine = _offsets()
        offs = (C.c_size_t * len(mine))()
        n = L.pdb_route_head_offsets(offs, len(offs))
        if (head != C.sizeof(Head) or L.pdb_route_legs_max() != LEGS_MAX or size <= head
                or n != len(mine) or list(offs) != mine):
            raise RuntimeError(f"{lib_path}: pdb_route_t's head is {head} bytes, {n} fields at "
                               f"{list(offs)[:n]}, PDB_ROUTE_LEGS_MAX {L.pdb_route_legs_max()}; "
                               f"the binding's {C.sizeof(Head)}, {len(mine)} at {mine}, {LEGS_MAX}")
        self._mem = (C.c_double * ((size + 7) // 8))()
        self.buf = C.cast(self._mem, C.c_void_p)
        self.head = Head.from_buffer(self._mem)
        self._call("pdb_route_init", L.pdb_route_init(self.buf))
        self.T = float(T)
        self.spec = spec
        self.restart_bad_guess = bool(restart_bad_guess)
        if lmpc_until not in ("leg_end", "brake"):
            raise ConfigError(f'lmpc_until = {lmpc_until!r}: must be "leg_end" or "brake"')
        self.lmpc_until = lmpc_until
        self._before = {c: 0 for c in COUNTERS}
        self._out = Out()
        self._v4 = (C.c_double * 4)()
        self._q = (C.c_double * 2)()

    def _call(self, name: str, st: int) -> None:
        if st != 0:
            raise ValueError(f"{name}: {self.lib.pdb_route_status_str(st).decode()}")

    def _set(self, sp: RouteSpec) -> None:
        check_spec(sp)
        names = tuple(EQUILIBRIA)
        n = len(sp.legs) - 1
        for name in sp.legs:
            if name not in names:
                raise ConfigError(f"route legs: {name!r} is not an equilibrium (known: "
                                  f"{', '.join(names)})")
        if not 1 <= n <= LEGS_MAX:
            raise ConfigError(f"route legs = {sp.legs!r}: needs a start and 1 to {LEGS_MAX} more "
                              "equilibria (the C supervisor's PDB_ROUTE_LEGS_MAX)")
        for a, b in zip(sp.legs, sp.legs[1:]):
            if a == b and n > 1:   # (one leg from an equilibrium to itself: the regulator)
                raise ConfigError(f"route legs = {sp.legs!r}: {a!r} twice in a row (a leg must move)")
        s = Spec()
        s.n_legs = n
        for i, name in enumerate(sp.legs):
            s.legs[i] = names.index(name)
        for i in range(n):
            s.dwell[i] = sp.dwells[i] if sp.dwells else sp.dwell
        s.settle, s.tol_angle, s.tol_rate, s.leg_timeout = (sp.settle, sp.tol_angle, sp.tol_rate,
                                                            sp.leg_timeout)
        s.restart_bad_guess = int(self.restart_bad_guess)
        s.lmpc_until_brake = int(self.lmpc_until == "brake")
        self._call("pdb_route_set", self.lib.pdb_route_set(self.buf, C.byref(s)))

    # -- RouteController's methods -------------------------------------------------------
    def reset(self) -> None:
        if self.spec is None:
            raise ConfigError("the C route supervisor has no route: set .spec first")
        self._set(self.spec)
        if self.head.ready:   # the counters a reset zeroes, kept for totals()
            self._before = self.totals()
        self._call("pdb_route_reset", self.lib.pdb_route_reset(self.buf))

    def set_history(self, mode, u, u_prev) -> None:   # noqa: ARG002 (simulate_rig's API)
        self._call("pdb_route_set_history", self.lib.pdb_route_set_history(self.buf, float(u)))

    def _result(self, name: str, st: int) -> RouteStep:
        if st == 1 or st == 2:   # an argument, or not ready: not a sample to go on with
            self._call(name, st)
        o = self._out
        self.last_status = st    # PDB_ROUTE_ERR_REFUSED (3): the sample ran the no-state ramp
        self.source = int(o.source)
        return RouteStep(float(o.u), int(o.leg), int(o.status), int(o.iterations))

    def step_angles(self, q) -> RouteStep:
        self._q[0], self._q[1] = float(q[0]), float(q[1])
        return self._result("pdb_route_step_angles", self.lib.pdb_route_step_angles(
            self.buf, self._q, C.byref(self._out)))

    def step(self, y) -> RouteStep:
        for i in range(4):
            self._v4[i] = float(y[i])
        return self._result("pdb_route_step", self.lib.pdb_route_step(
            self.buf, self._v4, C.byref(self._out)))

    def estimate(self) -> np.ndarray:
        return np.array(self.head.x_hat, float)

    def done(self) -> bool:
        return bool(self.lib.pdb_route_done(self.buf))

    @property
    def seq(self) -> _SeqView:
        return _SeqView(self.head, self.spec, self.T)

    @property
    def u(self) -> float:
        return float(self.head.u)

    @property
    def d_f(self) -> float:
        return float(self.head.d_f)

    def totals(self) -> dict:
        """RouteController.totals: each counter summed over every run since the object was
        made (the DFKI boards reset it many times a run)."""
        return {c: self._before[c] + getattr(self, c) for c in COUNTERS}

    restarts = property(lambda self: int(self.head.restarts))
    qp_failures = property(lambda self: int(self.head.qp_failures))
    no_state = property(lambda self: int(self.head.no_state))
    spins = property(lambda self: int(self.head.spins))
    lmpc_samples = property(lambda self: int(self.head.lmpc_samples))
    diverged_guesses = property(lambda self: int(self.head.diverged_guesses))
    lost_takeovers = property(lambda self: int(self.head.lost_takeovers))
    lmpc_done = property(lambda self: bool(self.head.lmpc_done))
    hold_switches = property(lambda self: int(self.head.hold_switches))


def c_regulator(lib_path, target: str, T: float, lmpc: bool = False) -> CRoute:
    """route_controller.regulator's C: one leg from `target` to itself with the regulator's
    dwell and timeout, a diverged guess restarting the NMPC cold at once, and with `lmpc`
    ([nmpc] swing_up = "lmpc") the linear MPC flying each start until its first brake; reset,
    as the Python's is when made (DFKI's interface may call before its init())."""
    if not Path(lib_path).is_file():
        raise ConfigError(f"{lib_path}: no route supervisor's library in the build folder: build "
                          "the generated folder again (pendubot build --generated DIR), or fly "
                          'the Python regulator (supervisor="python")')
    spec = RouteSpec((target, target), dwell=REGULATOR_DWELL, leg_timeout=REGULATOR_TIMEOUT)
    c = CRoute(lib_path, T, spec, restart_bad_guess=True,
               lmpc_until="brake" if lmpc else "leg_end")
    c.reset()
    return c

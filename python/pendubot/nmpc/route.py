"""Routes: the NMPC moving the pendubot from equilibrium to equilibrium, leg by leg
(issue 20, item 3).

A route is a list of the equilibria of Fig. 2 (pendubot_codegen.task.EQUILIBRIA), the
first the start. Leg i tracks equilibrium i + 1 from the moment leg i - 1 ended; a leg is
*reached* at the first sample from which the state stays within `tol_angle` (both angles,
wrapped) and `tol_rate` (both rates) of the reference for `settle` s, and *ends* `dwell` s
after that (held); a leg not reached within `leg_timeout` s ends the route incomplete. At
each leg's start the reference's angles move by whole turns to those nearest the state, so
a pendulum that went round once is not unwound.

The leg logic is `Sequencer`: it sees what the controller sees (the true state on the
nominal plant here, the estimator's state on a rig: nmpc/route_controller.py), so the
same logic runs in `run_route` and in the route campaigns (nmpc/route_campaign.py).
"""
from __future__ import annotations

import dataclasses

import math
from dataclasses import dataclass

import numpy as np

from pendubot_codegen.config import ConfigError
from pendubot_codegen.model import build_model
from pendubot_codegen.task import EQUILIBRIA

from .problem import Ocp, Reference, equilibrium_reference
from .rti import Rti


@dataclass(frozen=True)
class RouteSpec:
    legs: tuple          # equilibrium names, the first the start
    dwell: float = 2.0   # s held after a leg is reached (or one per leg: dwells)
    settle: float = 0.5  # s within the tolerances that count as reached
    tol_angle: float = 0.05
    tol_rate: float = 0.5
    leg_timeout: float = 10.0
    dwells: tuple = ()   # per leg (len(legs) - 1), overriding dwell: a campaign's draws


@dataclass(frozen=True)
class LegResult:
    target: str
    t_start: float
    t_reached: float | None   # None: not reached within leg_timeout
    t_end: float
    max_abs_u: float
    max_abs_du: float         # N m per sample
    within_bounds: bool
    final_error: tuple        # state minus reference at the leg's end (angles wrapped)

    @property
    def reached(self) -> bool:
        return self.t_reached is not None


@dataclass(frozen=True)
class RouteRun:
    spec: RouteSpec
    dt: float
    t: np.ndarray            # per sample
    x: np.ndarray            # the state each feedback saw
    u: np.ndarray
    x_ref: np.ndarray        # the reference of each sample
    leg: np.ndarray          # the leg index of each sample
    legs: tuple              # LegResult per leg

    @property
    def complete(self) -> bool:
        return (len(self.legs) == len(self.spec.legs) - 1
                and all(l.reached and l.within_bounds for l in self.legs))


def parse_route(text: str) -> tuple:
    """'down-down,mid,up-up' -> ('down-down', 'mid', 'up-up'); a bad name is named."""
    names = tuple(s.strip() for s in str(text).split(","))
    for n in names:
        if n not in EQUILIBRIA:
            raise ConfigError(f"--route: {n!r} is not an equilibrium (known: {', '.join(EQUILIBRIA)})")
    if len(names) < 2:
        raise ConfigError(f"--route = {text!r}: needs a start and at least one more equilibrium")
    for a, b in zip(names, names[1:]):
        if a == b:
            raise ConfigError(f"--route = {text!r}: {a!r} twice in a row (a leg must move)")
    return names


def check_spec(s: RouteSpec) -> None:
    for key, v, lo, hi in (("dwell", s.dwell, 0.0, 600.0), ("settle", s.settle, 0.0, 60.0),
                           ("tol_angle", s.tol_angle, 1e-6, math.pi), ("tol_rate", s.tol_rate, 1e-6, 100.0),
                           ("leg_timeout", s.leg_timeout, 0.01, 3600.0)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
            raise ConfigError(f"{key} = {v!r}: must be finite, from {lo:g} to {hi:g}")
    if s.dwells and len(s.dwells) != len(s.legs) - 1:
        raise ConfigError(f"dwells = {s.dwells!r}: one per leg ({len(s.legs) - 1})")
    for v in s.dwells:
        if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= 600.0):
            raise ConfigError(f"dwells: {v!r} must be finite, from 0 to 600")


def nearest_turn(x, x_ref) -> np.ndarray:
    """x_ref with its two angles moved by whole turns to the nearest of the state x's."""
    r = np.array(x_ref, float)
    for i in (0, 2):
        r[i] += 2 * math.pi * round((x[i] - r[i]) / (2 * math.pi))
    return r


def wrapped_error(x, r) -> np.ndarray:
    """x - r with the two angles' differences wrapped into [-pi, pi)."""
    e = np.asarray(x, float) - r
    e[[0, 2]] = (e[[0, 2]] + math.pi) % (2 * math.pi) - math.pi
    return e


def within(spec: RouteSpec, x, r) -> bool:
    """Both angles within tol_angle and both rates within tol_rate of r."""
    e = wrapped_error(x, r)
    return bool(np.all(np.abs(e[[0, 2]]) < spec.tol_angle) and np.all(np.abs(e[[1, 3]]) < spec.tol_rate))


#: turns an angle may be from the leg's reference before the reference follows it (a spin)
RECENTRE = 0.75


@dataclass
class LegEvents:
    """Where a leg began, was reached and ended, in samples (None: not (yet))."""
    target: str
    ref: Reference
    k_start: int
    k_reached: int | None = None
    k_end: int | None = None


class Sequencer:
    """The route's leg logic, fed the state the controller has at each sample k.

    `observe(k, x)` before the controller's step: it ends the leg whose dwell is over
    (starting the next with its reference at the turns nearest x) and says whether the
    route goes on; `ref` is then the reference to track at k."""

    def __init__(self, spec: RouteSpec, dt: float):
        check_spec(spec)
        self.spec, self.dt = spec, dt
        self.settle_n = max(1, int(round(spec.settle / dt)))
        self.timeout_n = int(round(spec.leg_timeout / dt))
        self.legs: list[LegEvents] = []
        self.inside = 0
        self.recentred = 0
        self.state = "running"      # "complete" or "timeout" once it stops

    def dwell(self, li: int) -> float:
        return self.spec.dwells[li] if self.spec.dwells else self.spec.dwell

    def _start(self, li: int, k: int, x) -> None:
        name = self.spec.legs[li + 1]
        r0 = equilibrium_reference(name)
        self.legs.append(LegEvents(name, Reference(nearest_turn(x, r0.x), r0.u), k))
        self.inside = 0

    @property
    def ref(self) -> Reference:
        return self.legs[-1].ref

    @property
    def leg(self) -> int:
        return len(self.legs) - 1

    def recentre(self, x) -> bool:
        """The leg's reference moved by whole turns to the state's, when an angle is more
        than RECENTRE turns from it (a spin), so the quadratic cost measures the way to the
        nearest copy of the equilibrium; True when it moved (the RTI's guess, built for the
        old copy, is then no use: start it again). Not at half a turn: a pendulum swinging
        about hanging is half a turn from both copies of upright, and would flip them."""
        lg = self.legs[-1]
        d = np.abs(np.asarray(x, float)[[0, 2]] - lg.ref.x[[0, 2]])
        if not np.any(d > RECENTRE * 2 * math.pi):
            return False
        r = nearest_turn(x, lg.ref.x)
        lg.ref = Reference(r, lg.ref.u)
        self.recentred += 1
        return True

    def observe(self, k: int, x) -> bool:
        if self.state != "running":
            return False
        if not self.legs:
            self._start(0, k, x)
        lg = self.legs[-1]
        if lg.k_end is not None and k >= lg.k_end:
            if len(self.legs) == len(self.spec.legs) - 1:
                self.state = "complete"
                return False
            self._start(len(self.legs), k, x)
            lg = self.legs[-1]
        self.inside = self.inside + 1 if (np.all(np.isfinite(x)) and within(self.spec, x, lg.ref.x)) else 0
        if lg.k_reached is None:
            if self.inside >= self.settle_n:
                lg.k_reached = k - self.settle_n + 1
                lg.k_end = lg.k_reached + max(self.settle_n,
                                              int(round(self.dwell(self.leg) / self.dt)))
            elif k - lg.k_start >= self.timeout_n:
                self.state = "timeout"
                lg.k_end = k
                return False
        return True


class HoldSwitch:
    """The RTI's stage weights along a route ([nmpc] hold_Q, hold_R): the hold pair from the
    first sample a leg's equilibrium is within the sequencer's tolerances until the next leg
    starts, the transfer pair (the ocp's Q, R) otherwise; hold None: never switched."""

    def __init__(self, rti, hold: tuple | None):
        self.rti, self.hold = rti, hold
        self.leg = -1           # the leg being held, -1: none
        self.switches = 0

    def start(self, ref) -> None:
        """The transfer pair (a reset RTI, a new run)."""
        self.leg = -1
        if self.hold is not None:
            o = self.rti.ocp
            self.rti.set_weights(o.Q, o.R, ref)

    def update(self, seq: "Sequencer") -> None:
        if self.hold is None or not seq.legs:
            return
        inside = seq.inside > 0 or seq.legs[-1].k_reached is not None
        if self.leg != seq.leg and inside:
            self.leg = seq.leg
            self.rti.set_weights(*self.hold, seq.ref)
            self.switches += 1
        elif self.leg >= 0 and self.leg != seq.leg:
            self.leg = -1
            o = self.rti.ocp
            self.rti.set_weights(o.Q, o.R, seq.ref)
            self.switches += 1


#: N m: how far past a bound a torque or rate still counts as within it: the interior-point
#: QP's solutions meet the rate rows to its tolerance (measured: 2.5e-12 over 1000 routes)
BOUND_TOL = 1e-9


def leg_results(seq: Sequencer, x, u, u_bounds, du_bounds, k_last: int) -> tuple:
    """LegResult per leg from the samples' states x (the truth to judge on) and torques u."""
    dt, out, tol = seq.dt, [], BOUND_TOL
    du_all = np.diff(np.concatenate([[0.0], u]))
    for lg in seq.legs:
        k_end = min(lg.k_end if lg.k_end is not None else k_last, len(u))
        seg = slice(lg.k_start, max(k_end, lg.k_start + 1))
        su, sdu = u[seg], du_all[seg]
        if lg.k_start == 0:   # the first sample's rate is from the u_prev the run started with
            sdu = sdu[1:]
        ok = bool(np.all(su <= u_bounds[1] + tol) and np.all(su >= u_bounds[0] - tol)
                  and np.all(sdu <= du_bounds[1] + tol) and np.all(sdu >= du_bounds[0] - tol))
        xe = x[min(k_end, len(x) - 1)]
        out.append(LegResult(lg.target, lg.k_start * dt,
                             None if lg.k_reached is None else lg.k_reached * dt, k_end * dt,
                             float(np.max(np.abs(su))) if len(su) else 0.0,
                             float(np.max(np.abs(sdu))) if len(sdu) else 0.0, ok,
                             tuple(float(v) for v in wrapped_error(xe, lg.ref.x))))
    return tuple(out)


#: NMPC samples in a row whose QP failed (the fallback's torque applied) after which the
#: RTI starts again from a cold guess at the state: the shifted guess the fallback runs on
#: ends in a held torque, and a guess the plant has left does not come back by itself
#: (measured on route_rig.toml: 5 s at one torque, the pendulum hanging at a forced rest)
RESTART_AFTER = 5


class PythonRti:
    """The Python RTI behind the (reset, step) of the C's binding, references changing;
    fails: the samples in a row whose QP failed."""

    def __init__(self, ocp: Ocp, ref: Reference):
        self.rti, self.u, self.fails, self.status = Rti(ocp, ref), 0.0, 0, 0
        self.ocp = ocp          # the transfer's weights (rti.ocp carries the ones in use)

    def reset(self, x, u_prev: float, ref: Reference) -> None:
        self.rti.set_reference(ref)
        self.rti.reset(x, u_prev)
        self.u, self.fails = u_prev, 0

    def set_weights(self, Q, R: float, ref: Reference) -> None:
        """Stage weights (Q, R) from this sample on (the prepared QP rebuilt with them and the
        DARE's terminal weight for them, as pdb_nmpc_set_weights + set_terminal do)."""
        self.rti.set_weights(Q, R)
        self.rti.set_reference(ref)
        if self.rti.Zb is not None:   # not yet reset: its reset prepares
            self.rti.rebuild()

    def step(self, x, ref: Reference) -> float:
        if ref is not self.rti.ref:
            self.rti.set_reference(ref)
            self.rti.rebuild()
        s = self.rti.step(x, self.u)
        self.status = s.qp_status
        self.fails = 0 if s.qp_status in (0, 1) else self.fails + 1
        self.u = s.u
        return self.u

    def guess_rate_max(self) -> float:
        """The largest |rate| of the guess's nodes (the route controller's guess_rate check)."""
        return float(np.abs(self.rti.Zb[:, [1, 3]]).max())


class CRti:
    """The generated C RTI (cside/nmpc_cbinding.py), its terminal weight set per reference
    and per stage weights (the DARE's for them)."""

    def __init__(self, ocp: Ocp, ref: Reference, build_dir=None, lib=None):
        """Generated and built into build_dir, or lib: a CNmpcLib built for this ocp."""
        from pendubot.cside.nmpc_cbinding import CNmpc, build_for
        from .dynamics import stage_functions
        if lib is None:
            lib, _ = build_for(ocp, ref, build_dir)
        self.c, self.ocp, self.fns = CNmpc(lib), ocp, stage_functions(ocp)
        self.weights = (np.asarray(ocp.Q, float), float(ocp.R))
        self._P: dict = {}
        self._ref = None
        self.fails = 0

    def _terminal(self, ref: Reference) -> None:
        from .dynamics import terminal_weight
        Q, R = self.weights
        key = (equilibrium_reference_key(ref), tuple(Q.ravel()), R)
        if key not in self._P:   # at the equilibrium's own turn: the same P whichever comes first
            self._P[key] = terminal_weight(dataclasses.replace(self.ocp, Q=Q, R=R), self.fns,
                                           canonical_reference(ref))
        if self.c.set_terminal(self._P[key]) != 0:
            raise ValueError(f"pdb_nmpc_set_terminal: refused the DARE's P at {list(ref.x)}")
        self._ref = ref

    def set_weights(self, Q, R: float, ref: Reference) -> None:
        """Stage weights (Q, R) from this sample on, with the DARE's terminal weight for them."""
        Q = np.asarray(Q, float)
        if self.c.set_weights(Q, R) != 0:
            raise ValueError(f"pdb_nmpc_set_weights: refused Q = {Q.tolist()}, R = {R!r}")
        self.weights = (Q, float(R))
        self._terminal(ref)

    def reset(self, x, u_prev: float, ref: Reference) -> None:
        st = self.c.reset(x, u_prev, ref)
        if st != 0:   # a state, torque or reference the C refuses: not a run to go on with
            raise ValueError(f"pdb_nmpc_reset(x = {list(np.round(x, 6))}, u_prev = {u_prev!r}): "
                             f"status {st}")
        self._terminal(ref)
        self.fails, self.status = 0, 0

    def step(self, x, ref: Reference) -> float:
        if ref is not self._ref:
            self._terminal(ref)
        s = self.c.step(x, ref)
        self.status = s.status
        self.fails = 0 if s.status in (0, 1) else self.fails + 1   # PDB_NMPC_OK, _QP_MAXITER
        return s.u

    def guess_rate_max(self) -> float:
        """The largest |rate| of the guess's nodes (pdb_nmpc_guess_z; the route controller's
        guess_rate check)."""
        return float(np.abs(self.c.Zb[:, [1, 3]]).max())


def equilibrium_reference_key(ref: Reference) -> tuple:
    """The reference modulo whole turns of its angles (the terminal weight's key)."""
    x = np.array(ref.x, float)
    x[[0, 2]] = np.round(((x[[0, 2]] + math.pi) % (2 * math.pi) - math.pi), 12)
    return tuple(x) + (round(float(ref.u), 12),)


def canonical_reference(ref: Reference) -> Reference:
    """The equilibrium of Fig. 2 (task.EQUILIBRIA) that ref is at whole turns of, as task.py
    gives it, or ref itself (a forced reference): where the terminal weight is computed, so
    that it does not depend on the turn a leg's reference happens to be at (the route
    supervisor's C has one P per equilibrium, pendubot_codegen/route_export.py)."""
    key = equilibrium_reference_key(ref)
    for name in EQUILIBRIA:
        r0 = equilibrium_reference(name)
        if equilibrium_reference_key(r0) == key:
            return r0
    return ref


def make_rti(ocp: Ocp, ref: Reference, controller: str = "python", build_dir=None):
    """'python': the numpy + CasADi RTI; 'c': the generated C (built into build_dir)."""
    if controller == "python":
        return PythonRti(ocp, ref)
    if controller == "c":
        if build_dir is None:
            raise ConfigError("the C RTI needs a folder to be generated and built in")
        return CRti(ocp, ref, build_dir)
    raise ConfigError(f"controller = {controller!r}: 'python' or 'c'")


def run_route(ocp: Ocp, spec: RouteSpec, x0=None, u0: float = 0.0, substeps: int = 20,
              progress=None, controller: str = "python", build_dir=None,
              hold: tuple | None = None, rti=None) -> RouteRun:
    """The route on the nominal plant (RK4 with `substeps` steps per sample), the RTI fed
    the exact state, from x0 (default: at its first equilibrium); hold: the stage weights
    (Q, R) once each leg is reached (HoldSwitch; [nmpc] hold_weights). rti: a PythonRti or
    CRti made by the caller (e.g. on a library built from a generated folder) instead of
    the one `controller` names."""
    check_spec(spec)
    plant = build_model(ocp.plant, substeps=substeps)
    x = np.array(EQUILIBRIA[spec.legs[0]] if x0 is None else x0, float)
    u = float(u0)
    dt = ocp.dt
    seq = Sequencer(spec, dt)
    rows, k = [], 0
    while seq.observe(k, x):
        if k == 0:
            if rti is None:
                rti = make_rti(ocp, seq.ref, controller, build_dir)
            weights = HoldSwitch(rti, hold)
            weights.start(seq.ref)
            rti.reset(x, u, seq.ref)
        elif seq.recentre(x) or rti.fails >= RESTART_AFTER:
            rti.reset(x, u, seq.ref)
        weights.update(seq)
        u_new = rti.step(x, seq.ref)
        rows.append((k * dt, x.copy(), u_new, seq.ref.x.copy(), seq.leg))
        u = u_new
        x = plant.step(x, u, dt)
        k += 1
        if progress:
            progress(seq.leg, k)
    t, xs, us, xr, lg = (np.array(v) for v in zip(*rows))
    legs = leg_results(seq, np.vstack([xs, x]), us, (ocp.u_min, ocp.u_max),
                       (ocp.du_min, ocp.du_max), k)
    return RouteRun(spec, dt, t, xs, us, xr, lg, legs)


def route_metrics(run: RouteRun) -> dict:
    """The metrics JSON's content: per leg and the route's."""
    return {"route": list(run.spec.legs), "dwell_s": run.spec.dwell, "complete": run.complete,
            "duration_s": float(run.t[-1] + run.dt) if len(run.t) else 0.0,
            "legs": [{"target": l.target, "t_start_s": l.t_start, "reached": l.reached,
                      "time_to_reach_s": None if l.t_reached is None else l.t_reached - l.t_start,
                      "t_end_s": l.t_end, "max_abs_u": l.max_abs_u, "max_abs_du": l.max_abs_du,
                      "within_bounds": l.within_bounds, "final_error": list(l.final_error)}
                     for l in run.legs]}

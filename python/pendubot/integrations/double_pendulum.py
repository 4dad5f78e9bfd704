"""Our generated C controller behind DFKI's controller interface (double_pendulum's
AbstractController: `init()`, `reset()`, `get_control_output(x, t)` -> [tau1, tau2]).

    from pendubot.integrations.double_pendulum import make_controller
    controller = make_controller(config="configs/dfki_pendubot.toml", generated="out/dfki")
    controller.init()
    u = controller.get_control_output(x, t)     # x = [q1, q2, dq1, dq2], theirs

Their convention in, ours inside: q1 from hanging (ours from the horizontal: q1 - pi/2),
q2 relative (the same), the state order [q, dq] (ours (q1, dq1, q2, dq2)). The torque
comes back as [tau1, 0.0]: the elbow is not actuated.

Sample time. Their simulator and their rigs call every dt (0.002 s on the leaderboards);
the controller steps at its own T (the configuration's [mpc] T): the first call, then
the first call at or after each multiple of T from it, runs one C step; the calls between
get the torque held (hold = "zoh", what the design assumes) or moved linearly from the
last torque to the new one over T (hold = "ramp": a smoother torque, their "torque
smoothness", for half a sample more of lag). A call whose t goes back, or comes more
than `gap` seconds after the last (their v3 benchmark switches the controller off while
it resets the pendulum), restarts the controller (pdb_reset) as at a fresh start.

What it measures. measure = "angles" (the default) steps pdb_step_angles on the two
angles only (the configured estimator makes the rates, as on the paper's rig: their
velocity noise does not reach it); "state" steps pdb_step on their full state.

Which controller. The configuration's controller.kind: "lmpc", the linear MPC's
pdb_step_angles / pdb_step (swing-up, catch, balancing, recovery); "nmpc", the NMPC of its
[nmpc] (the generated pdb_nmpc_* C) regulating to the task's equilibrium from any state,
on the same library's EKF or [nmpc.estimator]'s own (measure = "angles") or their state
(configs/dfki_nmpc.toml); with [nmpc] swing_up = "lmpc" the linear MPC's own step flies
each start until its first brake, the NMPC after it (configs/dfki_plan_nmpc.toml).

Without their package installed this class stands alone with the same methods; with
it, it is an AbstractController (their filter, friction and gravity compensation hooks
then apply as for any of their controllers; all off by default). One controller per
library per process: the C QP solver's workspace is static (pdb_controller.h).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pendubot_codegen.config import ConfigError

from .dfki import state_to_ours

try:   # their base class when their package is there; the same methods otherwise
    from double_pendulum.controller.abstract_controller import AbstractController as _Base
    HAVE_DOUBLE_PENDULUM = True
except ImportError:   # pragma: no cover - depends on the machine
    HAVE_DOUBLE_PENDULUM = False

    class _Base:
        """The part of their AbstractController a caller uses (init, reset, get_control_output)."""

        def init(self):
            self.init_()

        def reset(self):
            self.reset_()

        def get_control_output(self, x, t=None):
            return np.asarray(self.get_control_output_(x, t), dtype=float)

MEASURES = ("angles", "state")
HOLDS = ("zoh", "ramp")
#: a call this much (s) before a sample instant counts as at it (their t accumulates dt)
_T_TOL = 1e-9


class PendubotController(_Base):
    """The C controller (a CController or anything with step/step_angles/reset) at
    sample time T, driven at any caller rate; see the module docstring."""

    def __init__(self, c_controller, T: float, measure: str = "angles", hold: str = "zoh",
                 gap: float | None = None):
        if measure not in MEASURES:
            raise ConfigError(f"measure = {measure!r}: must be one of {', '.join(MEASURES)}")
        if hold not in HOLDS:
            raise ConfigError(f"hold = {hold!r}: must be one of {', '.join(HOLDS)}")
        if not (isinstance(T, (int, float)) and math.isfinite(T) and T > 0):
            raise ConfigError(f"T = {T!r}: must be a finite sample time > 0 s")
        gap = 2.5 * T if gap is None else gap
        if not (math.isfinite(gap) and gap > T):
            raise ConfigError(f"gap = {gap!r}: must be finite and > T = {T!r} s")
        if HAVE_DOUBLE_PENDULUM:   # pragma: no cover - depends on the machine
            super().__init__()
        self.c = c_controller
        self.T, self.measure, self.hold, self.gap = float(T), measure, hold, float(gap)
        self.last_result = None      # the last C step's result (mode, status, ...)
        self.steps = 0               # C steps since init / reset
        self.restarts = 0            # restarts on a gap or a time going back
        self._clear()

    def _clear(self) -> None:
        self._t0 = None              # the first call's t since the last (re)start
        self._k = 0                  # the next sample's index from _t0
        self._t_last = None
        self._u_from = 0.0           # ramp: from this torque ...
        self._u = 0.0                # ... to the last step's
        self._t_step = 0.0

    # their hooks ------------------------------------------------------------------
    def init_(self):
        self.c.reset()
        self.steps = self.restarts = 0
        self.last_result = None
        self._clear()

    def reset_(self):
        self.init_()

    def get_control_output_(self, x, t=None):
        """[tau1, 0.0] for their state x at time t (s); t = None: every call is a sample."""
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape != (4,):
            raise ValueError(f"x has shape {x.shape}: expected [q1, q2, dq1, dq2]")
        if t is None:
            return np.array([self._step(x), 0.0])
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"t = {t!r}: must be finite")
        if self._t_last is not None and (t < self._t_last - _T_TOL or t - self._t_last > self.gap):
            self.c.reset()           # a new run, or the caller stopped calling: start again
            self.restarts += 1
            self._clear()
        if self._t0 is None:
            self._t0 = t
        self._t_last = t
        if t >= self._t0 + self._k * self.T - _T_TOL:
            self._u_from = self._held(t)
            self._u, self._t_step = self._step(x), t
            # the next instant after t (a slow caller skips the ones it missed)
            self._k = int(math.floor((t - self._t0 + _T_TOL) / self.T)) + 1
        return np.array([self._held(t), 0.0])

    # ------------------------------------------------------------------------------
    def _held(self, t: float) -> float:
        if self.hold == "zoh" or self.steps <= 1:
            return self._u
        a = min(max((t - self._t_step) / self.T, 0.0), 1.0)
        return self._u_from + a * (self._u - self._u_from)

    def _step(self, x: np.ndarray) -> float:
        if self.measure == "angles":
            r = self.c.step_angles([x[0] - math.pi / 2, x[1]])
        else:
            r = self.c.step(state_to_ours(x))
        self.steps += 1
        self.last_result = r
        return float(r.u)


def make_controller(config, generated, measure: str = "angles", hold: str = "zoh",
                    gap: float | None = None, nmpc_lib=None,
                    supervisor: str | None = None) -> PendubotController:
    """The controller of `config` (a pendubot TOML) from the C generated in `generated`
    (`pendubot generate --config CONFIG --out DIR`), built there if needed (as `pendubot
    build --generated DIR`). The folder must hold this configuration's design (checked:
    a ConfigError names both otherwise).

    controller.kind = "lmpc": the linear MPC's pdb_step_angles / pdb_step. "nmpc": the
    NMPC of [nmpc] (its generated pdb_nmpc_* C) bringing the pendubot to the task's
    equilibrium from any state (nmpc/route_controller.regulator), its rates from the
    linear MPC library's estimator or [nmpc.estimator]'s own (measure = "angles") or their
    state; it runs every [nmpc] dt, the estimator every [mpc] T; with [nmpc] swing_up =
    "lmpc" the linear MPC flies each start until its first brake. nmpc_lib: that NMPC
    already built (the path of build_nmpc_for), else built beside the library.
    supervisor (controller.kind = "nmpc"): "c", the regulator's C (runtime_c/pdb_route.c,
    the folder's libpdb_route.so: estimator, leg logic and NMPC in one C step), "python",
    nmpc/route_controller.regulator on the C NMPC; None: "c" where the configuration has
    it (route_export.regulator_unsupported says why not)."""
    from pendubot.command_common import generated_lib
    from pendubot.cside.cbinding import CController
    from pendubot_codegen.config import load_config
    from pendubot_codegen.design import make_design

    generated = Path(generated)
    cfg = load_config(config)
    lib, have = generated_lib(make_design(cfg), generated)
    supervisor = choose_regulator(cfg, supervisor)
    if cfg.controller.kind == "nmpc":
        if supervisor == "c":
            from pendubot.cside.route_cbinding import c_regulator
            check_nmpc_interface(cfg)
            inner = c_regulator(lib.with_name("libpdb_route.so"), cfg.task.equilibrium, cfg.mpc.T,
                                lmpc=cfg.nmpc.swing_up == "lmpc")
        else:
            inner = _nmpc_regulator(cfg, lib, generated, nmpc_lib)
        return PendubotController(inner, cfg.mpc.T, measure, hold, gap)
    return PendubotController(CController(lib, have, generated), cfg.mpc.T, measure, hold, gap)


SUPERVISORS = ("c", "python")


def choose_regulator(cfg, supervisor: str | None) -> str | None:
    """make_controller's supervisor: for an NMPC configuration "c" or "python" (a ConfigError
    naming the value, or why the configuration has no C regulator); for a linear MPC's None
    (its supervisor is its C step: a value given is refused)."""
    from pendubot_codegen.route_export import regulator_unsupported
    if cfg.controller.kind != "nmpc":
        if supervisor is not None:
            raise ConfigError(f"supervisor = {supervisor!r}: for controller.kind = \"nmpc\" only "
                              "(the linear MPC's supervisor is its C step)")
        return None
    if supervisor is not None and supervisor not in SUPERVISORS:
        raise ConfigError(f"supervisor = {supervisor!r}: {' or '.join(SUPERVISORS)}")
    why = regulator_unsupported(cfg)
    if supervisor is None:
        return "python" if why else "c"
    if supervisor == "c" and why:
        raise ConfigError(f"supervisor = 'c': {why}")
    return supervisor


def check_nmpc_interface(cfg) -> None:
    """What the NMPC behind this interface refuses (a ConfigError naming the value); called
    before any worker starts, so a pool does not restart a failing worker for ever."""
    from pendubot.nmpc.route_controller import check_estimator
    check_estimator(cfg)   # (with swing_up = "lmpc" the linear MPC keeps its own, any kind)
    if cfg.nmpc.swing_up == "lmpc" and not cfg.recovery.enabled:
        raise ConfigError('nmpc.swing_up = "lmpc": behind this interface the NMPC takes over at '
                          "the linear MPC's first brake, which needs [recovery] enabled = true "
                          "(without it the linear MPC never brakes and the NMPC never flies)")


def build_nmpc_for(cfg, lib: Path, generated: Path) -> Path:
    """The NMPC of `generated` (controller.kind = "nmpc") built beside the linear MPC's
    library `lib`: the shared library's path. Under the build folder's lock (cside/build),
    as two processes on one folder would write the same objects; build it once, then
    hand the path to each process."""
    from pendubot.cside.build import _locked
    from pendubot.cside.nmpc_cbinding import load_generated
    from pendubot.nmpc.problem import ocp_from_config
    check_nmpc_interface(cfg)
    out = Path(lib).parent / "nmpc"
    with _locked(out):
        load_generated(ocp_from_config(cfg), generated, out)
    return out / "libpdb_nmpc.so"


def _nmpc_regulator(cfg, lib: Path, generated: Path, nmpc_lib=None):
    from pendubot.command_common import nmpc_estimator_lib
    from pendubot.cside.estimator_binding import CEstimator
    from pendubot.cside.nmpc_cbinding import CNmpcLib
    from pendubot.nmpc.problem import equilibrium_reference, ocp_from_config
    from pendubot.nmpc.route import CRti
    from pendubot.nmpc.route_controller import regulator
    from pendubot_codegen.nmpc_export import rows_per_stage
    if nmpc_lib is None:   # build_nmpc_for checks the configuration first
        nmpc_lib = build_nmpc_for(cfg, lib, generated)
    else:
        check_nmpc_interface(cfg)
    ocp = ocp_from_config(cfg)
    path = Path(nmpc_lib)
    ref = equilibrium_reference(cfg.task.equilibrium)
    rti = CRti(ocp, ref, lib=CNmpcLib(path, ocp.N, max(max(rows_per_stage(ocp)), 1)))
    bounds = (ocp.u_min, ocp.u_max, ocp.du_min, ocp.du_max)
    lmpc = None
    if cfg.nmpc.swing_up == "lmpc":   # its plan from rest and its balancing, until its first brake
        from pendubot.cside.cbinding import CController
        lmpc = CController(lib, generated=generated)
    return regulator(rti, cfg.task.equilibrium, cfg.mpc.T, ocp.dt,
                     CEstimator(nmpc_estimator_lib(cfg, lib, generated)), bounds,
                     hold=cfg.nmpc.hold_weights, spin=(cfg.nmpc.spin_rate, cfg.nmpc.spin_kd),
                     lmpc=lmpc, lost=cfg.nmpc.lost_weights, guess_rate=cfg.nmpc.guess_rate)

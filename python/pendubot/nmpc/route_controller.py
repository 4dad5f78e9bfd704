"""A route on a rig: the NMPC (the generated C, or the Python RTI) fed by an estimator
(runtime_c/pdb_estimator.c in a built library: the configuration's, the same EKF the linear
MPC's angle step runs, or with [nmpc.estimator] the NMPC's own), with the leg logic of
nmpc/route.py on the estimate. The regulator (regulator()) is the same controller on a
route of one leg, behind DFKI's interface; with a linear MPC (swing_up = "lmpc") it flies
that one's own angle step until its first brake (lmpc_until = "brake").

`RouteController` has the methods sim/rig.simulate_rig calls (reset, set_history,
step_angles, estimate, step), so a route runs on the campaign's simulated rigs: drawn
parameters, friction, offsets, encoder angles, delays, glitches. The estimator runs every
sample T of the configuration; the NMPC every dt / T samples (its [nmpc] interval), the
torque held in between, so its rate bound is per NMPC interval.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from pendubot_codegen.config import ConfigError

from pendubot.cside.estimator_binding import CEstimator

from pendubot.reference.supervisor import BRAKE

from .problem import equilibrium_reference
from .route import RESTART_AFTER, HoldSwitch, RouteSpec, Sequencer, wrapped_error

#: pdb_nmpc_status_t's PDB_NMPC_QP_BADARG: the QP's data not finite, the guess diverged
NMPC_QP_BADARG = 6
#: pdb_nmpc_status_t's 0 (ok) and the codes this adapter adds for its own cases: no state
#: (the torque ramped toward 0), the spin brake ([nmpc] spin_rate)
STATUS_OK, STATUS_NO_STATE, STATUS_SPIN = 0, 100, 101

#: the fraction of the route's tolerances the controller asks of its estimate before it calls a
#: leg reached: the campaign judges the truth against the whole tolerances, and at the edge the
#: estimate's own error decides (measured on route_rig.toml, 1000 runs, at 1.0: 282 routes whose
#: estimate was inside while the truth was 0.049-0.052 rad off in the settle window)
MARGIN = 0.8

#: RouteController's offset-free holding (its docstring says what each is and how it was
#: chosen): within DISTURBANCE rad of the reference the estimator's torque disturbance,
#: low-passed with D_TAU s and clipped to D_MAX N m, is taken off the NMPC's torque
DISTURBANCE, D_TAU, D_MAX = 0.6, 0.2, 0.1

@dataclass(frozen=True)
class RouteStep:
    """What simulate_rig records per sample: mode is the leg index."""
    u: float
    mode: int
    status: int
    iterations: int


def decimation(dt: float, T: float) -> int:
    """dt / T as a whole number of samples, or the error naming both."""
    r = dt / T
    n = int(round(r))
    if n < 1 or abs(r - n) > 1e-9 * max(1.0, r):
        raise ConfigError(f"nmpc.dt = {dt!r}: must be a whole number of the sample time "
                          f"mpc.T = {T!r} (the estimator runs every T)")
    return n


class RouteController:
    """The route's controller on a rig (see the module's docstring)."""

    def __init__(self, rti, spec: RouteSpec, T: float, dt: float, estimator: CEstimator | None,
                 bounds: tuple = (-math.inf, math.inf, -math.inf, math.inf),
                 disturbance: float = DISTURBANCE, d_tau: float = D_TAU, d_max: float = D_MAX,
                 lmpc=None, lmpc_leg: tuple | None = None, hold: tuple | None = None,
                 spin: tuple = (0.0, 0.0), restart_bad_guess: bool = False,
                 lmpc_until: str = "leg_end", lost: tuple | None = None,
                 guess_rate: float = 0.0):
        """bounds: (u_min, u_max, du_min, du_max) of the commanded torque (du per NMPC
        interval); disturbance: within this many rad of the reference (both angles) the
        EKF's torque-disturbance estimate is subtracted from the NMPC's torque (offset-free
        holding: the NMPC's model has no friction or offset of the rig's); 0: never. Not in
        the swings between: there the estimate takes up the model's and the delay's error
        (measured: with it everywhere, 0 of 20 routes on encoder angles reach up-up; on the
        same 300 rigs of route_rig.toml, 0.3 rad and 0.5 s: 85.7 %, 0.6 rad and 0.2 s: 90.7 %,
        0.6 and 0.1 s with 0.2 N m: 90.3 %, 1.0 rad and 0.2 s: 89.7 %).
        d_tau: the estimate low-passed with this time constant first, and d_max its most
        (N m): the raw estimate, fed back, takes up the unmodelled delay of the angles and
        rings at the top (measured: +-0.28 N m, a limit cycle).
        lmpc, lmpc_leg: the linear MPC's controller (cside/cbinding.CController, the same
        library the estimator is from) and the leg (start, target) it flies, swing-up and
        balancing, instead of the NMPC ([nmpc] swing_up = "lmpc"); the NMPC takes over at
        that leg's end from the estimate, the torque applied last its u_prev.
        hold: ([nmpc] hold_weights) the NMPC's stage weights (Q, R) from the first sample a
        leg's equilibrium is within the tolerances (by the estimate, with MARGIN) until the
        next leg starts, the transfer's (the ocp's) otherwise; None: the transfer's always.
        Measured on route_rig.toml (200 runs, u_tighten 0.1): the transfer's weights at the
        top leave a limit cycle of +-0.05 rad with a period of 2.5-3 s on the rigs whose
        arm is off the model (off_target); Q's angles 10 once there hold them.
        spin: ([nmpc] spin_rate, spin_kd) the arm braked while a rate of the state is above
        spin_rate, the NMPC cold after it; (0, 0): never. Measured on DFKI's v3 board (the
        first 30 runs, their state): 0.461 without, 0.702 at 30 rad/s and 1 N m s/rad.
        restart_bad_guess: a QP whose data is not finite (the guess diverged) restarts the
        RTI cold at the next sample instead of after RESTART_AFTER failures (a diverged
        guess gives no better QP the next sample). Measured on DFKI's v3 board (100 runs,
        configs/dfki_nmpc.toml): the mean 0.686 -> 0.713; the route campaigns keep the
        RESTART_AFTER rule (21 such samples in route_rig.toml's first 300 runs, not
        measured with it).
        lmpc_until: how long the linear MPC flies its leg. "leg_end" (a route's): to the
        leg's end, on this controller's estimate (its full-state step); "brake" (the
        regulator's, [nmpc] swing_up = "lmpc" behind DFKI's interface): from the run's start
        on its own angle step (its own estimator, [estimator]) until its first sample in
        brake mode (the plan lost, a fall, a state off the plan: PDB_MODE_BRAKE), the NMPC
        from that sample on (cold) until reset(); meanwhile this controller's estimator (the
        NMPC's, [nmpc.estimator]) follows the torques applied. Measured on DFKI's robustness
        board (722 runs): the plan then the NMPC 0.956, either alone 0.937 / 0.884.
        lost: ([nmpc] lost_weights, with lmpc_until "brake") the NMPC's stage weights (Q, R)
        from its take-over after the linear MPC flew at least one sample (its plan lost or its
        balancing fallen: the model is off) until reset(), which restores the ocp's; a start
        the linear MPC braked at once keeps the ocp's. None: never.
        guess_rate: ([nmpc] guess_rate) a sample whose RTI guess, after its QP, has a rate
        above this (rad/s) at any node restarts the RTI cold at the next NMPC sample (this
        sample's torque is the solved QP's); 0: never. A full Gauss-Newton step taken from a
        poor linearization (a cold guess at a fast state) can throw the guess's nodes to
        thousands of rad/s; the QPs linearized there then fail and their fallback replays the
        diverged plan's torques. Measured on DFKI's v3 board (configs/dfki_nmpc.toml, their
        first 20 runs): the mean 0.699 without, 0.722 at 60 rad/s (0.719 at 80, 0.716 at
        120)."""
        if lmpc_until not in ("leg_end", "brake"):
            raise ConfigError(f'lmpc_until = {lmpc_until!r}: must be "leg_end" or "brake"')
        self.lmpc_until = lmpc_until
        self.lost = lost
        self.lost_on = False    # the lost weights in the RTI (restored by reset)
        self.rti, self.spec, self.T = rti, spec, T
        self.lmpc, self.lmpc_leg = lmpc, lmpc_leg
        self.bounds, self.disturbance, self.d_max = bounds, disturbance, d_max
        self.d_a = math.exp(-T / d_tau) if d_tau > 0 else 0.0
        self.every = decimation(dt, T)
        self.hold = hold
        self.spin_rate, self.spin_kd = spin
        self.restart_bad_guess = restart_bad_guess
        self.guess_rate = guess_rate
        self.est = estimator
        self.reset()

    #: the counters a reset zeroes, summed over resets by totals()
    COUNTERS = ("restarts", "qp_failures", "no_state", "spins", "lmpc_samples", "lost_takeovers",
                "diverged_guesses")

    def totals(self) -> dict:
        """Each counter summed over every run since the controller was made (a benchmark's
        restarts reset it many times a run: the counters alone would keep the last span's)."""
        return {c: self._before.get(c, 0) + getattr(self, c) for c in self.COUNTERS}

    def reset(self) -> None:
        if hasattr(self, "seq"):   # not the first: keep what the counters had
            self._before = self.totals()
        else:
            self._before = {}
        sp = self.spec
        self.seq = Sequencer(dataclasses.replace(sp, tol_angle=MARGIN * sp.tol_angle,
                                                 tol_rate=MARGIN * sp.tol_rate), self.T)
        self.u, self.k, self.fresh = 0.0, 0, True
        self.u_nmpc = 0.0       # the NMPC's own torque (its model's), u_prev of its state
        self.d_f = 0.0          # the low-passed disturbance estimate
        self.restarts = 0       # cold RTI starts (RESTART_AFTER failures, a bad or diverged guess)
        self.qp_failures = 0    # NMPC samples whose QP failed (the fallback's torque)
        self.no_state = 0       # samples without a state (missing angles not bridged): ramped to 0
        self.spins = 0          # samples braked by the spin brake
        self.k0 = 0             # the sample the NMPC was (re)started at: its intervals' phase
        self.lmpc_on = False    # the linear MPC flying this leg (reset at its start)
        self.lmpc_done = False  # lmpc_until "brake": it braked, the NMPC's from there
        self.lmpc_samples = 0   # samples whose torque was the linear MPC's
        self.lost_takeovers = 0  # take-overs on the lost weights
        self.diverged_guesses = 0  # solved samples whose guess went past guess_rate (cold next)
        self._lost_due = False  # the next RTI reset takes the lost weights
        if self.lost_on:        # the RTI back to the ocp's weights for the next start
            o = self.rti.ocp
            self.rti.set_weights(o.Q, o.R, equilibrium_reference(self.spec.legs[0]))
            self.lost_on = False
        self.weights = HoldSwitch(self.rti, self.hold)
        self.weights.start(equilibrium_reference(self.spec.legs[0]))
        self.x_hat = np.full(4, math.nan)
        if self.est is not None:
            self.est.reset()

    def set_history(self, mode, u, u_prev) -> None:   # noqa: ARG002 (simulate_rig's API)
        self.u = self.u_nmpc = float(u)

    def done(self) -> bool:
        return self.seq.state != "running"

    def estimate(self) -> np.ndarray:
        return self.x_hat.copy()

    def step_angles(self, q) -> RouteStep:
        if self.est is None:
            raise ConfigError("the route's angle step needs the estimator's library")
        u_prev = self.u
        # (est.coulomb stays 0: a route's configuration has no [estimator] coulomb_width, and
        # the EKF's friction term would want the linear MPC's Coulomb estimate handed over)
        self.x_hat = self.est.measure(q, u_prev)
        if math.isfinite(self.est.d):
            self.d_f = self.d_a * self.d_f + (1.0 - self.d_a) * self.est.d
        # a route's leg: the linear MPC's full-state step on this estimate (the same EKF as
        # its angle step's), not its angle step: that one's estimator would have to start again
        # at each hand-over, or follow torques it did not choose (measured: a recovery that
        # began with its EKF reset threw the pendulum to 24 rad/s). The regulator's linear MPC
        # flies first, from the start: its own angle step, its own estimator (no hand-over back)
        if self.lmpc_until == "brake":
            step = lambda: self.lmpc.step_angles(q)      # noqa: E731 (its own estimator)
        else:
            step = lambda: self.lmpc.step(self.x_hat)    # noqa: E731
        r = self._control(self.x_hat, step)
        self.est.after_step(r.u, u_prev)
        return r

    def step(self, y) -> RouteStep:
        self.x_hat = np.asarray(y, float).copy()
        return self._control(self.x_hat, lambda: self.lmpc.step(y))

    @property
    def hold_switches(self) -> int:
        """Weight changes so far (transfer -> hold -> transfer ...)."""
        return self.weights.switches

    def _on_lmpc_leg(self) -> bool:
        lg = self.seq.legs[-1] if self.seq.legs else None
        if lg is None or self.lmpc is None or self.lmpc_leg is None or self.lmpc_done:
            return False
        start = self.spec.legs[len(self.seq.legs) - 1]
        return (start, lg.target) == tuple(self.lmpc_leg)

    def _control(self, x, lmpc_step) -> RouteStep:
        k, self.k = self.k, self.k + 1
        if not np.all(np.isfinite(x)) and not self.lmpc_on:
            return self._no_state()
        if np.all(np.isfinite(x)):
            self.seq.observe(k, x)
        # (the regulator's linear MPC holds on past the one leg's dwell: only its brake ends it)
        if (self.lmpc_until == "brake" or self.seq.state == "running") and self._on_lmpc_leg():
            if not self.lmpc_on:   # bumpless: its rate limit from the torque applied last
                self.lmpc.reset()
                self.lmpc.set_history(0, min(max(self.u, self.bounds[0]), self.bounds[1]))
                self.lmpc_on = True
            r = lmpc_step()
            if not (self.lmpc_until == "brake" and int(r.mode) == BRAKE):
                self.lmpc_samples += 1
                self.u = self.u_nmpc = float(r.u)
                return RouteStep(self.u, self.seq.leg, int(r.status), int(r.iterations))
            self.lmpc_done = True    # its brake's torque not applied: the NMPC from this sample
            self._lost_due = self.lost is not None and self.lmpc_samples > 0
        if self.lmpc_on:   # its leg ended: the NMPC from here, cold
            self.lmpc_on, self.fresh = False, True
        if not np.all(np.isfinite(x)):
            return self._no_state()
        if self.spin_rate > 0 and max(abs(x[1]), abs(x[3])) > self.spin_rate:
            self.spins += 1
            self.u = self.u_nmpc = self._within_bounds(-self.spin_kd * x[1])
            self.fresh = True
            return RouteStep(self.u, self.seq.leg, STATUS_SPIN, 0)
        status = STATUS_OK
        if (k - self.k0) % self.every == 0 or self.fresh:
            ref = self.seq.ref
            if self.seq.recentre(x):
                ref, self.fresh = self.seq.ref, True
            self.weights.update(self.seq)
            bad_guess = self.restart_bad_guess and self.rti.fails and \
                getattr(self.rti, "status", STATUS_OK) == NMPC_QP_BADARG
            if self.rti.fails >= RESTART_AFTER or bad_guess:
                self.fresh = True
                self.restarts += 1
            if self.fresh:   # u_prev within the NMPC's bounds (the linear MPC's may be wider)
                lo, hi = self.bounds[0], self.bounds[1]
                self.u_nmpc = min(max(self.u_nmpc, lo), hi)
                self.rti.reset(x, self.u_nmpc, ref)
                self.fresh, self.k0 = False, k
                if self._lost_due:   # (the weights stay through later restarts until reset())
                    self.rti.set_weights(*self.lost, ref)
                    self._lost_due, self.lost_on = False, True
                    self.lost_takeovers += 1
            u = self.rti.step(x, ref)
            status = getattr(self.rti, "status", STATUS_OK)
            if self.rti.fails:
                self.qp_failures += 1
            elif self.guess_rate > 0 and self.rti.guess_rate_max() > self.guess_rate:
                self.diverged_guesses += 1
                self.restarts += 1
                self.fresh = True
            if math.isfinite(u):
                self.u_nmpc = float(u)
                e = wrapped_error(x, ref.x)
                near = max(abs(e[0]), abs(e[2])) < self.disturbance
                d = min(max(self.d_f, -self.d_max), self.d_max) if near else 0.0
                self.u = self._within_bounds(self.u_nmpc - d)
        return RouteStep(self.u, self.seq.leg, status, 0)

    def _within_bounds(self, u: float) -> float:
        """u within the torque bounds and the rate bounds from the torque applied last."""
        lo, hi, dlo, dhi = self.bounds
        return min(max(min(max(u, self.u + dlo), self.u + dhi), lo), hi)

    def _no_state(self) -> RouteStep:
        """No state (the estimator's ramp, or NaN given): the torque toward 0 at the rate
        bound, as the linear MPC's PDB_ERR_NONFINITE ramp, and the NMPC cold when a state
        comes back (its guess is of a state long gone; holding the last torque of a swing
        drives the rig on blind)."""
        self.no_state += 1
        self.u = self.u_nmpc = self._within_bounds(0.0)
        self.fresh = True
        return RouteStep(self.u, self.seq.leg, STATUS_NO_STATE, 0)


def check_estimator(cfg) -> None:
    """The estimator an NMPC runs on (its routes' and the regulator's: [nmpc.estimator]'s
    when it has one, else [estimator]'s): the kf's filter runs in the linear MPC's balancing
    mode only; a ConfigError naming the key it comes from."""
    from pendubot_codegen.config import nmpc_estimator_config
    own = nmpc_estimator_config(cfg)
    if (own or cfg).estimator.kind == "kf":
        key = ("nmpc.estimator.kind" if own is not None and "kind" in cfg.nmpc.estimator.as_dict()
               else "estimator.kind")
        raise ConfigError(f'{key} = "kf": its filter runs in the linear MPC\'s balancing '
                          'mode only, which the NMPC does not have: "ekf", "mhe" or "difference"')


#: the one leg's dwell and timeout of a regulator (RouteSpec's largest): the leg logic only
#: places and moves the reference and switches the weights; the NMPC holds on after either
REGULATOR_DWELL, REGULATOR_TIMEOUT = 600.0, 3600.0


def regulator(rti, target: str, T: float, dt: float, estimator: CEstimator | None,
              bounds: tuple, hold: tuple | None = None, spin: tuple = (0.0, 0.0),
              lmpc=None, lost: tuple | None = None, guess_rate: float = 0.0) -> RouteController:
    """The NMPC bringing the pendubot to the equilibrium `target` from any state and
    holding it for as long as it is called (DFKI's interface, their random resets): a
    RouteController on a route of one leg, from `target` to itself (its weights start as
    the transfer's for that reference). Its leg logic sets the reference at the turns
    nearest the first state it gets (a multi-turn encoder's 20 rad are not 3 turns to
    unwind), moves it by whole turns after a spin (Sequencer.recentre, which restarts the
    RTI cold), restarts the RTI after RESTART_AFTER failed QPs or at once on a diverged
    guess (restart_bad_guess), brakes a spin (`spin`),
    and switches to the hold weights once the equilibrium is reached, keeping them until
    reset() (a fall without a restart is flown on them). When the leg's dwell (or
    timeout) is over the route ends, but the NMPC goes on holding that reference; reset()
    starts over from the next state.
    lmpc: the linear MPC's controller ([nmpc] swing_up = "lmpc"): it flies each start (its
    plan from rest, its balancing) until its first brake, the NMPC from there until reset()
    (RouteController's lmpc_until = "brake"), on the `lost` weights after a flight;
    guess_rate: RouteController's (a diverged guess restarts the RTI cold)."""
    spec = RouteSpec((target, target), dwell=REGULATOR_DWELL, leg_timeout=REGULATOR_TIMEOUT)
    return RouteController(rti, spec, T, dt, estimator, bounds, hold=hold, spin=spin,
                           restart_bad_guess=True, lmpc=lmpc,
                           lmpc_leg=(target, target) if lmpc is not None else None,
                           lmpc_until="brake", lost=lost, guess_rate=guess_rate)

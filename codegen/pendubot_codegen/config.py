"""Load and validate the one TOML file that describes a pendubot and its controller.

Every section is a frozen dataclass; the loader checks unknown keys, types and
physical sense, and raises :class:`ConfigError` with one line naming the key and
the bad value. Nothing downstream re-checks these facts.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import typing
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from .task import DEFAULT as DEFAULT_EQUILIBRIUM, EQUILIBRIA, START, pendulum_up

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or not physical."""


def fixed_numbers(n: int, what: str, name: str, module: str = __name__):
    """A TOML list of exactly n finite numbers as its own type (errors say what it holds).
    `name` and `module` say where the type is bound: pickle (and so Dask) finds it there."""

    @dataclass(frozen=True)
    class Numbers:
        v: tuple

        @classmethod
        def from_toml(cls, value, key: str):
            if (not isinstance(value, list) or len(value) != n
                    or any(isinstance(v, bool) or not isinstance(v, (int, float))
                           or not math.isfinite(v) for v in value)):
                raise ConfigError(f"{key} = {value!r}: must be {n} finite numbers ({what})")
            return cls(tuple(float(v) for v in value))
    Numbers.__name__ = Numbers.__qualname__ = name
    Numbers.__module__ = module
    return Numbers


StateNumbers = fixed_numbers(4, "q1, dq1, q2, dq2", "StateNumbers")
AngleNumbers = fixed_numbers(2, "q1, q2", "AngleNumbers")


@dataclass(frozen=True)
class Plant:
    """Table 1 of the paper and gravity."""
    m1: float
    l1: float
    lc1: float
    I1: float
    b1: float
    m2: float
    l2: float
    lc2: float
    I2: float
    b2: float
    g: float = 9.81

    def scaled(self, factor: float) -> "Plant":
        """The same plant with masses, lengths and inertias multiplied by `factor`
        (friction and gravity kept): a model-mismatch case for robustness tests."""
        names = ("m1", "l1", "lc1", "I1", "m2", "l2", "lc2", "I2")
        return dataclasses.replace(self, **{n: getattr(self, n) * factor for n in names})


@dataclass(frozen=True)
class Integral:
    enabled: bool = True
    weight: float = 0.002
    limit: float = 100.0


@dataclass(frozen=True)
class TerminalSet:
    method: str = "ellipsoid"
    polygon_sides_max: int = 64


@dataclass(frozen=True)
class Mpc:
    T: float
    N: int
    Q: tuple
    r: float
    u_min: float
    u_max: float
    du_min: float
    du_max: float
    junction_rate_row: bool = True
    integral: Integral = field(default_factory=Integral)
    terminal_set: TerminalSet = field(default_factory=TerminalSet)

    @property
    def Q_array(self) -> np.ndarray:
        return np.array(self.Q, dtype=float)


@dataclass(frozen=True)
class PlanRung:
    """One alternate plan of the ladder (swingup.plan.alternates): the main plan's
    problem with another pendulum friction and torque and rate fractions."""
    pendulum_friction: float
    torque: float
    rate: float


@dataclass(frozen=True)
class PlanLadder:
    """swingup.plan.alternates: plans for other pendulum frictions than the main plan's,
    in ascending order of it; with the main plan in its place, the ladder that a swing-up
    climbs when it falls short and descends when it goes over (plan.py)."""
    rungs: tuple = ()

    @classmethod
    def from_toml(cls, value, key: str):
        form = ("a list of tables {pendulum_friction = N m s, torque = fraction, "
                "rate = fraction}")
        if not isinstance(value, list):
            raise ConfigError(f"{key} = {value!r}: must be {form}")
        # each table as any section is read (unknown and missing keys, types; _build)
        return cls(tuple(_build(PlanRung, item, f"{key}[{i}].") for i, item in enumerate(value)))


@dataclass(frozen=True)
class Plan:
    """The planned swing-up (swingup.plan.enabled): a torque sequence from hanging at
    rest to the mid equilibrium, optimized offline on the model (IPOPT, with
    pendulum_friction for the pendulum's viscous friction), tracked by a time-varying
    LQ (weights q, r; the balancing P at the end). It starts in the start box
    (|q1 - q1*|, |q2| < start_angle; |dq1|, |dq2| < start_rate) and leaves, for the
    energy law, when the state is more than abort rad (q1 or q2) off the plan or the
    plan has ended without a catch."""
    enabled: bool = False
    duration: float = 1.5           # s: the plan's length, or the shortest tried
    duration_max: float = 3.0       # s: when none exists within duration, 0.5 s longer up to this
    torque: float = 0.7             # the plan's torque: this fraction of the bounds
    rate: float = 0.5               # and of the rate bounds
    arm_range: float = 1.0          # rad: |q1 - q1*| along the plan
    pendulum_friction: float = 0.0  # N m s: the plan's b2 (the middle of what a rig may have)
    q: StateNumbers = StateNumbers((10.0, 0.1, 10.0, 0.1))  # diagonal tracking weights
    r: float = 1.0
    start_angle: float = 0.3
    start_rate: float = 2.0
    abort: float = 0.8
    substeps: int = 4               # RK4 steps per sample of the plan's model
    # the weight of both rates' squares in the plan's cost, beside the torque's (0: the arm's
    # alone, at arm_rate_weight): a slower, less whirling swing-up (the DFKI simulation
    # board's velocity cost). Not written to design.json at 0 (contract.py)
    velocity_weight: float = 0.0
    # the weights of the torque's changes and of the arm's rate in the plan's cost (the
    # torque's own is 1): a smoother torque, a calmer arm. Not written to design.json at
    # these defaults (contract.py)
    du_weight: float = 10.0
    arm_rate_weight: float = 0.01
    # plans for other pendulum frictions, each with its own torque and rate fractions, in
    # ascending order of friction (the ladder: plan.py). Empty: the main plan alone.
    # Not written to design.json when empty (contract.py)
    alternates: PlanLadder = PlanLadder()
    # the ladder's step (plan.py): a swing-up that leaves its plan with the pendulum's energy
    # (eq. 10) below the upright's plus this counts as short (the next try climbs), at or
    # above as over (it steps down). Not written to design.json at 0 (contract.py)
    climb_margin: float = 0.0


@dataclass(frozen=True)
class SwingUp:
    k_s: float = 1.4
    u_sat: float = 1.0
    energy: str = "physical"
    geometry: str = "relative"
    arm_limit: float = 1.2
    arm_gain: float = 2.0
    arm_kp: float = 0.0
    arm_kd: float = 0.0
    energy_target: float = 0.0
    # "paper": eqs. (9)-(11) as above; "regulated": the same energy feedback with an
    # adaptive surplus (see python/pendubot/reference/swingup.py) and a centring
    # that yields to the pumping
    law: str = "paper"
    k_pump: float = 0.0           # "regulated": the gain while E < E_ref (0: k_s), k_s above
    surplus_step: float = 0.0     # J added to / taken from the surplus at each event
    surplus_min: float = 0.0      # the surplus over energy_target stays in [min, max] (J)
    surplus_max: float = 0.0
    surplus_gain: float = 0.0     # and + surplus_gain x the energy missing at that turning point
    surplus_window: float = 1.5707963267948966  # turning points counted: |deflection| below this
    centring_yield: bool = False  # centring scaled by (1 - |pump| / u_sat)
    approach: float = 0.0         # "regulated": within this of upright (rad), no pump: an arm
    approach_kp: float = 0.0      # PD -approach_kp phi - approach_kd dq1 readies the catch
    approach_kd: float = 0.0
    plan: Plan = field(default_factory=Plan)


@dataclass(frozen=True)
class Switching:
    enter_q1: float = 0.6
    enter_pendulum: float = 0.25
    enter_dpendulum: float = 6.0
    enter_cost: float = 0.0
    exit_q1: float = 1.2
    exit_pendulum: float = 0.6
    exit_dpendulum: float = 12.0
    # predictive catch check: before a hand-over, catch_steps samples of the nominal
    # model (RK4, catch_substeps per sample) under the saturated LQ law must stay in
    # the exit box and end with x'Px below catch_cost (0 steps: no check), with only
    # catch_torque of the torque bounds (the rest is a reserve for model error)
    catch_steps: int = 0
    catch_substeps: int = 2
    catch_cost: float = 0.0
    catch_torque: float = 1.0     # the prediction's torque bounds: this fraction of mpc's
    catch_box: float = 1.0        # the prediction must stay in this fraction of the exit box


@dataclass(frozen=True)
class Recovery:
    """The way back to balancing from any state (the supervisor's brake mode).

    The energy law of [swingup] may run for energy_time s without a catch (from a
    fall, a plan that the rig did not follow, or a start anywhere); when that runs
    out, or the pendulum's energy (eq. 10) exceeds the law's aim by brake_energy (it
    spins), the brake takes over: u = -brake_kp (q1 - q1_rest) - brake_kd dq1 within
    the torque and rate bounds, the arm brought toward hanging while the arm's
    friction and the brake drain the energy, until the state is in the rest box
    about hanging (|q1 - q1_rest|, |q2 - q2_rest| < rest_angle, |dq1|, |dq2| <
    rest_rate). From there the swing-up starts from its known phase: the plan (which
    starts in its start box, which holds the rest box), or the energy law with a
    fresh energy_time. Off: the supervisor of Section 4.3 as before."""
    enabled: bool = False
    energy_time: float = 1.5      # s
    brake_energy: float = 0.3     # J above the energy law's aim
    brake_kp: float = 0.2         # N m / rad
    brake_kd: float = 0.05        # N m s / rad
    rest_angle: float = 0.3       # rad
    rest_rate: float = 2.0        # rad/s

    def energy_steps(self, T: float) -> int:
        """Samples of T the energy law may run without a catch before the brake (as every
        duration here: floor(t / T + 0.5))."""
        return int(math.floor(self.energy_time / T + 0.5))


@dataclass(frozen=True)
class Solver:
    """The balancing QP's solver. backend "daqp": a dual active-set method, exact
    (primal_tol is its feasibility tolerance); "osqp": ADMM, with the eps_*, rho,
    sigma, alpha, scaling and check_termination settings; "riccati": an interior-point
    method on the stage form with an exact active-set polish (docs/qp_riccati.md).
    max_iter caps each."""
    backend: str = "daqp"
    primal_tol: float = 1e-10
    warm_start: str = "keep"      # DAQP: "keep" the last working set, or "shift" it by one sample
    eps_abs: float = 1e-7
    eps_rel: float = 1e-7
    max_iter: int = 4000
    rho: float = 1.0
    sigma: float = 1e-6
    alpha: float = 1.6
    scaling: int = 10
    check_termination: int = 5


@dataclass(frozen=True)
class Simulation:
    duration: float = 10.0
    substeps: int = 20
    touch_dq2: float = 0.5
    touch_q2: float = 0.0




#: The largest [estimator] delay, samples: runtime_c/pdb_estimator.h's PDB_EST_DELAY_MAX
#: (the ring of the torques applied since the measured instant).
ESTIMATOR_DELAY_MAX = 4


@dataclass(frozen=True)
class Estimator:
    """What the angle step (pdb_step_angles) makes of the two measured angles.

    kind "difference": rates by backward difference of the angles; "kf": that in
    swing-up, a steady-state Kalman filter on the linearized model (eqs. 7-8) in
    balancing; "ekf": an extended Kalman filter on the CasADi model in both modes.
    delay: samples between the angles' instant and the step that receives them, an
    integer from 0 to ESTIMATOR_DELAY_MAX (4; runtime_c/pdb_estimator.h's
    PDB_EST_DELAY_MAX, the length of the ring of past torques). The filters (ekf; kf
    while it filters) update at the delayed instant and predict through the delay with
    the torques applied since; the difference estimate is that of the measured instant.
    The full-state step is unchanged."""
    kind: str = "ekf"
    delay: int = 0
    substeps: int = 2                                 # RK4 steps of the EKF's model per sample
    process_noise: StateNumbers = StateNumbers((1e-6, 3e-2, 1e-6, 3e-2))  # std per sample
    angle_noise: AngleNumbers = AngleNumbers((2.3e-4, 2.3e-4))  # std of the measured q1, q2, rad
    # ekf: > 0 adds a torque disturbance state d (the model steps with u + d; a random
    # walk of this std per sample, N m), so friction, an offset and the model's error
    # do not bias the estimate; 0: no such state
    disturbance_noise: float = 0.0
    disturbance_initial: float = 0.05                 # N m: d's initial std
    # The plausibility gate: an angle pair that no physical motion explains (an angle
    # non-finite, beyond +-angle_range, or, per angle, farther from the estimator's
    # expectation than gate_rate x mpc.T + gate_margin) is a missing sample: the
    # estimator predicts through it and the controller runs on the prediction; more
    # than gate_max_missing in a row: the non-finite state's ramp (PDB_ERR_NONFINITE).
    # false: no gate (a non-finite pair is PDB_ERR_NONFINITE at once, as before).
    gate: bool = True
    gate_rate: AngleNumbers = AngleNumbers((30.0, 30.0))   # rad/s, arm and pendulum
    gate_margin: float = 0.1                          # rad
    gate_max_missing: int = 10                        # samples bridged on the prediction
    angle_range: float = 1e6                          # rad: |q| beyond it is no reading
    # kind "mhe" (docs/estimator.md#the-moving-horizon-estimator-kind--mhe): the window's
    # intervals, Gauss-Newton iterations a sample, and the Huber threshold of the rates'
    # process noise residuals in their stds (0: plain least squares). Not written to
    # design.json at these defaults (contract.config_dict), so other kinds keep their hash.
    mhe_window: int = 20
    mhe_iterations: int = 1
    mhe_huber: float = 10.0
    # ekf: > 0 steps the model with the arm's Coulomb friction, c tanh(dq1 / coulomb_width)
    # (rad/s) at the compensation's current estimate c ([compensation] coulomb1, coulomb_gain),
    # so that the rates follow a reversal at once instead of waiting for d; 0: not modelled.
    # Read by the ekf with a Coulomb friction in [compensation] only (estimator.coulomb_width()
    # there: the other kinds, or no friction to take c from, leave it out). Written to
    # design.json only where it acts (contract.config_dict): other designs keep their hash.
    coulomb_width: float = 0.0
    # ekf: how that friction is stepped. "smooth": c tanh(dq1 / coulomb_width) held over the
    # sample; "stick": velocity stepping (the friction over the sample stops the arm when
    # at most c can, else it is c against the rate; coulomb_width then 0), which the smooth
    # sign cannot be steep enough for (docs/estimator.md). Written to design.json only where
    # "stick" acts (contract.config_dict): other designs keep their hash.
    coulomb_model: str = "smooth"


#: [estimator] keys of the MHE only: design.json holds them when not at their defaults
MHE_KEYS = ("mhe_window", "mhe_iterations", "mhe_huber")
#: the largest MHE window (intervals): runtime_c/pdb_mhe.h's PDB_MHE_WINDOW_MAX
MHE_WINDOW_MAX = 50


@dataclass(frozen=True)
class Compensation:
    """Friction and offset compensation while balancing, added to the MPC's torque.

    observer_tau > 0: a disturbance observer. Each balancing step, the torque that
    explains what the linearized model (eqs. 7-8) did not predict of the state since
    the last step, r = Bd'(x_k - Ad x_k-1 - Bd u_k-1) / Bd'Bd (deviations), is low-passed
    with time constant observer_tau and subtracted: an actuator offset and the model's
    error at the equilibrium act where the motor does, so the observer can cancel them.
    Each instant value and the estimate are clipped to +-observer_limit; the estimate
    starts from 0 at each hand-over.

    The arm's Coulomb friction: a feedforward c tanh(u_lq / coulomb_intent) in the
    direction the balancing law asks the arm to go (u_lq = K x, the unconstrained
    law, low-passed with coulomb_intent_tau against an estimator's noise), which breaks
    the arm away before the state has moved, where a feedforward on
    the measured rate waits for motion and lets the integrator hunt. c starts at
    coulomb1 and, with coulomb_gain > 0, is estimated from the same residual as a
    joint least-mean-squares fit r = a - c tanh(dq1 / coulomb_width) (a its own offset,
    with the observer's gain), clipped to [0, coulomb_max]; the estimate is the rig's,
    so it is kept across hand-overs and starts again from coulomb1 at a reset."""
    observer_tau: float = 0.0     # s (0: no observer)
    observer_limit: float = 0.2   # N m
    coulomb1: float = 0.0         # N m: the configured friction (the estimate's start)
    coulomb_gain: float = 0.0     # the estimate's step (0: c stays coulomb1)
    coulomb_max: float = 0.1      # N m
    coulomb_width: float = 0.02   # rad/s: the rate's smooth sign the fit regresses on
    coulomb_intent: float = 0.01  # N m: the smooth sign of the law's torque
    coulomb_intent_tau: float = 0.0   # s: the law's torque low-passed first (0: not)


@dataclass(frozen=True)
class Controller:
    """Which balancing controller the configuration asks for. "lmpc": the linear MPC of
    the paper ([mpc], generated as C; the default). "nmpc": the nonlinear MPC of [nmpc]
    (issue 20, docs/nmpc_c.md): `pendubot generate` writes its C (pdb_nmpc_*) beside the
    linear MPC's, whose estimator and swing-up it runs with; simulate, verify, bench and pil
    take it along a route."""
    kind: str = "lmpc"


@dataclass(frozen=True)
class TerminalWeight:
    """[nmpc] terminal: "dare" (the DARE's P at the reference, of the OCP's own discrete
    map) or a 4 x 4 symmetric positive semi-definite matrix (state order q1, dq1, q2, dq2)."""
    v: object

    @classmethod
    def from_toml(cls, value, key: str):
        if value == "dare":
            return cls("dare")
        if (isinstance(value, list) and len(value) == 4
                and all(isinstance(r, list) and len(r) == 4 for r in value)
                and all(not isinstance(e, bool) and isinstance(e, (int, float))
                        and math.isfinite(e) for r in value for e in r)):
            return cls(tuple(tuple(float(e) for e in r) for r in value))
        raise ConfigError(f'{key} = {value!r}: must be "dare" or a 4 x 4 matrix of finite '
                          "numbers (state order q1, dq1, q2, dq2)")

    @property
    def is_dare(self) -> bool:
        return self.v == "dare"


@dataclass(frozen=True)
class EstimatorOverrides:
    """[nmpc.estimator]: [estimator] keys the NMPC's own estimator takes instead of the
    linear MPC's (the rest are [estimator]'s), as (key, value) pairs in the file's order;
    empty: the NMPC runs on the linear MPC's estimator. With them `pendubot generate`
    writes a second estimator (NMPC_ESTIMATOR_DIR, nmpc_estimator_config) and the NMPC runs
    on it, while the linear MPC's angle step keeps its own (their boards measured the two
    apart: docs/dfki.md)."""
    v: tuple = ()

    @classmethod
    def from_toml(cls, value, key: str):
        if not isinstance(value, dict):
            raise ConfigError(f"{key} = {value!r}: must be a table of [estimator] keys")
        hints = typing.get_type_hints(Estimator)
        known = [f.name for f in dataclasses.fields(Estimator)]
        items = []
        for k, v in value.items():
            if k not in known:
                raise ConfigError(f"{key}.{k}: unknown key (the [estimator] keys: {', '.join(known)})")
            items.append((k, _convert(hints[k], v, f"{key}.{k}")))
        return cls(tuple(items))

    def as_dict(self) -> dict:
        return dict(self.v)


#: the folder, inside a generated folder, of the NMPC's own estimator ([nmpc.estimator]):
#: a generated folder of its own (nmpc_estimator_config's design), built as any other
NMPC_ESTIMATOR_DIR = "nmpc_estimator"


#: [nmpc] x_min / x_max entries at or beyond this magnitude: that side has no bound
NMPC_NO_BOUND = 1e6


@dataclass(frozen=True)
class Nmpc:
    """The nonlinear MPC (controller.kind = "nmpc"; docs/nmpc.md): multiple shooting on the
    CasADi model over N intervals of dt (0: mpc.T), each integrated by `substeps` RK4
    steps with the torque held; stage cost (x - x_ref)' Q (x - x_ref) + R (u - u_ref)^2,
    terminal cost (x_N - x_ref)' P (x_N - x_ref) with P from `terminal`; u_min <= u <= u_max
    and du_min <= u_k - u_k-1 <= du_max (0: [mpc]'s bound), the previous torque the last
    applied; x_min <= x_k <= x_max for k = 1..N (entries at or beyond 1e6 in magnitude: no
    bound; hard constraints). Solved by an SQP real-time iteration (Gauss-Newton, one QP a
    sample) with the QP by `qp_solver`: "riccati" (a primal-dual interior-point method on
    the stages, O(N)) or "daqp" (the condensed dense QP into DAQP), to qp_tol within
    qp_max_iter iterations."""
    N: int = 50
    dt: float = 0.0                # s (0: mpc.T)
    substeps: int = 1
    Q: tuple = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0),
                (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 0.1))
    R: float = 10.0
    terminal: TerminalWeight = TerminalWeight("dare")
    u_min: float = 0.0             # N m (0: mpc.u_min)
    u_max: float = 0.0             # N m (0: mpc.u_max)
    du_min: float = 0.0            # N m per sample (0: mpc.du_min)
    du_max: float = 0.0            # N m per sample (0: mpc.du_max)
    x_min: StateNumbers = StateNumbers((-NMPC_NO_BOUND,) * 4)
    x_max: StateNumbers = StateNumbers((NMPC_NO_BOUND,) * 4)
    qp_solver: str = "riccati"
    qp_tol: float = 1e-10
    qp_max_iter: int = 50
    # the IPM's cold-start multipliers, as a fraction of the QP's largest gradient g:
    # lam = max(1, qp_lam_scale g) / t (0: lam = 1). A QP's multipliers scale with its cost: from
    # lam = 1 a cold QP with gradients of 1e5 (a reset half a turn from the reference under
    # large angle weights) spent 150 iterations at steps of 1e-4 (nmpc/riccati_ipm.py)
    qp_lam_scale: float = 0.0
    # the feedback on a measurement: "qp", the prepared QP solved for the measured state
    # (Diehl's RTI); "tangent", the advanced step: the QP solved in the preparation for the
    # state the model predicts, the measurement's deviation from it then taken to first order
    # by that QP's last Riccati gains, so the measurement-to-torque work has no QP in it
    # (runtime_c/pdb_nmpc.h; qp_solver "riccati" only)
    feedback: str = "qp"
    # QPs a sample: 1, the real-time iteration (one Gauss-Newton step a sample); K > 1, each
    # preparation takes K - 1 full steps at its z_0 first (runtime_c/pdb_nmpc.h), so the
    # NLP is nearly solved there, at about K times the preparation's cost (not the feedback's)
    sqp_iterations: int = 1
    # who flies a route's leg from hanging (down-down) to the task's equilibrium: "nmpc",
    # or "lmpc": the linear MPC's swing-up and balancing (the generated C of [mpc] and
    # [swingup]), the NMPC taking over at the leg's end (nmpc/route_controller.py)
    swing_up: str = "nmpc"
    # the plan's margin: N m off both torque bounds at stages 1..N-1, ramped in at the rate
    # bound (min(u_tighten, k min(-du_min, du_max)); the applied u_0 keeps
    # the whole range), so a plan made on the model leaves the feedback room on a rig the
    # model does not match; 0: none
    u_tighten: float = 0.0
    # a route's weights once a leg's equilibrium is reached, until the next leg starts
    # (the NMPC's pdb_nmpc_set_weights, the terminal weight the DARE's for them): the
    # transfer wants Q, R, holding a stiffer law; hold_Q empty and hold_R 0: Q and R
    hold_Q: tuple = ()
    hold_R: float = 0.0
    # a brake for a spin (the routes' and the regulator's controller, nmpc/route_controller.py):
    # while either rate of the state is above spin_rate (rad/s) the arm is braked,
    # u = -spin_kd dq1 within the torque and rate bounds, and the NMPC starts cold after it;
    # from a fast spin a 1 s horizon finds no way back and its QPs fail; 0: no brake
    spin_rate: float = 0.0
    spin_kd: float = 0.0           # N m s/rad
    # a diverged guess (the regulator's and the routes' controller): a sample whose RTI guess
    # has a rate above guess_rate (rad/s) at any node restarts the RTI cold at the next sample;
    # a full Gauss-Newton step from a poor linearization can throw the guess's nodes to
    # thousands of rad/s, where the next QPs fail and their fallback replays that plan; 0: never
    guess_rate: float = 0.0
    # the regulator's (DFKI's interface) with swing_up = "lmpc": the NMPC's stage weights from
    # its take-over after the linear MPC flew (its plan lost or its balancing fallen: the model
    # is off, and a gentler law brings more such pendulums up) until the next restart; a start
    # the linear MPC braked at once keeps Q, R. lost_Q empty and lost_R 0: Q and R
    lost_Q: tuple = ()
    lost_R: float = 0.0
    # the NMPC's own estimator: [estimator] keys that replace the linear MPC's for it
    # (EstimatorOverrides); empty: the linear MPC's estimator
    estimator: EstimatorOverrides = EstimatorOverrides()

    @property
    def Q_array(self) -> np.ndarray:
        """Q made exactly symmetric (the check allows 1e-12 of rounding; the C's
        pdb_nmpc_set_weights asks for equality)."""
        M = np.array(self.Q, dtype=float)
        return (M + M.T) / 2

    def _pair(self, Q, R) -> tuple | None:
        """(Q symmetrized, R) of another weight pair, each absent entry this table's own;
        None when both are absent."""
        if not Q and R == 0:
            return None
        if Q:
            M = np.array(Q, float)
            Q = (M + M.T) / 2
        else:
            Q = self.Q_array
        return Q, (R or self.R)

    @property
    def hold_weights(self) -> tuple | None:
        """(Q, R) for holding, or None when they are the transfer's (no switch)."""
        return self._pair(self.hold_Q, self.hold_R)

    @property
    def lost_weights(self) -> tuple | None:
        """(Q, R) after a flown linear MPC lost its pendulum, or None (Q and R throughout)."""
        return self._pair(self.lost_Q, self.lost_R)

    def resolved(self, mpc: "Mpc") -> "Nmpc":
        """This table with its 0 entries (dt and the bounds) taken from [mpc]."""
        pick = {name: getattr(mpc, "T" if name == "dt" else name)
                for name in ("dt", "u_min", "u_max", "du_min", "du_max") if getattr(self, name) == 0}
        return dataclasses.replace(self, **pick)


@dataclass(frozen=True)
class Task:
    """What the controller is for: the equilibrium (Fig. 2, pendubot_codegen.task) that
    the swing-up goes to from hanging and the MPC balances. x_ref, u_ref = 0 and what
    the runtime needs of it are computed from its state (task.py), not its name."""
    equilibrium: str = DEFAULT_EQUILIBRIUM


@dataclass(frozen=True)
class Config:
    plant: Plant
    mpc: Mpc
    task: Task = field(default_factory=Task)
    swingup: SwingUp = field(default_factory=SwingUp)
    switching: Switching = field(default_factory=Switching)
    recovery: Recovery = field(default_factory=Recovery)
    solver: Solver = field(default_factory=Solver)
    simulation: Simulation = field(default_factory=Simulation)
    estimator: Estimator = field(default_factory=Estimator)
    compensation: Compensation = field(default_factory=Compensation)
    controller: Controller = field(default_factory=Controller)
    nmpc: Nmpc = field(default_factory=Nmpc)
    source: str = field(default="<dict>", compare=False)


# --- loading -----------------------------------------------------------------

def default_config_path() -> Path:
    """The packaged paper configuration (also reachable as configs/paper.toml)."""
    return Path(str(resources.files("pendubot_codegen") / "configs" / "paper.toml"))


def read_toml(p: Path, what: str) -> dict:
    """The tables of a TOML file; a file that cannot be read or parsed is one line naming it."""
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read {what} ({exc.strerror})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc})") from None


def load_config(path: str | Path | None = None) -> Config:
    """Read a TOML file (the paper's configuration when `path` is None) into a `Config`."""
    p = Path(path) if path is not None else default_config_path()
    return config_from_dict(read_toml(p, "configuration"), source=str(p))


def config_from_dict(raw: dict, source: str = "<dict>") -> Config:
    """Build and validate a `Config` from nested dicts (as TOML gives them)."""
    cfg = _build(Config, raw, "", exclude=("source",))
    cfg = dataclasses.replace(cfg, source=source)
    _validate(cfg)
    return cfg


def build_section(cls, raw, prefix: str = ""):
    """A frozen dataclass `cls` from a TOML table, checked as the configuration is
    (unknown and missing keys, types; errors name `prefix` + key). For other files
    of the toolchain (campaign scenarios) that follow the same rules."""
    return _build(cls, raw, prefix)


def _build(cls, raw, prefix: str, exclude=()):
    if not isinstance(raw, dict):
        raise ConfigError(f"{prefix.rstrip('.') or 'configuration'} = {raw!r}: must be a table")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.name not in exclude}
    for key in raw:
        if key not in fields:
            known = ", ".join(fields)
            raise ConfigError(f"{prefix}{key}: unknown key (known here: {known})")
    kwargs = {}
    for name, f in fields.items():
        key = prefix + name
        if name not in raw:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{key}: missing")
            continue
        kwargs[name] = _convert(hints[name], raw[name], key)
    return cls(**kwargs)


def _convert(tp, value, key):
    if hasattr(tp, "from_toml"):   # a type that parses its own TOML form (e.g. a range)
        return tp.from_toml(value, key)
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, key + ".")
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} = {value!r}: must be true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} = {value!r}: must be an integer")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} = {value!r}: must be a number")
        if not math.isfinite(value):
            raise ConfigError(f"{key} = {value!r}: must be finite")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} = {value!r}: must be a string")
        return value
    if tp is tuple:  # a matrix given as a list of rows
        if (not isinstance(value, list) or not value
                or not all(isinstance(row, list) for row in value)):
            raise ConfigError(f"{key} = {value!r}: must be a matrix (a list of rows)")
        rows = []
        for row in value:
            for v in row:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise ConfigError(f"{key} = {value!r}: entry {v!r} is not a finite number")
            rows.append(tuple(float(v) for v in row))
        return tuple(rows)
    raise TypeError(f"unsupported field type {tp!r} for {key}")  # a bug here, not in the file


def _require(cond: bool, key: str, value, why: str) -> None:
    if not cond:
        raise ConfigError(f"{key} = {value!r}: {why}")


# Every number's checked range, with the reason. (low, high): low < v <= high when
# low is 0 and the value must be positive (">" in the text), else low <= v <= high.
_LENGTH = (1e-3, 100.0, "a length from 1 mm to 100 m (m)")
_MASS = (1e-4, 1e4, "a mass from 0.1 g to 10 t (kg)")
_INERTIA = (1e-9, 1e3, "an inertia about the centroid from 1e-9 to 1e3 kg m^2")
_FRICTION = (0.0, 1e3, "viscous friction from 0 to 1e3 N m s")
_WEIGHT = (1e-6, 1e6, "a weight from 1e-6 to 1e6: beyond, the Riccati equation's "
           "conditioning (ratio of the weights) exceeds double precision's reach")
_ANGLE = (1e-6, math.pi, "an angle from 1e-6 rad to pi")
_RATE = (1e-6, 1e3, "a rate from 1e-6 to 1e3 rad/s")
_GAIN = (0.0, 1e4, "a gain from 0 to 1e4")
# a C int holds 2**31 - 1; the caps below keep every count well inside it and a step bounded
_INT_MAX = 2**31 - 1
# the QP's memory: the stacked matrix A (2N + 1 + n_W rows, N columns) in doubles, twice in
# the generated data (A and DAQP's normalized M) and once more in the Python design
N_MAX = 500
T_MIN, T_MAX = 1e-5, 1.0
# the sample time against the fastest rate of the plant's linearization (an upper bound of
# it from the mass matrix, gravity and friction): at most TIME_RATIO_MAX rad of the fastest
# mode per sample (ZOH and prediction stay meaningful), at least TIME_RATIO_MIN (below, e^AT
# is I to within rounding and the Riccati equation is singular)
TIME_RATIO_MIN, TIME_RATIO_MAX = 1e-3, 5.0
MAX_ITER_MAX = 100_000
PLAN_SECONDS_MAX = 5.0
PLAN_RUNGS_MAX = 8      # the main plan and its alternates

_RANGES = {
    "plant.m1": _MASS, "plant.m2": _MASS, "plant.l1": _LENGTH, "plant.l2": _LENGTH,
    "plant.lc1": _LENGTH, "plant.lc2": _LENGTH, "plant.I1": _INERTIA, "plant.I2": _INERTIA,
    "plant.b1": _FRICTION, "plant.b2": _FRICTION,
    "plant.g": (0.1, 100.0, "gravity from 0.1 to 100 m/s^2"),
    "mpc.T": (T_MIN, T_MAX, "a sample time from 10 us to 1 s (and see the plant's rates)"),
    "mpc.N": (1, N_MAX, f"a horizon of 1 to {N_MAX} samples: the QP's dense matrices take "
              "8 (2N + 1 + n_W) N bytes each (4 MB at 500), the generated data holds two, and a "
              "step's work grows as N^2"),
    "mpc.r": _WEIGHT,
    "mpc.u_min": (-1e3, -1e-6, "a torque bound from -1e3 to -1e-6 N m: below 1e-6 the solver's "
                  "tolerances are of the bound's size"),
    "mpc.u_max": (1e-6, 1e3, "a torque bound from 1e-6 to 1e3 N m: below 1e-6 the solver's "
                  "tolerances are of the bound's size"),
    "mpc.du_min": (-1e3, -1e-6, "a rate bound from -1e3 to -1e-6 N m per sample"),
    "mpc.du_max": (1e-6, 1e3, "a rate bound from 1e-6 to 1e3 N m per sample"),
    "mpc.integral.weight": (1e-9, 1e6, "an integrator weight from 1e-9 to 1e6 (see the weights)"),
    "mpc.integral.limit": (1e-6, 1e6, "an anti-windup clamp from 1e-6 to 1e6 rad samples"),
    "mpc.terminal_set.polygon_sides_max": (4, 1024, "4 to 1024 sides: each side is a QP row"),
    "swingup.k_s": (1e-6, 1e4, "a gain from 1e-6 to 1e4"), "swingup.u_sat": (1e-6, 1e3, "a torque from 1e-6 to 1e3 N m"),
    "swingup.arm_limit": _ANGLE, "swingup.arm_gain": _GAIN, "swingup.arm_kp": _GAIN,
    "swingup.arm_kd": _GAIN,
    "swingup.energy_target": (0.0, 1e3, "an energy from 0 to 1e3 J"),
    "swingup.plan.duration": (1e-3, PLAN_SECONDS_MAX, "a plan of 1 ms to 5 s: its data is "
                              "72 bytes a sample and IPOPT's work grows with it (a failed "
                              "5 s plan takes about 10 s)"),
    "swingup.plan.duration_max": (1e-3, PLAN_SECONDS_MAX, "a plan of 1 ms to 5 s"),
    "swingup.plan.arm_range": _ANGLE, "swingup.plan.start_angle": _ANGLE,
    "swingup.plan.abort": _ANGLE, "swingup.plan.start_rate": _RATE,
    "swingup.plan.pendulum_friction": _FRICTION, "swingup.plan.r": _WEIGHT,
    "swingup.plan.substeps": (1, 50, "1 to 50 RK4 steps per sample"),
    "swingup.plan.velocity_weight": (0.0, 1e3, "a weight from 0 to 1e3 (0: none)"),
    "swingup.plan.du_weight": (0.0, 1e3, "a weight from 0 to 1e3 (0: none)"),
    "swingup.plan.arm_rate_weight": (0.0, 1e3, "a weight from 0 to 1e3 (0: none)"),
    "swingup.plan.climb_margin": (0.0, 1e3, "an energy from 0 to 1e3 (0: the upright's itself)"),
    "switching.enter_q1": _ANGLE, "switching.exit_q1": _ANGLE,
    "switching.enter_pendulum": _ANGLE, "switching.exit_pendulum": _ANGLE,
    "switching.enter_dpendulum": _RATE, "switching.exit_dpendulum": _RATE,
    "switching.enter_cost": (0.0, 1e12, "a cost from 0 to 1e12"),
    "recovery.energy_time": (0.0, 3600.0, "0 (brake at once) to 3600 s"),
    "recovery.brake_energy": (0.0, 1e3, "an energy from 0 to 1e3 J"),
    "recovery.brake_kp": _GAIN, "recovery.brake_kd": _GAIN,
    "recovery.rest_angle": _ANGLE, "recovery.rest_rate": _RATE,
    "solver.primal_tol": (1e-15, 1e-3, "a tolerance from 1e-15 to 1e-3"),
    "solver.eps_abs": (1e-15, 1.0, "a tolerance from 1e-15 to 1"),
    "solver.eps_rel": (1e-15, 1.0, "a tolerance from 1e-15 to 1"),
    "solver.max_iter": (1, MAX_ITER_MAX, f"an iteration cap from 1 to {MAX_ITER_MAX}: it is a C "
                        "int, and it bounds a step (400 DAQP iterations take about 2.3 ms)"),
    "solver.rho": (1e-6, 1e6, "a step size from 1e-6 to 1e6"),
    "solver.sigma": (1e-12, 1e3, "a regularization from 1e-12 to 1e3"),
    "solver.scaling": (0, 100, "0 to 100 scaling passes (a C int)"),
    "solver.check_termination": (1, 100_000, "1 to 100000 iterations (a C int)"),
    "simulation.duration": (1e-3, 3600.0, "1 ms to one hour of simulated time"),
    "simulation.substeps": (1, 10_000, "1 to 10000 RK4 steps per sample"),
    "simulation.touch_q2": (-math.pi, math.pi, "an angle offset from -pi to pi rad"),
    "simulation.touch_dq2": (-100.0, 100.0, "a rate from -100 to 100 rad/s"),
    "compensation.observer_tau": (0.0, 1e3, "a time constant from 0 (off) to 1e3 s"),
    "compensation.observer_limit": (0.0, 1e3, "a torque from 0 to 1e3 N m"),
    "compensation.coulomb1": (0.0, 1e3, "a friction torque from 0 to 1e3 N m"),
    "compensation.coulomb_gain": (0.0, 1.0, "a step from 0 (fixed) to 1"),
    "compensation.coulomb_max": (0.0, 1e3, "a friction torque from 0 to 1e3 N m"),
    "compensation.coulomb_width": (1e-6, 1e3, "a rate from 1e-6 to 1e3 rad/s"),
    "compensation.coulomb_intent": (1e-9, 1e3, "a torque from 1e-9 to 1e3 N m"),
    "compensation.coulomb_intent_tau": (0.0, 1e3, "a time constant from 0 (none) to 1e3 s"),
    "estimator.disturbance_noise": (0.0, 1e3, "a torque std from 0 (off) to 1e3 N m"),
    "estimator.disturbance_initial": (1e-9, 1e3, "a torque std from 1e-9 to 1e3 N m"),
    "estimator.substeps": (1, 50, "1 to 50 RK4 steps per sample (each costs the step time)"),
    "estimator.gate_margin": (0.0, math.pi, "an angle from 0 to pi rad"),
    "estimator.gate_max_missing": (0, 1_000_000, "0 to 1000000 samples (a C int)"),
    "estimator.angle_range": (2 * math.pi, 1e12, "a range from 2 pi rad (a wrapped encoder "
                              "reads [-pi, pi) or [0, 2 pi)) to 1e12 rad"),
}


# [nmpc]'s ranges, apart from _RANGES: the design of [mpc] does not read them (the in-range
# fuzz of tests/test_config_fuzz.py draws its keys from _RANGES and designs each draw)
_NMPC_RANGES = {
    "nmpc.N": (2, N_MAX, f"a horizon of 2 to {N_MAX} intervals (each is a stage of the QP; the generated C does not "
               "compile for 1: its one-stage arrays trip -Werror=array-bounds)"),
    "nmpc.substeps": (1, 50, "1 to 50 RK4 steps per interval (each costs the preparation's time)"),
    "nmpc.R": _WEIGHT,
    "nmpc.qp_tol": (1e-14, 1e-3, "a tolerance from 1e-14 to 1e-3"),
    "nmpc.qp_max_iter": (1, 1000, "1 to 1000 interior-point iterations (it bounds the feedback)"),
    "nmpc.sqp_iterations": (1, 20, "1 (the real-time iteration) to 20 QPs a sample (each costs "
                            "about the preparation's time)"),
}


def _check_ranges(cfg: Config, ranges: dict = _RANGES) -> None:
    for key, (lo, hi, why) in ranges.items():
        obj = cfg
        for part in key.split("."):
            obj = getattr(obj, part)
        _require(lo <= obj <= hi, key, obj, f"out of range: {why}")


def plant_rate_bound(p: Plant) -> float:
    """An upper bound (rad/s) of the spectral radius of the plant's linearization at any
    configuration: with M the mass matrix (smallest eigenvalue over cos q2 in [-1, 1]),
    |lambda|^2 <= |lambda| |M^-1 B| + |M^-1 G| for A = [[0, I], [M^-1 G, -M^-1 B]]."""
    th1 = p.m1 * p.lc1 ** 2 + p.m2 * p.l1 ** 2 + p.I1
    th2 = p.m2 * p.lc2 ** 2 + p.I2
    th3 = p.m2 * p.l1 * p.lc2
    lam_min = min(float(np.linalg.eigvalsh(np.array([[th1 + th2 + 2 * th3 * c, th2 + th3 * c],
                                                     [th2 + th3 * c, th2]])).min())
                  for c in (-1.0, 0.0, 1.0))
    lam_min = max(lam_min, 1e-300)
    y = max(p.b1, p.b2) / lam_min
    x = 2 * p.g * (p.m1 * p.lc1 + p.m2 * p.l1 + p.m2 * p.lc2) / lam_min
    return (y + math.sqrt(y * y + 4 * x)) / 2


def _validate(cfg: Config) -> None:
    names = ", ".join(f'"{n}"' for n in EQUILIBRIA)
    _require(cfg.task.equilibrium in EQUILIBRIA, "task.equilibrium", cfg.task.equilibrium,
             f"must be one of {names} (Fig. 2; q1 from the horizontal, q2 relative to the arm)")
    _require(not (cfg.swingup.plan.enabled
                  and EQUILIBRIA[cfg.task.equilibrium] == EQUILIBRIA[START]), "task.equilibrium",
             cfg.task.equilibrium, "is where the swing-up plan starts (hanging at rest): set "
             "swingup.plan.enabled = false for plain regulation there")
    p = cfg.plant
    for name in ("m1", "l1", "lc1", "I1", "m2", "l2", "lc2", "I2", "g"):
        v = getattr(p, name)
        _require(v > 0, f"plant.{name}", v, "must be > 0")
    for name in ("b1", "b2"):
        v = getattr(p, name)
        _require(v >= 0, f"plant.{name}", v, "must be >= 0 (viscous friction)")
    _require(p.lc1 <= p.l1, "plant.lc1", p.lc1, f"must not exceed plant.l1 = {p.l1!r}")
    _require(p.lc2 <= p.l2, "plant.lc2", p.lc2, f"must not exceed plant.l2 = {p.l2!r}")

    m = cfg.mpc
    _require(m.T > 0, "mpc.T", m.T, "must be > 0")
    _require(m.N >= 1, "mpc.N", m.N, "must be >= 1")
    Q = m.Q
    _require(len(Q) == 4 and all(len(row) == 4 for row in Q), "mpc.Q", [list(r) for r in Q],
             "must be 4 x 4 (state order q1, dq1, q2, dq2)")
    _check_weight_matrix("mpc.Q", m.Q_array)
    _require(m.r > 0, "mpc.r", m.r, "must be > 0")
    _require(m.u_min < m.u_max, "mpc.u_min", m.u_min, f"must be below mpc.u_max = {m.u_max!r}")
    _require(m.du_min < m.du_max, "mpc.du_min", m.du_min,
             f"must be below mpc.du_max = {m.du_max!r}")
    # The equilibrium input is 0: the sets of the design must hold it inside.
    _require(m.u_min < 0 < m.u_max, "mpc.u_min", m.u_min,
             "the torque bounds must contain the equilibrium torque 0 strictly inside")
    _require(m.du_min < 0 < m.du_max, "mpc.du_min", m.du_min,
             "the rate bounds must contain 0 strictly inside")
    _require(m.integral.weight > 0, "mpc.integral.weight", m.integral.weight, "must be > 0")
    _require(m.integral.limit > 0, "mpc.integral.limit", m.integral.limit, "must be > 0")
    ts = m.terminal_set
    _require(ts.method in ("ellipsoid", "uniform"), "mpc.terminal_set.method", ts.method,
             'must be "ellipsoid" or "uniform"')
    _require(ts.polygon_sides_max >= 4, "mpc.terminal_set.polygon_sides_max",
             ts.polygon_sides_max, "must be >= 4")

    s = cfg.swingup
    _require(s.k_s > 0, "swingup.k_s", s.k_s, "must be > 0")
    _require(s.u_sat > 0, "swingup.u_sat", s.u_sat, "must be > 0")
    _require(s.energy in ("physical", "paper"), "swingup.energy", s.energy,
             'must be "physical" or "paper"')
    _require(s.geometry in ("relative", "paper"), "swingup.geometry", s.geometry,
             'must be "relative" or "paper"')
    _require(s.arm_limit > 0, "swingup.arm_limit", s.arm_limit, "must be > 0")
    _require(s.arm_gain >= 0, "swingup.arm_gain", s.arm_gain, "must be >= 0")
    _require(s.arm_kp >= 0, "swingup.arm_kp", s.arm_kp, "must be >= 0")
    _require(s.arm_kd >= 0, "swingup.arm_kd", s.arm_kd, "must be >= 0")
    _require(s.energy_target >= 0, "swingup.energy_target", s.energy_target,
             "must be >= 0 (below the upright's energy the pendulum cannot reach it)")
    _require(s.law in ("paper", "regulated"), "swingup.law", s.law,
             'must be "paper" or "regulated"')
    _require(s.k_pump >= 0, "swingup.k_pump", s.k_pump, "must be >= 0 (0: k_s)")
    _require(0 <= s.approach < math.pi, "swingup.approach", s.approach,
             "must be in [0, pi) (rad from upright; 0: off)")
    _require(s.approach_kp >= 0, "swingup.approach_kp", s.approach_kp, "must be >= 0")
    _require(s.approach_kd >= 0, "swingup.approach_kd", s.approach_kd, "must be >= 0")
    _require(s.surplus_step >= 0, "swingup.surplus_step", s.surplus_step, "must be >= 0")
    _require(s.surplus_min <= 0, "swingup.surplus_min", s.surplus_min,
             "must be <= 0 (the surplus starts at 0)")
    _require(s.energy_target + s.surplus_min >= 0, "swingup.surplus_min", s.surplus_min,
             f"must be >= -swingup.energy_target = {-s.energy_target!r} "
             "(below the upright's energy the pendulum cannot reach it)")
    pl = s.plan
    for name in ("duration", "torque", "rate", "arm_range", "r", "start_angle", "start_rate", "abort"):
        _require(getattr(pl, name) > 0, f"swingup.plan.{name}", getattr(pl, name), "must be > 0")
    _require(pl.torque <= 1, "swingup.plan.torque", pl.torque,
             "must be in (0, 1]: a fraction of the torque bounds (the rest is the feedback's)")
    _require(pl.rate <= 1, "swingup.plan.rate", pl.rate,
             "must be in (0, 1]: a fraction of the rate bounds")
    _require(pl.pendulum_friction >= 0, "swingup.plan.pendulum_friction", pl.pendulum_friction,
             "must be >= 0 (viscous friction, N m s)")
    _require(all(0 <= v <= _WEIGHT[1] for v in pl.q.v), "swingup.plan.q", list(pl.q.v),
             f"every weight must be from 0 to {_WEIGHT[1]:g}")
    _require(pl.substeps >= 1, "swingup.plan.substeps", pl.substeps, "must be >= 1")
    if pl.alternates.rungs and pl.enabled:   # (with the plan off they go, as its other keys)
        # the ladder steps by the pendulum's energy against x*'s: where the pendulum hangs
        # at x* (up-down) that is the lowest there is, so no abort could climb
        _require(pendulum_up(EQUILIBRIA[cfg.task.equilibrium]), "swingup.plan.alternates",
                 len(pl.alternates.rungs), f"not for task.equilibrium = "
                 f"{cfg.task.equilibrium!r}: the ladder compares the pendulum's energy with "
                 "the upright's, and its pendulum hangs there")
    before = None
    for i, rung in enumerate(pl.alternates.rungs):
        key = f"swingup.plan.alternates[{i}]"
        # negative: a pendulum that gains energy at its joint (DFKI's model criterion
        # draws b2 down to -0.1 N m s); the main plan's own is >= 0
        _require(-_FRICTION[1] <= rung.pendulum_friction <= _FRICTION[1],
                 key + ".pendulum_friction", rung.pendulum_friction,
                 f"must be from {-_FRICTION[1]:g} to {_FRICTION[1]:g} N m s")
        _require(before is None or rung.pendulum_friction > before, key + ".pendulum_friction",
                 rung.pendulum_friction, f"must be > {before!r}, the alternate before it's (the "
                 "alternates are in ascending order of friction)")
        _require(rung.pendulum_friction != pl.pendulum_friction, key + ".pendulum_friction",
                 rung.pendulum_friction, "must differ from swingup.plan.pendulum_friction (that "
                 "is the main plan's)")
        before = rung.pendulum_friction
        _require(0 < rung.torque <= 1, key + ".torque", rung.torque,
                 "must be in (0, 1]: a fraction of the torque bounds")
        _require(0 < rung.rate <= 1, key + ".rate", rung.rate,
                 "must be in (0, 1]: a fraction of the rate bounds")
    _require(len(pl.alternates.rungs) <= PLAN_RUNGS_MAX - 1, "swingup.plan.alternates",
             len(pl.alternates.rungs), f"at most {PLAN_RUNGS_MAX - 1} alternate plans "
             "(each is the main plan's size again in the generated data)")
    _require(pl.duration_max >= pl.duration, "swingup.plan.duration_max", pl.duration_max,
             f"must be >= swingup.plan.duration = {pl.duration!r}")
    if pl.enabled:
        n = pl.duration / m.T
        _require(abs(n - round(n)) < 1e-9 * max(1.0, n), "swingup.plan.duration", pl.duration,
                 f"must be a whole number of samples of mpc.T = {m.T!r}")
    _require(s.surplus_gain >= 0, "swingup.surplus_gain", s.surplus_gain, "must be >= 0")
    _require(0 < s.surplus_window <= math.pi, "swingup.surplus_window", s.surplus_window,
             "must be in (0, pi] (rad from upright)")
    _require(s.surplus_max >= 0, "swingup.surplus_max", s.surplus_max,
             "must be >= 0 (the surplus starts at 0)")

    w = cfg.switching
    for name in ("enter_q1", "enter_pendulum", "enter_dpendulum"):
        v = getattr(w, name)
        _require(v > 0, f"switching.{name}", v, "must be > 0")
        exit_name = name.replace("enter", "exit")
        ev = getattr(w, exit_name)
        _require(ev >= v, f"switching.{exit_name}", ev,
                 f"must be >= switching.{name} = {v!r} (hysteresis)")
    _require(w.enter_cost >= 0, "switching.enter_cost", w.enter_cost,
             "must be >= 0 (0: no LQ-cost test)")
    _require(0 <= w.catch_steps <= 200, "switching.catch_steps", w.catch_steps,
             "must be in [0, 200] (0: no predictive check; it bounds the step's time)")
    _require(1 <= w.catch_substeps <= 20, "switching.catch_substeps", w.catch_substeps,
             "must be in [1, 20]")
    _require(0 < w.catch_torque <= 1, "switching.catch_torque", w.catch_torque,
             "must be in (0, 1] (a fraction of the torque bounds)")
    _require(0 < w.catch_box <= 1, "switching.catch_box", w.catch_box,
             "must be in (0, 1] (a fraction of the exit box)")
    _require(w.catch_cost >= 0, "switching.catch_cost", w.catch_cost,
             "must be >= 0 (0: only the exit box is checked)")

    rc = cfg.recovery
    _require(rc.energy_time <= 0 or rc.energy_time >= m.T, "recovery.energy_time", rc.energy_time,
             f"must be 0 (the brake at once) or at least one sample (mpc.T = {m.T!r})")
    if EQUILIBRIA[cfg.task.equilibrium][0] != EQUILIBRIA[START][0]:
        # the energy law pumps the pendulum with the arm held about its reference: it
        # cannot raise the arm, so an equilibrium with the arm up is reached by the plan
        # alone, with the brake bringing every miss back to its start
        why = (f"with task.equilibrium = {cfg.task.equilibrium!r} (the arm up) the energy law of "
               "[swingup] cannot swing up: the plan alone does, the brake taking every miss back "
               "to its start")
        _require(pl.enabled, "swingup.plan.enabled", pl.enabled, "must be true " + why)
        _require(rc.enabled, "recovery.enabled", rc.enabled, "must be true " + why)
        _require(rc.energy_time == 0, "recovery.energy_time", rc.energy_time, "must be 0 " + why)
    if rc.enabled and pl.enabled:
        # the brake hands over in the rest box: the plan must start there
        _require(rc.rest_angle <= pl.start_angle, "recovery.rest_angle", rc.rest_angle,
                 f"must be <= swingup.plan.start_angle = {pl.start_angle!r} (the plan starts "
                 "where the brake ends)")
        _require(rc.rest_rate <= pl.start_rate, "recovery.rest_rate", rc.rest_rate,
                 f"must be <= swingup.plan.start_rate = {pl.start_rate!r} (the plan starts "
                 "where the brake ends)")

    so = cfg.solver
    for name in ("eps_abs", "eps_rel", "rho", "sigma"):
        v = getattr(so, name)
        _require(v > 0, f"solver.{name}", v, "must be > 0")
    _require(0 < so.alpha < 2, "solver.alpha", so.alpha, "must be in (0, 2)")
    _require(so.backend in ("daqp", "osqp", "riccati"), "solver.backend", so.backend,
             'must be "daqp", "osqp" or "riccati"')
    _require(so.warm_start in ("keep", "shift"), "solver.warm_start", so.warm_start,
             'must be "keep" or "shift"')
    _require(0 < so.primal_tol < 1e-3, "solver.primal_tol", so.primal_tol, "must be in (0, 1e-3)")
    _require(so.max_iter >= 1, "solver.max_iter", so.max_iter, "must be >= 1")
    _require(so.scaling >= 0, "solver.scaling", so.scaling, "must be >= 0")
    _require(so.check_termination >= 1, "solver.check_termination", so.check_termination,
             "must be >= 1")

    sim = cfg.simulation
    _require(sim.duration > 0, "simulation.duration", sim.duration, "must be > 0")
    _require(sim.substeps >= 1, "simulation.substeps", sim.substeps, "must be >= 1")

    e = cfg.estimator
    _require(e.kind in ("difference", "kf", "ekf", "mhe"), "estimator.kind", e.kind,
             'must be "difference", "kf", "ekf" or "mhe"')
    _require(isinstance(e.delay, int) and not isinstance(e.delay, bool)
             and 0 <= e.delay <= ESTIMATOR_DELAY_MAX, "estimator.delay", e.delay,
             f"must be an integer from 0 to {ESTIMATOR_DELAY_MAX} samples (the angle step's "
             "ring of past torques, PDB_EST_DELAY_MAX)")
    _require(e.disturbance_noise >= 0, "estimator.disturbance_noise", e.disturbance_noise,
             "must be >= 0 (0: no disturbance state)")
    _require(e.disturbance_noise == 0 or e.kind in ("ekf", "mhe"), "estimator.disturbance_noise",
             e.disturbance_noise,
             f'a disturbance state needs kind = "ekf" or "mhe" (kind is {e.kind!r})')
    _require(isinstance(e.mhe_window, int) and not isinstance(e.mhe_window, bool)
             and 1 <= e.mhe_window <= MHE_WINDOW_MAX, "estimator.mhe_window", e.mhe_window,
             f"must be an integer from 1 to {MHE_WINDOW_MAX} intervals (the MHE's window: "
             "its work grows with it, PDB_MHE_WINDOW_MAX)")
    _require(isinstance(e.mhe_iterations, int) and not isinstance(e.mhe_iterations, bool)
             and 1 <= e.mhe_iterations <= 20, "estimator.mhe_iterations", e.mhe_iterations,
             "must be an integer from 1 to 20 Gauss-Newton iterations a sample (1: the "
             "real-time iteration)")
    _require(e.mhe_huber == 0 or 0.1 <= e.mhe_huber <= 1e6, "estimator.mhe_huber", e.mhe_huber,
             "must be 0 (plain least squares) or a threshold from 0.1 to 1e6 stds")
    for key in MHE_KEYS:
        _require(e.kind == "mhe" or getattr(e, key) == getattr(Estimator, key),
                 f"estimator.{key}", getattr(e, key),
                 f'is for kind = "mhe" only (kind is {e.kind!r})')
    _require(e.disturbance_initial > 0, "estimator.disturbance_initial", e.disturbance_initial,
             "must be > 0")
    _require(e.coulomb_width == 0 or 1e-3 <= e.coulomb_width <= 10.0, "estimator.coulomb_width",
             e.coulomb_width, "must be 0 (no friction in the model) or a rate from 1e-3 to 10 rad/s")
    _require(e.coulomb_model in ("smooth", "stick"), "estimator.coulomb_model", e.coulomb_model,
             'must be "smooth" (c tanh(dq1 / coulomb_width)) or "stick" (velocity stepping)')
    _require(e.coulomb_model != "stick" or e.coulomb_width == 0, "estimator.coulomb_width",
             e.coulomb_width, 'must be 0 with coulomb_model = "stick" (the stick model has no width)')
    for key, val, lo in (("estimator.process_noise", e.process_noise.v, 0.0),
                         ("estimator.angle_noise", e.angle_noise.v, 1e-12)):
        _require(all(lo <= v <= 1e3 for v in val), key, list(val),
                 f"each std must be in [{lo:g}, 1e3]")
    _require(all(0 < v <= 1e4 for v in e.gate_rate.v), "estimator.gate_rate",
             list(e.gate_rate.v), "each rate must be in (0, 1e4] rad/s (the largest the "
             "gate lets an angle move per second)")

    # every number in its range, then the cross-checks, then the sample time against the
    # plant's rates
    _check_ranges(cfg)
    c = cfg.compensation
    _require(c.observer_tau == 0 or c.observer_tau >= m.T, "compensation.observer_tau",
             c.observer_tau, f"must be 0 (off) or at least mpc.T = {m.T!r}")
    _require(c.coulomb_intent_tau == 0 or c.coulomb_intent_tau >= m.T,
             "compensation.coulomb_intent_tau", c.coulomb_intent_tau,
             f"must be 0 (none) or at least mpc.T = {m.T!r}")
    bound = min(-m.u_min, m.u_max)
    _require(c.observer_limit < bound, "compensation.observer_limit", c.observer_limit,
             f"must be below the torque bounds, min(-mpc.u_min, mpc.u_max) = {bound!r} "
             "(the MPC needs the rest)")
    for key in ("coulomb1", "coulomb_max"):
        _require(getattr(c, key) < bound, f"compensation.{key}", getattr(c, key),
                 f"must be below the torque bounds, min(-mpc.u_min, mpc.u_max) = {bound!r} "
                 "(the MPC needs the rest)")
    _require(c.coulomb1 <= c.coulomb_max, "compensation.coulomb1", c.coulomb1,
             f"must be at most compensation.coulomb_max = {c.coulomb_max!r}")
    _require(c.observer_limit + c.coulomb_max < bound, "compensation.coulomb_max", c.coulomb_max,
             f"with compensation.observer_limit = {c.observer_limit!r} the compensation could "
             f"take min(-mpc.u_min, mpc.u_max) = {bound!r}: their sum must be below it "
             "(the MPC needs the rest)")
    _require(c.coulomb_gain == 0 or c.observer_tau > 0, "compensation.coulomb_gain",
             c.coulomb_gain, "the estimate needs the observer's residual: set "
             "compensation.observer_tau > 0, or coulomb_gain = 0 for a fixed coulomb1")
    _require(c.coulomb_gain == 0 or c.coulomb_max > 0, "compensation.coulomb_gain",
             c.coulomb_gain, "an estimate clipped to compensation.coulomb_max = 0 stays 0: "
             "set coulomb_max > 0, or coulomb_gain = 0")
    _validate_nmpc(cfg)
    _validate_nmpc_estimator(cfg)
    p, m = cfg.plant, cfg.mpc
    rate = plant_rate_bound(p)
    _require(TIME_RATIO_MIN <= m.T * rate <= TIME_RATIO_MAX, "mpc.T", m.T,
             f"against the plant's fastest rate (at most {rate:.4g} rad/s from plant.m*, l*, I*, "
             f"b*, g) a sample covers {m.T * rate:.3g} rad: must be {TIME_RATIO_MIN:g} to "
             f"{TIME_RATIO_MAX:g} (T from {TIME_RATIO_MIN / rate:.3g} to {TIME_RATIO_MAX / rate:.3g} s)")


def _check_weight_matrix(key: str, M: np.ndarray) -> None:
    """A square weight (mpc.Q, nmpc.Q, nmpc.terminal): symmetric, positive semi-definite,
    every entry within _WEIGHT, checked in that order."""
    shown = M.tolist()
    scale = max(1.0, float(np.abs(M).max()))
    _require(np.allclose(M, M.T, rtol=0, atol=1e-12 * scale), key, shown, "must be symmetric")
    _require(np.linalg.eigvalsh(M).min() >= -1e-12 * scale, key, shown,
             "must be positive semi-definite")
    _require(float(np.abs(M).max()) <= _WEIGHT[1], key, shown,
             f"out of range: every entry from 0 to {_WEIGHT[1]:g} in magnitude ({_WEIGHT[2]})")


def nmpc_estimator_config(cfg: Config) -> Config | None:
    """The configuration of the NMPC's own estimator ([nmpc.estimator]): cfg with those
    [estimator] keys, as a linear MPC (its generated folder's library carries the
    estimator; [controller] and [nmpc] at their defaults, so nothing recurses); None
    without them."""
    over = cfg.nmpc.estimator.as_dict()
    if not over:
        return None
    return dataclasses.replace(cfg, estimator=dataclasses.replace(cfg.estimator, **over),
                               controller=Controller(), nmpc=Nmpc())


def _validate_nmpc_estimator(cfg: Config) -> None:
    """[nmpc.estimator]: only for the NMPC, and the estimator it makes checked as
    [estimator] is, its errors named under nmpc.estimator."""
    over = cfg.nmpc.estimator.as_dict()
    if not over:
        return
    _require(cfg.controller.kind == "nmpc", "nmpc.estimator", over,
             'is the NMPC\'s own estimator: only with controller.kind = "nmpc"')
    _require("coulomb_width" not in over, "nmpc.estimator.coulomb_width", over.get("coulomb_width"),
             "the NMPC's estimator is handed no Coulomb estimate (the linear MPC's compensation "
             "makes it), so its EKF models none: leave the key out")
    try:
        _validate(nmpc_estimator_config(cfg))
    except ConfigError as exc:
        msg = str(exc)
        key = msg.split(" ", 1)[0].split(":", 1)[0]
        if key.startswith("estimator.") and key[len("estimator."):] in over:
            raise ConfigError("nmpc." + msg) from None
        # a value of [estimator] (or elsewhere) that the table's keys make wrong
        raise ConfigError(f"nmpc.estimator = {over!r}: with it, {msg}") from None


def _validate_nmpc(cfg: Config) -> None:
    """[controller] and [nmpc]: each value alone, then the bounds resolved against [mpc]."""
    _require(cfg.controller.kind in ("lmpc", "nmpc"), "controller.kind", cfg.controller.kind,
             'must be "lmpc" (the linear MPC of [mpc]) or "nmpc" (the nonlinear MPC of [nmpc])')
    _check_ranges(cfg, _NMPC_RANGES)
    nm = cfg.nmpc
    Q = nm.Q
    _require(len(Q) == 4 and all(len(row) == 4 for row in Q), "nmpc.Q", [list(r) for r in Q],
             "must be 4 x 4 (state order q1, dq1, q2, dq2)")
    _check_weight_matrix("nmpc.Q", nm.Q_array)
    for pair in ("hold", "lost"):   # the other weight pairs: absent (Q, R) or as Q and R are
        Qp, Rp = getattr(nm, f"{pair}_Q"), getattr(nm, f"{pair}_R")
        if Qp:
            _require(len(Qp) == 4 and all(len(row) == 4 for row in Qp), f"nmpc.{pair}_Q",
                     [list(r) for r in Qp], "must be 4 x 4 (state order q1, dq1, q2, dq2), "
                     "or absent (nmpc.Q)")
            _check_weight_matrix(f"nmpc.{pair}_Q", np.array(Qp, float))
        _require(Rp == 0 or _WEIGHT[0] <= Rp <= _WEIGHT[1], f"nmpc.{pair}_R", Rp,
                 f"must be 0 (nmpc.R) or from {_WEIGHT[0]:g} to {_WEIGHT[1]:g}")
    if nm.lost_weights is not None:
        key, val = ("nmpc.lost_Q", [list(r) for r in nm.lost_Q]) if nm.lost_Q else ("nmpc.lost_R", nm.lost_R)
        _require(nm.swing_up == "lmpc", key, val,
                 'is read with nmpc.swing_up = "lmpc" only (the weights after the linear MPC flew)')
        _require(nm.hold_weights is None, key, val,
                 "and nmpc.hold_Q / hold_R: not both (the hold weights would replace these at "
                 "the equilibrium); leave one pair out")
    if not nm.terminal.is_dare:
        _check_weight_matrix("nmpc.terminal", np.array(nm.terminal.v, float))
    _require(nm.qp_solver in ("riccati", "daqp"), "nmpc.qp_solver", nm.qp_solver,
             'must be "riccati" (the interior-point method on the stages) or "daqp" '
             "(the condensed dense QP)")
    _require(math.isfinite(nm.qp_lam_scale) and 0 <= nm.qp_lam_scale <= 1e3, "nmpc.qp_lam_scale",
             nm.qp_lam_scale, "must be 0 (the multipliers start at 1) or a fraction of the QP's "
             "largest gradient up to 1e3")
    _require(nm.qp_lam_scale == 0 or nm.qp_solver == "riccati", "nmpc.qp_lam_scale", nm.qp_lam_scale,
             f'is the interior-point method\'s: needs nmpc.qp_solver = "riccati", not {nm.qp_solver!r}')
    _require(nm.feedback in ("qp", "tangent"), "nmpc.feedback", nm.feedback,
             'must be "qp" (the QP solved on the measurement) or "tangent" (the advanced step: '
             "solved before it, the measurement taken to first order)")
    _require(nm.feedback == "qp" or nm.qp_solver == "riccati", "nmpc.feedback", nm.feedback,
             f'needs nmpc.qp_solver = "riccati" (the gains are its Riccati\'s), not {nm.qp_solver!r}')
    _require(nm.swing_up in ("nmpc", "lmpc"), "nmpc.swing_up", nm.swing_up,
             'must be "nmpc" or "lmpc" (the linear MPC swings up to the task\'s equilibrium)')
    _require(math.isfinite(nm.spin_rate) and 0 <= nm.spin_rate <= 1e4, "nmpc.spin_rate",
             nm.spin_rate, "must be 0 (no brake) or a rate up to 1e4 rad/s")
    _require(math.isfinite(nm.spin_kd) and 0 <= nm.spin_kd <= 1e3, "nmpc.spin_kd", nm.spin_kd,
             "must be from 0 to 1e3 N m s/rad")
    _require(math.isfinite(nm.guess_rate) and 0 <= nm.guess_rate <= 1e4, "nmpc.guess_rate",
             nm.guess_rate, "must be 0 (no check) or a rate up to 1e4 rad/s")
    _require(nm.spin_rate == 0 or nm.spin_kd > 0, "nmpc.spin_kd", nm.spin_kd,
             f"must be above 0 with nmpc.spin_rate = {nm.spin_rate!r} (a brake that does not brake)")
    _require(nm.dt == 0 or T_MIN <= nm.dt <= T_MAX, "nmpc.dt", nm.dt,
             f"must be 0 (mpc.T) or from {T_MIN:g} to {T_MAX:g} s")
    for name in ("u_min", "du_min"):
        v = getattr(nm, name)
        _require(-1e3 <= v <= 0, f"nmpc.{name}", v, "must be 0 ([mpc]'s) or from -1e3 to 0 N m")
    for name in ("u_max", "du_max"):
        v = getattr(nm, name)
        _require(0 <= v <= 1e3, f"nmpc.{name}", v, "must be 0 ([mpc]'s) or from 0 to 1e3 N m")
    r = nm.resolved(cfg.mpc)
    _require(r.u_min < r.u_max, "nmpc.u_min", r.u_min, f"must be below nmpc.u_max = {r.u_max!r}")
    _require(math.isfinite(nm.u_tighten) and 0 <= nm.u_tighten < (r.u_max - r.u_min) / 2,
             "nmpc.u_tighten", nm.u_tighten,
             f"must be from 0 to below half the torque range ({(r.u_max - r.u_min) / 2:g} N m)")
    _require(r.du_min < 0 < r.du_max, "nmpc.du_min", r.du_min,
             f"with nmpc.du_max = {r.du_max!r}: the rate bounds must hold 0 strictly inside "
             "(holding the torque must be allowed)")
    for i, (lo, hi) in enumerate(zip(nm.x_min.v, nm.x_max.v)):
        _require(lo < hi, "nmpc.x_min", list(nm.x_min.v),
                 f"entry {i} must be below nmpc.x_max's ({hi!r})")
    rate = plant_rate_bound(cfg.plant)
    _require(TIME_RATIO_MIN <= r.dt * rate / nm.substeps and r.dt * rate / nm.substeps
             <= TIME_RATIO_MAX, "nmpc.dt", r.dt,
             f"against the plant's fastest rate (at most {rate:.4g} rad/s) one RK4 step of "
             f"dt / nmpc.substeps covers {r.dt * rate / nm.substeps:.3g} rad: must be "
             f"{TIME_RATIO_MIN:g} to {TIME_RATIO_MAX:g}")

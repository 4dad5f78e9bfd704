"""A campaign scenario: the rigs a controller is tried on, as one TOML file.

The scenario says how each run's *truth* differs from the design (parameter
spreads, extra friction, actuator offset, deadband and delay), what the
controller measures (the full state, or encoder angles with differenced rates,
noise and delay), where runs start (a gentle touch, or balancing then a kick)
and what success means. The controller's design never sees these numbers.

The file is checked like the configuration: unknown keys, types and ranges, one
line naming the key and the value (ConfigError). The library of scenarios is
configs/campaigns/ (docs/campaigns.md describes each key).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from pendubot_codegen.config import ConfigError, build_section, fixed_numbers, read_toml

#: The physical parameters a scenario may spread (relative to the design's values).
SPREAD_PARAMS = ("m1", "l1", "lc1", "I1", "b1", "m2", "l2", "lc2", "I2", "b2")

#: What is drawn per run (the runs table's parameter columns, true values); start_*
#: is the run's initial true state.
DRAWN_COLUMNS = SPREAD_PARAMS + ("coulomb1", "coulomb2", "offset", "touch_q2", "touch_dq2",
                                 "kick_dq1", "kick_dq2", "zero1", "zero2", "angle_offset1",
                                 "angle_offset2", "start_q1", "start_dq1", "start_q2", "start_dq2")

#: Where runs start: from hanging with a touch, balancing (then a kick), or any state.
INITIAL_KINDS = ("touch", "balance", "anywhere")


@dataclass(frozen=True)
class Range:
    """A uniform range [lo, hi]: written as a number (lo = hi) or a pair [lo, hi]."""
    lo: float
    hi: float

    @classmethod
    def from_toml(cls, value, key: str) -> "Range":
        if isinstance(value, bool):
            raise ConfigError(f"{key} = {value!r}: must be a number or a pair [lo, hi]")
        if isinstance(value, (int, float)):
            value = [value, value]
        if (not isinstance(value, list) or len(value) != 2
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
            raise ConfigError(f"{key} = {value!r}: must be a number or a pair [lo, hi]")
        lo, hi = (float(v) for v in value)
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ConfigError(f"{key} = {value!r}: must be finite")
        if lo > hi:
            raise ConfigError(f"{key} = {value!r}: lo must not exceed hi")
        return cls(lo, hi)

    @property
    def fixed(self) -> bool:
        return self.lo == self.hi


Vector4 = fixed_numbers(4, "q1, dq1, q2, dq2", "Vector4", __name__)
Pair = fixed_numbers(2, "arm, pendulum", "Pair", __name__)


@dataclass(frozen=True)
class Campaign:
    runs: int = 1000
    seed: int = 0
    duration: float = 15.0
    per_run_timeout: float = 60.0   # wall seconds a run may take before it is called hung


@dataclass(frozen=True)
class Success:
    tol: float = 1e-2       # rad: both angle errors within it over the steady window
    hold: float = 2.0       # s the run must end in balancing for
    window: float = 1.0     # s: the steady window at the end


@dataclass(frozen=True)
class Initial:
    kind: str = "touch"                          # INITIAL_KINDS: "touch": from hanging; "balance":
                                                 # from the design's equilibrium; "anywhere": any state
    touch_q2: Range = Range(-0.15, 0.15)         # pendulum angle offset from hanging, rad
    touch_dq2: Range = Range(0.1, 1.0)           # |pendulum rate|, rad/s, either sign
    kick_time: float = -1.0                      # s; < 0: no kick
    kick_dq1: Range = Range(0.0, 0.0)            # rate impulses added at kick_time, rad/s
    kick_dq2: Range = Range(0.0, 0.0)
    kick_either_sign: bool = False               # each kick's sign drawn (+ or - the drawn value)
    # "anywhere": both angles uniform over a turn [-pi, pi), rates uniform in +-these
    anywhere_dq1: float = 6.0                    # rad/s, arm
    anywhere_dq2: float = 12.0                   # rad/s, pendulum (relative rate dq2)


@dataclass(frozen=True)
class Spreads:
    """Per-parameter relative spreads; a parameter not named (NaN: a file cannot say
    it) takes truth.spread; friction b1, b2 take 0 unless named (their extra is
    truth.friction's)."""
    m1: float = math.nan
    l1: float = math.nan
    lc1: float = math.nan
    I1: float = math.nan
    b1: float = 0.0
    m2: float = math.nan
    l2: float = math.nan
    lc2: float = math.nan
    I2: float = math.nan
    b2: float = 0.0


@dataclass(frozen=True)
class Base:
    """The values the truth is centred on (the spreads act about them), in the
    configuration's units; a parameter not named (NaN: a file cannot say it) is the
    design's. Lets a campaign's rigs be another plant than the one designed for."""
    m1: float = math.nan
    l1: float = math.nan
    lc1: float = math.nan
    I1: float = math.nan
    b1: float = math.nan
    m2: float = math.nan
    l2: float = math.nan
    lc2: float = math.nan
    I2: float = math.nan
    b2: float = math.nan


@dataclass(frozen=True)
class Friction:
    viscous1: Range = Range(0.0, 0.0)    # N m s added to the arm's b1
    viscous2: Range = Range(0.0, 0.0)    # N m s added to the pendulum's b2
    coulomb1: Range = Range(0.0, 0.0)    # N m, arm
    coulomb2: Range = Range(0.0, 0.0)    # N m, pendulum
    width: float = 0.01                  # rad/s of the smooth sign tanh(dq / width)


@dataclass(frozen=True)
class Actuator:
    offset: Range = Range(0.0, 0.0)      # N m added to every torque
    deadband: float = 0.0                # N m
    delay: int = 0                       # samples


@dataclass(frozen=True)
class Truth:
    spread: float = 0.0                  # relative, every physical parameter (Spreads overrides)
    distribution: str = "uniform"        # "uniform": factor in [1-s, 1+s]; "normal": 1 + s N(0,1), clipped at 3 s
    spreads: Spreads = field(default_factory=Spreads)
    base: Base = field(default_factory=Base)
    friction: Friction = field(default_factory=Friction)
    actuator: Actuator = field(default_factory=Actuator)


@dataclass(frozen=True)
class Measurement:
    kind: str = "state"                  # "state": the full state; "encoder": angles only
    counts: Pair = Pair((8000.0, 8000.0))   # counts per revolution (encoder)
    random_zero: bool = True             # each run's encoders start at a random fraction of a count
    noise: Vector4 = Vector4((0.0, 0.0, 0.0, 0.0))   # std per state (encoder: angles only)
    delay: int = 0                       # samples
    angle_offset1: Range = Range(0.0, 0.0)   # rad: the arm sensor's zero error (drawn per run)
    angle_offset2: Range = Range(0.0, 0.0)   # rad: the pendulum sensor's zero error
    rate_filter: float = 0.0             # s: low-pass time constant on the differenced rates
    rates: str = "controller"            # encoder: "controller": the angles go to the controller's
                                         # angle step (its [estimator]); "chain": the rig differences
                                         # them (rate_filter) and hands over the full state
    # glitches of the encoder angles (kind = "encoder", rates = "controller"), drawn per
    # sample from the run's own glitch stream; 0: none (the stream is never drawn from)
    glitch_rate: float = 0.0             # single-sample jumps of one angle per second
    glitch_size: Range = Range(0.5, 2.0)   # rad: a jump's size, either sign
    nonfinite_rate: float = 0.0          # single non-finite samples of one angle per second
                                         # (NaN, +-inf or +-1e300)
    dropout_rate: float = 0.0            # dropouts per second: both angles NaN
    dropout_length: float = 0.05         # s: a dropout's longest (uniform from one sample)
    freeze_rate: float = 0.0             # frozen spans per second: the last angles repeated
    freeze_length: float = 0.05          # s: a span's longest (uniform from one sample)


@dataclass(frozen=True)
class Names2:
    """Two column names of the runs table."""
    v: tuple

    @classmethod
    def from_toml(cls, value, key: str) -> "Names2":
        if (not isinstance(value, list) or len(value) != 2
                or not all(isinstance(v, str) for v in value)):
            raise ConfigError(f"{key} = {value!r}: must name two columns, e.g. [\"m2\", \"b2\"]")
        return cls(tuple(value))


@dataclass(frozen=True)
class Report:
    map: Names2 = Names2(("m2", "b2"))   # two drawn columns for the success map


@dataclass(frozen=True)
class Route:
    """A route campaign (python/pendubot/nmpc/route_campaign.py): the configuration's NMPC
    moving the rig leg by leg (nmpc/route.py's rules); legs "" = not a route scenario."""
    legs: str = ""                      # e.g. "down-down,mid,up-up,up-down,mid"
    dwell: Range = Range(1.0, 1.0)      # s held at each reached leg, drawn per leg and run
    settle: float = 0.5                 # s within the tolerances that count as reached
    tol_angle: float = 0.05             # rad, both angles (wrapped)
    tol_rate: float = 0.5               # rad/s, both rates
    leg_timeout: float = 10.0           # s a leg may take to be reached


@dataclass(frozen=True)
class Scenario:
    name: str
    campaign: Campaign = field(default_factory=Campaign)
    success: Success = field(default_factory=Success)
    initial: Initial = field(default_factory=Initial)
    truth: Truth = field(default_factory=Truth)
    measurement: Measurement = field(default_factory=Measurement)
    report: Report = field(default_factory=Report)
    route: Route = field(default_factory=Route)
    source: str = "<dict>"

    @property
    def is_route(self) -> bool:
        return bool(self.route.legs)

    def with_runs(self, runs: int) -> "Scenario":
        return dataclasses.replace(self, campaign=dataclasses.replace(self.campaign, runs=runs))


def load_scenario(path) -> Scenario:
    p = Path(path)
    return scenario_from_dict(read_toml(p, "the scenario"), name=p.stem, source=str(p))


def scenario_from_dict(raw: dict, name: str = "scenario", source: str = "<dict>") -> Scenario:
    sections = {f.name: f.type for f in dataclasses.fields(Scenario)
                if f.name not in ("name", "source")}
    for key in raw:
        if key not in sections:
            raise ConfigError(f"{key}: unknown section (known: {', '.join(sections)})")
    parts = {}
    for fname in sections:
        cls = {"campaign": Campaign, "success": Success, "initial": Initial, "truth": Truth,
               "measurement": Measurement, "report": Report, "route": Route}[fname]
        parts[fname] = build_section(cls, raw.get(fname, {}), fname + ".")
    sc = Scenario(name=name, source=source, **parts)
    _validate(sc)
    _validate_route(sc, raw.get("route"), raw)
    return sc


def _require(cond: bool, key: str, value, why: str) -> None:
    if not cond:
        raise ConfigError(f"{key} = {value!r}: {why}")


def _range_in(r: Range, key: str, lo: float, hi: float, why: str) -> None:
    _require(lo <= r.lo and r.hi <= hi, key, [r.lo, r.hi], why)


def _validate(sc: Scenario) -> None:
    c = sc.campaign
    _require(1 <= c.runs <= 10_000_000, "campaign.runs", c.runs, "must be in [1, 10000000]")
    _require(0 <= c.seed < 2**63, "campaign.seed", c.seed, "must be in [0, 2**63)")
    _require(0 < c.duration <= 3600, "campaign.duration", c.duration, "must be in (0, 3600] s")
    _require(0 < c.per_run_timeout <= 3600, "campaign.per_run_timeout", c.per_run_timeout,
             "must be in (0, 3600] s")
    s = sc.success
    _require(0 < s.tol <= 3.2, "success.tol", s.tol, "must be in (0, pi] rad")
    _require(0 <= s.hold <= c.duration, "success.hold", s.hold,
             f"must be in [0, campaign.duration = {c.duration!r}]")
    _require(0 < s.window <= min(c.duration, 200.0), "success.window", s.window,
             "must be in (0, min(campaign.duration, 200)] s")
    i = sc.initial
    _require(i.kind in INITIAL_KINDS, "initial.kind", i.kind,
             "must be one of " + ", ".join(f'"{k}"' for k in INITIAL_KINDS))
    _range_in(i.touch_q2, "initial.touch_q2", -math.pi, math.pi, "must lie within [-pi, pi] rad")
    _range_in(i.touch_dq2, "initial.touch_dq2", 0.0, 50.0,
              "is a |rate| range: must lie within [0, 50] rad/s")
    _require(i.kick_time < c.duration, "initial.kick_time", i.kick_time,
             f"must be before the end (campaign.duration = {c.duration!r}); < 0 for no kick")
    _require(i.kick_time < 0 or i.kind == "balance", "initial.kick_time", i.kick_time,
             'a kick disturbs balancing: only with initial.kind = "balance"')
    for k in ("kick_dq1", "kick_dq2"):
        _range_in(getattr(i, k), f"initial.{k}", -100.0, 100.0, "must lie within [-100, 100] rad/s")
    for k in ("anywhere_dq1", "anywhere_dq2"):
        v = getattr(i, k)
        _require(0.0 <= v <= 50.0, f"initial.{k}", v, "is a |rate| bound: must be in [0, 50] rad/s")
    t = sc.truth
    _require(t.distribution in ("uniform", "normal"), "truth.distribution", t.distribution,
             'must be "uniform" or "normal"')
    top = 0.95 if t.distribution == "uniform" else 0.3
    why = (f"must be in [0, {top}] (a {t.distribution} spread must keep every parameter "
           "positive)")
    _require(0 <= t.spread <= top, "truth.spread", t.spread, why)
    for name in SPREAD_PARAMS:
        v = getattr(t.spreads, name)
        if not math.isnan(v):
            _require(0 <= v <= top, f"truth.spreads.{name}", v, why)
    for name in SPREAD_PARAMS:
        v = getattr(t.base, name)
        if not math.isnan(v):
            low, what = (0.0, ">= 0") if name in ("b1", "b2") else (1e-12, "> 0")
            _require(math.isfinite(v) and low <= v <= 1e3, f"truth.base.{name}", v,
                     f"must be finite, {what} and at most 1000")
    b = {n: getattr(t.base, n) for n in SPREAD_PARAMS}
    for c, l in (("lc1", "l1"), ("lc2", "l2")):
        if not (math.isnan(b[c]) or math.isnan(b[l])):
            _require(b[c] <= b[l], f"truth.base.{c}", b[c], f"must not exceed truth.base.{l} = {b[l]!r}")
    f = t.friction
    for k in ("viscous1", "viscous2", "coulomb1", "coulomb2"):
        _range_in(getattr(f, k), f"truth.friction.{k}", 0.0, 10.0,
                  "must lie within [0, 10] (friction is not negative)")
    _require(1e-6 <= f.width <= 10, "truth.friction.width", f.width, "must be in [1e-6, 10] rad/s")
    a = t.actuator
    _range_in(a.offset, "truth.actuator.offset", -10.0, 10.0, "must lie within [-10, 10] N m")
    _require(0 <= a.deadband <= 10, "truth.actuator.deadband", a.deadband, "must be in [0, 10] N m")
    _require(0 <= a.delay <= 16, "truth.actuator.delay", a.delay, "must be in [0, 16] samples")
    m = sc.measurement
    _require(m.kind in ("state", "encoder"), "measurement.kind", m.kind,
             'must be "state" or "encoder"')
    for v in m.counts.v:
        _require(v == int(v) and 4 <= v <= 2**31, "measurement.counts", list(m.counts.v),
                 "must be whole counts per revolution in [4, 2**31]")
    for v in m.noise.v:
        _require(0 <= v <= 10, "measurement.noise", list(m.noise.v), "each std must be in [0, 10]")
    _require(0 <= m.delay <= 16, "measurement.delay", m.delay, "must be in [0, 16] samples")
    for k in ("angle_offset1", "angle_offset2"):
        _range_in(getattr(m, k), f"measurement.{k}", -0.5, 0.5, "must lie within [-0.5, 0.5] rad")
    _require(0 <= m.rate_filter <= 10, "measurement.rate_filter", m.rate_filter,
             "must be in [0, 10] s (0: no filter)")
    _require(m.rates in ("controller", "chain"), "measurement.rates", m.rates,
             'must be "controller" (the angle step) or "chain" (the rig differences)')
    _require((m.kind == "encoder" and m.rates == "chain") or m.rate_filter == 0,
             "measurement.rate_filter", m.rate_filter,
             'filters the rig\'s differenced rates: only with kind = "encoder", rates = "chain"')
    rates = ("glitch_rate", "nonfinite_rate", "dropout_rate", "freeze_rate")
    for k in rates:
        _require(0 <= getattr(m, k) <= 10, f"measurement.{k}", getattr(m, k),
                 "must be in [0, 10] per second (0: none)")
    _range_in(m.glitch_size, "measurement.glitch_size", 0.0, 100.0,
              "must lie within [0, 100] rad")
    for k in ("dropout_length", "freeze_length"):
        _require(0 < getattr(m, k) <= 10, f"measurement.{k}", getattr(m, k), "must be in (0, 10] s")
    for k in rates:
        _require(getattr(m, k) == 0 or (m.kind == "encoder" and m.rates == "controller"),
                 f"measurement.{k}", getattr(m, k),
                 'glitches are of the encoder angles the angle step gets: only with '
                 'kind = "encoder", rates = "controller"')
    _require(sc.report.map.v[0] != sc.report.map.v[1], "report.map", list(sc.report.map.v),
             "must name two different columns")
    for v in sc.report.map.v:
        _require(v in DRAWN_COLUMNS, "report.map", list(sc.report.map.v),
                 f"{v!r} is not a drawn column (known: {', '.join(DRAWN_COLUMNS)})")


def _validate_route(sc: Scenario, raw_route: dict | None = None, raw: dict | None = None) -> None:
    r = sc.route
    if not r.legs:
        _require(not raw_route, "route.legs", r.legs,
                 "a [route] table needs its legs (e.g. \"down-down,mid,up-up\")")
        return
    # a route is judged leg by leg on [route]'s tolerances: a [success] or [report] table
    # would be silently ignored
    for section in ("success", "report"):
        _require(not (raw or {}).get(section), section, sorted((raw or {}).get(section, {})),
                 f"not for a route scenario ([route]'s settle, tol_angle, tol_rate and "
                 f"leg_timeout judge it): remove the [{section}] table")
    from pendubot_codegen.task import EQUILIBRIA
    names = [n.strip() for n in r.legs.split(",")]
    for n in names:
        _require(n in EQUILIBRIA, "route.legs", r.legs,
                 f"{n!r} is not an equilibrium (known: {', '.join(EQUILIBRIA)})")
    _require(len(names) >= 2, "route.legs", r.legs, "needs a start and at least one more equilibrium")
    for a, b in zip(names, names[1:]):
        _require(a != b, "route.legs", r.legs, f"{a!r} twice in a row (a leg must move)")
    # "touch": at the route's first equilibrium, touched; "anywhere": any state, the first
    # leg (from the first equilibrium's name) flown from there ("balance" has no meaning:
    # a route's first leg starts where no design balances)
    _require(sc.initial.kind in ("touch", "anywhere"), "initial.kind", sc.initial.kind,
             'a route starts at its first equilibrium touched ("touch") or from any state '
             '("anywhere")')
    _range_in(r.dwell, "route.dwell", 0.0, 600.0, "must lie within [0, 600] s")
    for key, lo, hi in (("settle", 0.0, 60.0), ("tol_angle", 1e-6, math.pi),
                        ("tol_rate", 1e-6, 100.0), ("leg_timeout", 0.01, 3600.0)):
        v = getattr(r, key)
        _require(math.isfinite(v) and lo <= v <= hi, f"route.{key}", v, f"must be in [{lo:g}, {hi:g}]")
    _require(r.settle < r.leg_timeout, "route.settle", r.settle,
             f"must be below route.leg_timeout = {r.leg_timeout!r} (a leg is reached only after it)")
    m = sc.measurement
    _require(not (m.kind == "encoder" and m.rates == "chain"), "measurement.rates", m.rates,
             'a route\'s NMPC gets the estimator\'s state: "controller" (the angle step)')

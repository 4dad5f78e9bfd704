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

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or not physical."""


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
class Solver:
    """The balancing QP's solver. backend "daqp": a dual active-set method, exact
    (primal_tol is its feasibility tolerance); "osqp": ADMM, with the eps_*, rho,
    sigma, alpha, scaling and check_termination settings. max_iter caps both."""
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


@dataclass(frozen=True)
class Config:
    plant: Plant
    mpc: Mpc
    swingup: SwingUp = field(default_factory=SwingUp)
    switching: Switching = field(default_factory=Switching)
    solver: Solver = field(default_factory=Solver)
    simulation: Simulation = field(default_factory=Simulation)
    source: str = field(default="<dict>", compare=False)


# --- loading -----------------------------------------------------------------

def default_config_path() -> Path:
    """The packaged paper configuration (also reachable as configs/paper.toml)."""
    return Path(str(resources.files("pendubot_codegen") / "configs" / "paper.toml"))


def load_config(path: str | Path | None = None) -> Config:
    """Read a TOML file (the paper's configuration when `path` is None) into a `Config`."""
    p = Path(path) if path is not None else default_config_path()
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read configuration ({exc.strerror})") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc})") from None
    return config_from_dict(raw, source=str(p))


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


def _validate(cfg: Config) -> None:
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
    Qa = m.Q_array
    _require(np.allclose(Qa, Qa.T, rtol=0, atol=1e-12 * max(1.0, np.abs(Qa).max())),
             "mpc.Q", [list(r) for r in Q], "must be symmetric")
    _require(np.linalg.eigvalsh(Qa).min() >= -1e-12 * max(1.0, np.abs(Qa).max()),
             "mpc.Q", [list(r) for r in Q], "must be positive semi-definite")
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

    so = cfg.solver
    for name in ("eps_abs", "eps_rel", "rho", "sigma"):
        v = getattr(so, name)
        _require(v > 0, f"solver.{name}", v, "must be > 0")
    _require(0 < so.alpha < 2, "solver.alpha", so.alpha, "must be in (0, 2)")
    _require(so.backend in ("daqp", "osqp"), "solver.backend", so.backend, 'must be "daqp" or "osqp"')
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

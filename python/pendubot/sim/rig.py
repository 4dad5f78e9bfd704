"""One run of a campaign: the drawn rig (a pure function of scenario and index),
and the Python reference of what runtime_c/sim/pdb_rig.c does with it.

`draw_run(scenario, cfg, index)` gives a `RunSpec`: the truth plant's parameters,
the actuator and the measurement chain of that run, its start and its kick. The
random numbers come from numpy's SeedSequence([seed, index]) only, never from a
worker or the clock, so any machine, in any order, draws the same rig.

`simulate_rig` and `rig_metrics` are the reference the C is checked against: the
same chain and the same figures, written again in Python (the truth plant is the
CasADi function the C was generated from, the controller any with `step(x)`).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from pendubot_codegen import task
from pendubot_codegen.config import Config, ConfigError
from pendubot_codegen.model import EQUILIBRIA, TRUTH_PARAMS

from pendubot.reference.supervisor import BALANCING, SWINGUP
from .scenario import SPREAD_PARAMS, Scenario

MAX_DELAY = 16          # PDB_RIG_MAX_DELAY
MAX_WINDOW = 20000      # PDB_RIG_MAX_WINDOW
INJECT = {"none": 0, "crash": 1, "hang": 2, "nonfinite": 3}

#: Failure classes, in the C's numbering, then the two the campaign sees from outside.
CLASSES = ("success", "never_switched", "fell", "limit_cycle", "not_settled", "nonfinite",
           "caught_late", "crashed", "hung")


@dataclass(frozen=True)
class RunSpec:
    """pdb_rig_spec_t, field for field."""
    index: int
    duration: float
    p: tuple                 # TRUTH_PARAMS order
    offset: float
    deadband: float
    act_delay: int
    meas_kind: int           # 0 state, 1 encoder
    counts: tuple
    zero: tuple
    angle_offset: tuple      # rad, the sensors' zero error
    noise: tuple
    meas_delay: int
    rate_tau: float
    angle_step: int          # 1: angles to the controller's angle step (its estimator)
    noise_seed: int
    x0: tuple
    start_mode: int
    kick_k: int
    kick: tuple
    tol: float
    hold: float
    window: float
    inject: int = 0
    # the glitches of the encoder angles (pdb_rig.h; their own stream)
    glitch_seed: int = 0
    glitch_rate: float = 0.0
    glitch_size: tuple = (0.0, 0.0)
    nonfinite_rate: float = 0.0
    dropout_rate: float = 0.0
    dropout_max: int = 1
    freeze_rate: float = 0.0
    freeze_max: int = 1

    def line(self) -> str:
        """The run as pdb_campaign reads it: key=value, floats by repr (they round-trip)."""
        def num(v):
            return repr(float(v)) if isinstance(v, float) else str(int(v))
        parts = []
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            parts.append(f"{f.name}=" + (",".join(num(x) for x in v) if isinstance(v, tuple)
                                         else num(v)))
        return " ".join(parts)

    def drawn(self) -> dict:
        """The drawn values, as the runs table holds them."""
        p = dict(zip(TRUTH_PARAMS, self.p))
        out = {k: p[k] for k in SPREAD_PARAMS}
        out.update(coulomb1=p["coulomb1"], coulomb2=p["coulomb2"], offset=self.offset,
                   zero1=self.zero[0], zero2=self.zero[1], angle_offset1=self.angle_offset[0],
                   angle_offset2=self.angle_offset[1])
        return out


def draw_run(sc: Scenario, cfg: Config, index: int, inject: str = "none") -> RunSpec:
    """Run `index` of scenario `sc` for a controller designed from `cfg` (pure)."""
    if not 0 <= index < 2**62:
        raise ConfigError(f"run index = {index!r}: must be in [0, 2**62)")
    T = cfg.mpc.T
    K = math.floor(sc.campaign.duration / T + 0.5)
    for key, v in (("campaign.duration", sc.campaign.duration), ("success.window", sc.success.window)):
        if math.floor(v / T + 0.5) < 1:
            raise ConfigError(f"{key} = {v!r}: shorter than one sample (T = {T!r})")
    for key, v in (("success.window", sc.success.window), ("success.hold", sc.success.hold)):
        if math.floor(v / T + 0.5) > MAX_WINDOW:
            raise ConfigError(f"{key} = {v!r}: more than {MAX_WINDOW} samples of T = {T!r}")
    if sc.initial.kick_time >= 0 and round(sc.initial.kick_time / T) >= K:
        raise ConfigError(f"initial.kick_time = {sc.initial.kick_time!r}: falls on or after the "
                          f"last sample of campaign.duration = {sc.campaign.duration!r}")
    rng = np.random.default_rng(np.random.SeedSequence([sc.campaign.seed, index]))
    t = sc.truth
    plant = cfg.plant
    true = {}
    for name in SPREAD_PARAMS:   # one draw per parameter, always: the stream layout is fixed
        s = getattr(t.spreads, name)
        s = t.spread if math.isnan(s) else s
        if t.distribution == "uniform":
            factor = rng.uniform(1.0 - s, 1.0 + s)
        else:
            factor = 1.0 + s * float(np.clip(rng.standard_normal(), -3.0, 3.0))
        centre = getattr(t.base, name)    # [truth.base], else the design's value
        true[name] = (getattr(plant, name) if math.isnan(centre) else centre) * float(factor)
    f = t.friction
    true["b1"] += float(rng.uniform(f.viscous1.lo, f.viscous1.hi))
    true["b2"] += float(rng.uniform(f.viscous2.lo, f.viscous2.hi))
    c1 = float(rng.uniform(f.coulomb1.lo, f.coulomb1.hi))
    c2 = float(rng.uniform(f.coulomb2.lo, f.coulomb2.hi))
    offset = float(rng.uniform(t.actuator.offset.lo, t.actuator.offset.hi))
    ini = sc.initial
    tq2 = float(rng.uniform(ini.touch_q2.lo, ini.touch_q2.hi))
    tdq2 = float(rng.uniform(ini.touch_dq2.lo, ini.touch_dq2.hi)) * (1.0 if rng.random() < 0.5 else -1.0)
    kdq1 = float(rng.uniform(ini.kick_dq1.lo, ini.kick_dq1.hi))
    kdq2 = float(rng.uniform(ini.kick_dq2.lo, ini.kick_dq2.hi))
    m = sc.measurement
    zero = (float(rng.random()), float(rng.random())) if m.random_zero else (0.0, 0.0)
    noise_seed = int(rng.integers(0, 2**63))
    angle_offset = (float(rng.uniform(m.angle_offset1.lo, m.angle_offset1.hi)),
                    float(rng.uniform(m.angle_offset2.lo, m.angle_offset2.hi)))
    # drawn after everything else, so that the scenarios before them draw the same runs
    anywhere = (float(rng.uniform(-math.pi, math.pi)), float(rng.uniform(-1.0, 1.0)) * ini.anywhere_dq1,
                float(rng.uniform(-math.pi, math.pi)), float(rng.uniform(-1.0, 1.0)) * ini.anywhere_dq2)
    signs = [1.0 if rng.random() < 0.5 else -1.0 for _ in range(2)]
    if ini.kick_either_sign:
        kdq1, kdq2 = signs[0] * kdq1, signs[1] * kdq2
    if ini.kind == "touch":
        x0 = np.array(EQUILIBRIA["down-down"], float)
        x0[2] += tq2
        x0[3] += tdq2
        start = SWINGUP
    elif ini.kind == "anywhere":
        x0, start = np.array(anywhere, float), SWINGUP
    else:
        x0, start = task.x_ref(cfg.task.equilibrium), BALANCING
    p = tuple(float(true[k]) if k in true else float(getattr(plant, k)) for k in TRUTH_PARAMS[:11])
    p += (c1, c2, float(f.width))
    kick_k = int(round(ini.kick_time / T)) if ini.kick_time >= 0 else -1
    glitch_seed = int(rng.integers(0, 2**63))   # the last draw: the runs before it unchanged
    return RunSpec(
        index=index, duration=sc.campaign.duration, p=p, offset=offset,
        deadband=t.actuator.deadband, act_delay=t.actuator.delay,
        meas_kind=1 if m.kind == "encoder" else 0, counts=m.counts.v, zero=zero,
        angle_offset=angle_offset,
        noise=m.noise.v, meas_delay=m.delay, rate_tau=m.rate_filter,
        angle_step=int(m.kind == "encoder" and m.rates == "controller"), noise_seed=noise_seed,
        x0=tuple(float(v) for v in x0), start_mode=start, kick_k=kick_k,
        kick=(0.0, kdq1, 0.0, kdq2), tol=sc.success.tol, hold=sc.success.hold,
        window=sc.success.window, inject=INJECT[inject], glitch_seed=glitch_seed,
        glitch_rate=m.glitch_rate, glitch_size=(m.glitch_size.lo, m.glitch_size.hi),
        nonfinite_rate=m.nonfinite_rate, dropout_rate=m.dropout_rate,
        dropout_max=max(1, int(math.floor(m.dropout_length / T + 0.5))),
        freeze_rate=m.freeze_rate, freeze_max=max(1, int(math.floor(m.freeze_length / T + 0.5))))


def drawn_row(spec: RunSpec, sc: Scenario) -> dict:
    """The runs table's parameter columns of one run."""
    row = spec.drawn()
    x0 = spec.x0
    row["touch_q2"] = x0[2] - EQUILIBRIA["down-down"][2] if sc.initial.kind == "touch" else 0.0
    row["touch_dq2"] = x0[3] if sc.initial.kind == "touch" else 0.0
    row["kick_dq1"], row["kick_dq2"] = spec.kick[1], spec.kick[3]
    row.update(zip(("start_q1", "start_dq1", "start_q2", "start_dq2"), x0))
    return row


# --- the reference of pdb_rig.c ---------------------------------------------------

_M64 = (1 << 64) - 1


class Xoshiro256:
    """xoshiro256** seeded by splitmix64, as pdb_rng_* in pdb_rig.c."""

    def __init__(self, seed: int):
        x = seed & _M64
        self.s = []
        for _ in range(4):
            x = (x + 0x9E3779B97F4A7C15) & _M64
            z = x
            z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _M64
            z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _M64
            self.s.append(z ^ (z >> 31))

    @staticmethod
    def _rotl(x: int, k: int) -> int:
        return ((x << k) | (x >> (64 - k))) & _M64

    def next(self) -> int:
        s = self.s
        out = (self._rotl((s[1] * 5) & _M64, 7) * 9) & _M64
        t = (s[1] << 17) & _M64
        s[2] ^= s[0]
        s[3] ^= s[1]
        s[1] ^= s[2]
        s[0] ^= s[3]
        s[2] ^= t
        s[3] = self._rotl(s[3], 45)
        return out

    def uniform(self) -> float:
        return (self.next() >> 11) * 2.0**-53

    def normal(self) -> float:
        u1 = 1.0 - self.uniform()
        u2 = self.uniform()
        return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def _wrap(a: float) -> float:
    w = math.fmod(a + math.pi, 2.0 * math.pi)
    if w < 0:
        w += 2.0 * math.pi
    return w - math.pi


GLITCH_WINDOW = 0.5     # PDB_RIG_GLITCH_WINDOW: s after a single-sample glitch a fall counts


def glitches_on(spec: RunSpec) -> bool:
    return (spec.glitch_rate > 0 or spec.nonfinite_rate > 0 or spec.dropout_rate > 0
            or spec.freeze_rate > 0)


class _Glitches:
    """pdb_rig.c's glitch_t and glitch(): the encoder angles' glitches, sample by sample."""

    def __init__(self, spec: RunSpec, T: float):
        self.s, self.T = spec, T
        self.rng = Xoshiro256(spec.glitch_seed)
        self.drop_left = self.freeze_left = 0
        self.held = [0.0, 0.0]
        self.prev = [0.0, 0.0]

    def apply(self, k: int, y: list) -> int:
        """y's angles (y[0], y[2]) glitched in place: 1 single-sample, 2 a span starts, 0."""
        s, T = self.s, self.T
        clean = [y[0], y[2]]
        r = [self.rng.uniform() for _ in range(7)]
        if k == 0:
            self.prev = list(clean)
        what = 0
        if self.drop_left > 0:
            self.drop_left -= 1
            y[0] = y[2] = math.nan
        elif self.freeze_left > 0:
            self.freeze_left -= 1
            y[0], y[2] = self.held
        elif r[0] < s.dropout_rate * T:
            self.drop_left = int(math.floor(r[4] * float(s.dropout_max)))
            y[0] = y[2] = math.nan
            what = 2
        elif r[1] < s.freeze_rate * T:
            self.freeze_left = int(math.floor(r[4] * float(s.freeze_max)))
            self.held = list(self.prev)
            y[0], y[2] = self.held
            what = 2
        elif r[2] < s.glitch_rate * T:
            size = s.glitch_size[0] + (s.glitch_size[1] - s.glitch_size[0]) * r[5]
            y[0 if r[4] < 0.5 else 2] += -size if r[6] < 0.5 else size
            what = 1
        elif r[3] < s.nonfinite_rate * T:
            kind = int(math.floor(r[5] * 3.0))
            v = math.nan if kind == 0 else (math.inf if kind == 1 else 1e300)
            if r[6] < 0.5:
                v = -v
            y[0 if r[4] < 0.5 else 2] = v
            what = 1
        self.prev = clean
        return what


@dataclass
class RigTrajectory:
    t: np.ndarray         # K sample times
    x: np.ndarray         # K x 4 true states x_k
    y: np.ndarray         # K x 4 what the controller received at k
    u: np.ndarray         # K commanded torques
    u_applied: np.ndarray  # K torques that reached the plant over [t_k, t_k+1)
    mode: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    nonfinite: bool
    glitches: int = 0            # glitches injected
    single_glitches: tuple = ()  # the samples of the single-sample ones (jumps, non-finite)


def simulate_rig(spec: RunSpec, controller, truth_rk4, T: float, until=None) -> RigTrajectory:
    """What pdb_rig_run does, in Python: controller is the reference or the C one.
    until(k): True ends the run after sample k (a route that has finished or failed)."""
    K = int(math.floor(spec.duration / T + 0.5))
    rng = Xoshiro256(spec.noise_seed)
    controller.reset()
    if spec.start_mode == BALANCING:
        controller.set_history(BALANCING, 0.0, 0.0)
    filt = math.exp(-T / spec.rate_tau) if spec.rate_tau > 0 else 0.0
    x = np.array(spec.x0, float)
    meas, cmds = [], []
    q_prev, rate = [0.0, 0.0], [0.0, 0.0]
    rows = {k: [] for k in ("x", "y", "u", "ua", "mode", "status", "it")}
    p = np.array(spec.p, float)
    nonfinite = False
    gl = _Glitches(spec, T) if glitches_on(spec) else None
    n_glitches, singles = 0, []
    for k in range(K):
        if k == spec.kick_k:
            x = x + np.array(spec.kick)
        if spec.inject == INJECT["nonfinite"] and k == (10 if K > 10 else K - 1):
            x[1] = math.nan
        n = [rng.normal() for _ in range(4)]
        if spec.meas_kind == 0:
            ym = [float(x[i]) + spec.noise[i] * n[i] for i in range(4)]
            ym[0] += spec.angle_offset[0]
            ym[2] += spec.angle_offset[1]
        else:
            ym = [0.0] * 4
            for i in range(2):
                res = 2.0 * math.pi / spec.counts[i]
                a = float(x[2 * i]) + spec.angle_offset[i] + spec.noise[2 * i] * n[2 * i]
                q = res * (math.floor(a / res + spec.zero[i]) - spec.zero[i]) if math.isfinite(a) else a
                d = 0.0 if k == 0 else (q - q_prev[i]) / T
                rate[i] = 0.0 if k == 0 else filt * rate[i] + (1.0 - filt) * d
                q_prev[i] = q
                ym[2 * i], ym[2 * i + 1] = q, rate[i]
        if gl is not None:
            g = gl.apply(k, ym)
            n_glitches += g != 0
            if g == 1:
                singles.append(k)
        meas.append(ym)
        y = meas[k - spec.meas_delay if k >= spec.meas_delay else 0]
        if spec.angle_step:
            r = controller.step_angles(np.array([y[0], y[2]]))
            y = list(controller.estimate())
        else:
            r = controller.step(np.array(y))
        cmds.append(r.u)
        u = cmds[k - spec.act_delay] if k >= spec.act_delay else 0.0
        if spec.deadband > 0:
            u = 0.0 if abs(u) <= spec.deadband else u - math.copysign(spec.deadband, u)
        ua = u + spec.offset
        for key, v in (("x", x.copy()), ("y", list(y)), ("u", r.u), ("ua", ua), ("mode", r.mode),
                       ("status", int(r.status)), ("it", r.iterations)):
            rows[key].append(v)
        xn = np.asarray(truth_rk4(x, ua, p, T)).reshape(4)
        if not (np.all(np.isfinite(xn)) and math.isfinite(ua)):
            nonfinite = True
            break
        x = xn
        if until is not None and until(k):
            break
    n = len(rows["u"])
    return RigTrajectory(t=np.arange(n) * T, x=np.array(rows["x"]).reshape(n, 4),
                         y=np.array(rows["y"]).reshape(n, 4), u=np.array(rows["u"]),
                         u_applied=np.array(rows["ua"]), mode=np.array(rows["mode"], int),
                         status=np.array(rows["status"], int), iterations=np.array(rows["it"], int),
                         nonfinite=nonfinite, glitches=n_glitches, single_glitches=tuple(singles))


def reference_angles(cfg: Config) -> tuple[float, float]:
    """(q1*, q2*) of the configuration's task: what a run's angle errors are about."""
    x = task.x_ref(cfg.task.equilibrium)
    return float(x[0]), float(x[2])


def rig_metrics(tr: RigTrajectory, spec: RunSpec, T: float, q_ref: tuple[float, float]) -> dict:
    """The figures of one run, as pdb_rig.c reports them (its docstring says which);
    q_ref: the equilibrium's angles (reference_angles)."""
    K = int(math.floor(spec.duration / T + 0.5))
    W = min(int(math.floor(spec.window / T + 0.5)), K)
    H = min(int(math.floor(spec.hold / T + 0.5)), K)
    bal = tr.mode == BALANCING
    prev = np.concatenate([[spec.start_mode == BALANCING], bal[:-1]])
    entries = np.flatnonzero(bal & ~prev)
    exits = np.flatnonzero(~bal & prev)
    out = {"samples": len(tr.u), "catches": len(entries), "falls": len(exits),
           "max_abs_u": float(np.abs(tr.u).max()) if len(tr.u) else 0.0,
           "qp_iter_max": int(tr.iterations.max()) if len(tr.u) else 0,
           "status_counts": [int(np.count_nonzero(tr.status == s)) for s in range(7)]}
    win = math.floor(GLITCH_WINDOW / T + 0.5)
    g = np.array(tr.single_glitches, int)
    out["glitches"] = tr.glitches
    out["glitch_falls"] = sum(bool(np.any((g <= e) & (e - g <= win))) for e in exits)
    out["switch_time"] = (0.0 if spec.start_mode == BALANCING
                          else (float(entries[0] * T) if len(entries) else math.nan))
    nan2 = [math.nan, math.nan]
    out.update(settling_time=math.nan, kick_recovery=math.nan, chatter=math.nan,
               max_err=nan2, rms_err=nan2, p2p_err=nan2, flips=[0, 0])
    if tr.nonfinite:
        out["class"] = "nonfinite"
        return out
    e = np.array([[_wrap(x[0] - q_ref[0]), _wrap(x[2] - q_ref[1])] for x in tr.x])
    L = max(W, H)
    win, osc = e[K - W:], e[K - L:]
    out["max_err"] = np.abs(win).max(axis=0).tolist()
    out["rms_err"] = np.sqrt((win**2).mean(axis=0)).tolist()
    out["p2p_err"] = (win.max(axis=0) - win.min(axis=0)).tolist()
    flips = []
    for j in range(2):   # a Schmitt trigger about the mean of the oscillation window
        d = osc[:, j] - osc[:, j].mean()
        band = max(spec.tol / 4.0, (osc[:, j].max() - osc[:, j].min()) / 4.0)
        side, n = 0, 0
        for v in d:
            if v > band and side <= 0:
                n += side < 0
                side = 1
            elif v < -band and side >= 0:
                n += side > 0
                side = -1
        flips.append(int(n))
    out["flips"] = flips
    kk = np.arange(K)
    both = (kk > K - W) & bal & prev
    du = np.diff(np.concatenate([[0.0], tr.u]))
    out["chatter"] = float(np.sqrt(np.mean(du[both] ** 2))) if both.any() else math.nan
    last_entry = (int(entries[-1]) if len(entries) else (0 if spec.start_mode == BALANCING else -1))
    last_fall = int(exits[-1]) if len(exits) else -1
    bad = ~bal | (np.abs(e) > spec.tol).any(axis=1)
    if len(entries) == 0 and spec.start_mode != BALANCING:
        cls = "never_switched"
    elif not bal[-1]:
        cls = "fell"
    elif last_entry > K - H:
        cls = "caught_late"
    elif max(out["max_err"]) <= spec.tol:
        cls = "success"
        out["settling_time"] = float((np.flatnonzero(bad)[-1] + 1 if bad.any() else 0) * T)
    elif max(flips) >= 3:
        cls = "limit_cycle"
    else:
        cls = "not_settled"
    out["class"] = cls
    if 0 <= spec.kick_k < K and bal[-1] and cls not in ("fell", "caught_late"):
        out["kick_recovery"] = float((last_entry - spec.kick_k) * T) if last_fall >= spec.kick_k else 0.0
    return out

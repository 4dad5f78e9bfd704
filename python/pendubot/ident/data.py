"""The rig's data: one CSV per experiment with columns t, q1, q2, u.

t in s (uniform sampling), q1 and q2 the measured angles in rad in the model's
convention (q1 from the horizontal, q2 relative to the arm), u the torque applied
over [t_k, t_k+1) in N m. Lines starting with '#' are comments (pendubot_target's
telemetry.csv has two: it is read directly). Every problem is a ConfigError of one
line that names the file, and where it helps the row and the column (the CLI: exit 2).
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pendubot_codegen.config import Config, ConfigError

COLUMNS = ("t", "q1", "q2", "u")
MIN_SAMPLES = 200             # with a held-out part, fewer do not determine nine parameters
MIN_RANGE_COUNTS = 20         # an encoder that moves less than this many counts is "not moving"
SATURATED_FRACTION = 0.02     # this share of samples pinned at the extreme value: saturated


@dataclass(frozen=True)
class Experiment:
    name: str
    t: np.ndarray      # K
    q: np.ndarray      # K x 2
    u: np.ndarray      # K
    T: float
    lines: tuple = ()  # the file's line number of each sample (default: k + 2)

    def line(self, k: int) -> int:
        return self.lines[k] if self.lines else k + 2


def read_csv(path) -> Experiment:
    """Parse one CSV (extra columns are ignored); numbers only, every value finite."""
    p = Path(path)
    try:
        fh = open(p, newline="", encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read data ({exc.strerror})") from None
    with fh:
        numbered = [(i + 1, row) for i, row in enumerate(csv.reader(fh))
                    if not (row and row[0].lstrip().startswith("#"))]
    if not numbered:
        raise ConfigError(f"{p}: empty file (need columns {', '.join(COLUMNS)})")
    lines, rows = [n for n, _ in numbered], [r for _, r in numbered]
    header = [h.strip() for h in rows[0]]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise ConfigError(f"{p}: missing column{'s' if len(missing) > 1 else ''} "
                          f"{', '.join(missing)} (need {', '.join(COLUMNS)}; found {', '.join(header) or 'none'})")
    idx = [header.index(c) for c in COLUMNS]
    data = np.empty((len(rows) - 1, 4))
    for r, row in enumerate(rows[1:]):
        line = lines[r + 1]
        if len(row) < len(header):
            raise ConfigError(f"{p}: line {line}: {len(row)} fields, the header has {len(header)}")
        for j, (c, i) in enumerate(zip(COLUMNS, idx)):
            try:
                v = float(row[i])
            except ValueError:
                raise ConfigError(f"{p}: line {line}: {c} = {row[i]!r} is not a number") from None
            if not math.isfinite(v):
                raise ConfigError(f"{p}: line {line}: {c} = {row[i].strip()} (NaN or infinite)")
            data[r, j] = v
    K = len(data)
    if K < 2:
        raise ConfigError(f"{p}: {K} samples: too short (need at least {MIN_SAMPLES})")
    dt = np.diff(data[:, 0])
    T = float(np.median(dt))
    if not T > 0:
        raise ConfigError(f"{p}: t does not increase")
    bad = np.flatnonzero(np.abs(dt - T) > 1e-6 * max(T, 1.0) + 1e-3 * T)
    if len(bad):
        k = int(bad[0])
        raise ConfigError(f"{p}: line {lines[k + 2]}: t = {data[k + 1, 0]!r} after {data[k, 0]!r}: "
                          f"the sampling is not uniform at T = {T:g} s")
    return Experiment(str(path), data[:, 0].copy(), data[:, 1:3].copy(), data[:, 3].copy(), T,
                      tuple(lines[1:]))


def validate(exp: Experiment, cfg: Config, counts=(8000.0, 8000.0)) -> None:
    """What makes data unusable for identification, named: too short, torque outside the
    configuration's bounds, an encoder that does not move or is pinned at its extreme."""
    K = len(exp.u)
    if K < MIN_SAMPLES:
        raise ConfigError(f"{exp.name}: {K} samples ({K * exp.T:g} s): too short (need at least "
                          f"{MIN_SAMPLES} samples)")
    m = cfg.mpc
    tol = 1e-9 * max(1.0, m.u_max - m.u_min)
    out = np.flatnonzero((exp.u < m.u_min - tol) | (exp.u > m.u_max + tol))
    if len(out):
        k = int(out[0])
        raise ConfigError(f"{exp.name}: line {exp.line(k)}: u = {float(exp.u[k])!r} outside the torque bounds "
                          f"[{m.u_min:g}, {m.u_max:g}] of {Path(cfg.source).name} "
                          f"({len(out)} samples outside)")
    for i, name in enumerate(("q1", "q2")):
        q = exp.q[:, i]
        res = 2 * math.pi / counts[i] if counts[i] > 0 else 2 * math.pi / 8000
        rng = float(q.max() - q.min())
        if rng < MIN_RANGE_COUNTS * res:
            raise ConfigError(f"{exp.name}: encoder {name} does not move (range {rng:.3g} rad, "
                              f"under {MIN_RANGE_COUNTS} counts): disconnected, or the experiment "
                              "did not excite it")
        for side, v in (("maximum", q.max()), ("minimum", q.min())):
            pinned = int(np.count_nonzero(np.abs(q - v) <= 0.5 * res))
            if pinned >= max(25, SATURATED_FRACTION * K) and _longest_run(np.abs(q - v) <= 0.5 * res) >= 10:
                raise ConfigError(f"{exp.name}: encoder {name} saturated: {pinned} samples pinned "
                                  f"at its {side} {v:.6g} rad")


def _longest_run(mask: np.ndarray) -> int:
    best = cur = 0
    for m in mask:
        cur = cur + 1 if m else 0
        best = max(best, cur)
    return best


def load(paths, cfg: Config, counts=(8000.0, 8000.0)) -> list[Experiment]:
    """Read and validate every file; all must share one sample time."""
    if not paths:
        raise ConfigError("--data: no CSV given")
    exps = [read_csv(p) for p in paths]
    for e in exps:
        validate(e, cfg, counts)
    T0 = exps[0].T
    for e in exps[1:]:
        if abs(e.T - T0) > 1e-9 * T0:
            raise ConfigError(f"{e.name}: sample time {e.T:g} s, but {exps[0].name} has {T0:g} s")
    return exps

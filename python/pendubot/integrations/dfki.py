"""DFKI's double pendulum (dfki-ric-underactuated-lab/double_pendulum, the RealAIGym
leaderboards' plant) in this toolchain's terms: their parameter file to our `Plant`
values, their state to ours and back. Pure functions; only `read_parameters` reads a file.

Their conventions: state [q1, q2, dq1, dq2], q1 absolute from hanging down (counter-
clockwise), q2 relative to link 1; I1, I2 about the joint axes; r1, r2 the distances to
the centres of mass; friction b dq + cf atan(100 dq); motor inertia Ir through gear ratio gr.
Ours: state (q1, dq1, q2, dq2), q1 from the horizontal (hanging = -pi/2), q2 relative;
I1, I2 about the centroids; lc1, lc2; viscous b1, b2 only.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pendubot_codegen.config import ConfigError

#: the keys of their model_parameters.yml this conversion needs
KEYS = ("m1", "m2", "l1", "l2", "r1", "r2", "I1", "I2", "b1", "b2", "cf1", "cf2", "Ir", "gr", "g")
#: what may be dropped (set to 0): their viscous b (ours has it, but the leaderboards
#: simulate without it), and the two terms our model cannot hold
DROPPABLE = ("b", "cf", "Ir")
#: the terms our model has no place for: refused unless dropped
UNMODELLED = ("cf", "Ir")


def parse_parameters(text: str, source: str = "<text>") -> dict:
    """Their flat `key: value` YAML as a dict of floats (their files have no nesting;
    '#' comments and blank lines skipped). A line of another form names itself."""
    out = {}
    for n, line in enumerate(text.splitlines(), 1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        key, sep, value = s.partition(":")
        key, value = key.strip(), value.strip()
        if not sep or not key or not value:
            raise ConfigError(f"{source}:{n} = {line.strip()!r}: not a 'key: value' line")
        try:
            v = float(value)
        except ValueError:
            raise ConfigError(f"{source}:{n}: {key} = {value!r}: must be a number") from None
        if not math.isfinite(v):
            raise ConfigError(f"{source}:{n}: {key} = {value!r}: must be finite")
        if key in out:
            raise ConfigError(f"{source}:{n}: {key} = {value!r}: given twice")
        out[key] = v
    return out


def read_parameters(path) -> dict:
    """parse_parameters of a file; an unreadable file is a ConfigError naming it."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: cannot read the DFKI parameter file ({exc})") from None
    return parse_parameters(text, str(p))


def plant_values(params: dict, drop=()) -> dict:
    """Our [plant] values (m1 l1 lc1 I1 b1 m2 l2 lc2 I2 b2 g) from their parameters.

    I about the centroid = I about the axis - m r^2 (parallel axes); lc = r. `drop`
    (names of DROPPABLE) sets those terms to 0 first; a non-zero cf or Ir not dropped is
    refused, since our model has no Coulomb friction and no motor inertia.
    """
    for d in drop:
        if d not in DROPPABLE:
            raise ConfigError(f"drop = {d!r}: must be one of {', '.join(DROPPABLE)}")
    missing = [k for k in KEYS if k not in params]
    if missing:
        raise ConfigError(f"{missing[0]}: missing from the DFKI parameters")
    p = dict(params)
    for d in drop:
        for k in ((d,) if d == "Ir" else (d + "1", d + "2")):
            p[k] = 0.0
    for name in UNMODELLED:
        for k in ((name,) if name == "Ir" else (name + "1", name + "2")):
            if p[k] != 0.0:
                raise ConfigError(f"{k} = {p[k]!r}: our model has no "
                                  f"{'motor inertia' if name == 'Ir' else 'Coulomb friction'}; "
                                  f"drop it (--drop {name}) to import the plant without it")
    for k in ("m1", "m2", "l1", "l2", "r1", "r2", "I1", "I2", "g"):
        if p[k] <= 0:
            raise ConfigError(f"{k} = {p[k]!r}: must be > 0")
    out = {"m1": p["m1"], "l1": p["l1"], "lc1": p["r1"], "I1": p["I1"] - p["m1"] * p["r1"] ** 2,
           "b1": p["b1"], "m2": p["m2"], "l2": p["l2"], "lc2": p["r2"],
           "I2": p["I2"] - p["m2"] * p["r2"] ** 2, "b2": p["b2"], "g": p["g"]}
    for i in ("1", "2"):
        if out["I" + i] <= 0:
            raise ConfigError(f"I{i} = {p['I' + i]!r}: must exceed m{i} r{i}^2 = "
                              f"{p['m' + i] * p['r' + i] ** 2!r} (I about the joint axis)")
    return out


def params_from_plant(plant: dict, Ir: float = 0.0, gr: float = 6.0,
                      cf=(0.0, 0.0)) -> dict:
    """The inverse of plant_values (their keys from our [plant] values), for a round trip."""
    return {"m1": plant["m1"], "m2": plant["m2"], "l1": plant["l1"], "l2": plant["l2"],
            "r1": plant["lc1"], "r2": plant["lc2"],
            "I1": plant["I1"] + plant["m1"] * plant["lc1"] ** 2,
            "I2": plant["I2"] + plant["m2"] * plant["lc2"] ** 2,
            "b1": plant["b1"], "b2": plant["b2"], "cf1": cf[0], "cf2": cf[1],
            "Ir": Ir, "gr": gr, "g": plant["g"]}


def state_to_ours(x_theirs) -> np.ndarray:
    """[q1, q2, dq1, dq2] (q1 from hanging) -> (q1, dq1, q2, dq2) (q1 from the horizontal)."""
    q1, q2, dq1, dq2 = np.asarray(x_theirs, float)
    return np.array([q1 - np.pi / 2, dq1, q2, dq2])


def state_to_theirs(x_ours) -> np.ndarray:
    """The inverse of state_to_ours."""
    q1, dq1, q2, dq2 = np.asarray(x_ours, float)
    return np.array([q1 + np.pi / 2, q2, dq1, dq2])

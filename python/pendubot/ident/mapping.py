"""What the data can tell: the identifiable parameters, and the way back to Table 1.

Eqs. (4)-(5) depend on Table 1 only through theta1..theta5 (under eq. 3), g and the
friction. With the joint friction phi_i = b_i dq_i + c_i tanh(dq_i / width) of the
campaign's truth plant, the motion from measured torques determines

    theta1..theta5, b1, b2, c1, c2          (g is taken as known)

and nothing else; with a constant actuator offset (applied torque = u + offset, N m:
an amplifier's or a sensor's zero error) that is one more, `offset` (IDENT_PARAMS
holds all ten). The geometry: the eight geometric parameters of Table 1 enter through five
combinations, so three of them must come from elsewhere. l2 does not enter at all.
theta3 = m2 l1 lc2 = l1 theta5, so l1 = theta3 / theta5 *is* determined (l1 cannot be
kept: it would contradict the data). Kept from the configuration (or given, e.g.
weighed): the masses m1 and m2, and l2. Then

    l1  = theta3 / theta5
    lc2 = theta5 / m2,           I2 = theta2 - m2 lc2^2
    lc1 = (theta4 - m2 l1) / m1, I1 = theta1 - m1 lc1^2 - m2 l1^2

which reproduces theta1..theta5 exactly. The design depends only on theta1..theta5, g,
b1, b2 (and, with swingup.energy = "paper", on m2, l2, I2 directly).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from pendubot_codegen.config import ConfigError, Plant
from pendubot_codegen.model import thetas

IDENT_PARAMS = ("theta1", "theta2", "theta3", "theta4", "theta5", "b1", "b2", "c1", "c2", "offset")
UNITS = {"theta1": "kg m^2", "theta2": "kg m^2", "theta3": "kg m^2", "theta4": "kg m",
         "theta5": "kg m", "b1": "N m s", "b2": "N m s", "c1": "N m", "c2": "N m", "offset": "N m"}


def identifiable(plant: Plant, coulomb=(0.0, 0.0), offset: float = 0.0) -> dict:
    """The identifiable values of a Table-1 plant, its Coulomb frictions and an actuator
    offset."""
    out = {f"theta{i + 1}": float(v) for i, v in enumerate(thetas(plant))}
    out.update(b1=float(plant.b1), b2=float(plant.b2), c1=float(coulomb[0]), c2=float(coulomb[1]),
               offset=float(offset))
    return out


def pseudo_plant(th, g, b1, b2) -> Plant:
    """A Plant (possibly of CasADi symbols) whose thetas are th: m1 = 1, lc2 = 1,
    m2 = theta5, l1 = theta3/theta5, lc1 = theta4 - theta3, I2 = theta2 - theta5,
    I1 = theta1 - lc1^2 - theta3^2/theta5. Not physical; it lets the estimator use
    model.dynamics_expr (eqs. 4-5) as it is, with theta as the parameters."""
    t1, t2, t3, t4, t5 = th
    l1 = t3 / t5
    lc1 = t4 - t3
    return Plant(m1=1.0, l1=l1, lc1=lc1, I1=t1 - lc1**2 - t5 * l1**2, b1=b1,
                 m2=t5, l2=1.0, lc2=1.0, I2=t2 - t5, b2=b2, g=g)


def table1_from_identified(est: dict, base: Plant, m1: float | None = None,
                           m2: float | None = None) -> Plant:
    """Table-1 parameters reproducing the identified theta1..theta5, b1, b2, with m1, m2
    (default: base's) and l2 kept; a ConfigError names what is not physical."""
    m1 = base.m1 if m1 is None else float(m1)
    m2 = base.m2 if m2 is None else float(m2)
    t1, t2, t3, t4, t5 = (est[f"theta{i}"] for i in range(1, 6))
    l1 = t3 / t5
    lc2 = t5 / m2
    I2 = t2 - m2 * lc2**2
    lc1 = (t4 - m2 * l1) / m1
    I1 = t1 - m1 * lc1**2 - m2 * l1**2
    p = dataclasses.replace(base, l1=l1, lc1=lc1, I1=I1, lc2=lc2, I2=I2, m1=m1, m2=m2,
                            b1=max(est["b1"], 0.0), b2=max(est["b2"], 0.0))
    hint = "(the kept masses m1 = {:g}, m2 = {:g} kg do not fit the identified thetas: pass the weighed masses with --masses M1,M2)".format(m1, m2)
    for name, v in (("I1", I1), ("I2", I2), ("lc1", lc1)):
        if not v > 0:
            raise ConfigError(f"identified plant: {name} = {v:.4g} is not positive {hint}")
    if lc1 > l1:
        raise ConfigError(f"identified plant: lc1 = {lc1:.4g} exceeds l1 = {l1:.4g} {hint}")
    if lc2 > p.l2:
        p = dataclasses.replace(p, l2=lc2)   # l2 is not in the dynamics: only the check needs it
    back = np.array(thetas(p))
    want = np.array([t1, t2, t3, t4, t5])
    assert np.allclose(back, want, rtol=1e-9, atol=0), (back, want)
    return p

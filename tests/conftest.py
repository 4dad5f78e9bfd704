# before numpy: the numerical libraries' code path pinned as in a user's `pendubot` process
# (pendubot_codegen/_reproducible.py), so designs here are the committed generated/'s to the bit
import pendubot_codegen._reproducible  # noqa: F401,I001

import dataclasses

import numpy as np
import pytest

from pendubot_codegen.config import load_config
from pendubot_codegen.design import make_design


@pytest.fixture(scope="session")
def cfg():
    return load_config()


@pytest.fixture(scope="session")
def design(cfg):
    return make_design(cfg)


def replace_section(cfg, section, **changes):
    """cfg with fields of one section (or a nested one, 'mpc.integral') replaced."""
    parts = section.split(".")
    objs = [cfg]
    for p in parts:
        objs.append(getattr(objs[-1], p))
    new = dataclasses.replace(objs[-1], **changes)
    for obj, p in zip(reversed(objs[:-1]), reversed(parts)):
        new = dataclasses.replace(obj, **{p: new})
    return new


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def built_library(c, tmp_path_factory, name: str):
    """(design, libpdb.so, design hash) of configuration c, generated and built in tmp
    folders: for the tests that run a non-default configuration's C beside Python."""
    import json

    from pendubot.cside.build import build
    from pendubot_codegen.export import generate
    d = make_design(c)
    gen = tmp_path_factory.mktemp(name) / "generated"
    generate(d, gen)
    lib = build(gen, tmp_path_factory.mktemp("build-" + name))
    return d, lib, json.loads((gen / "design.json").read_text())["hash"]


def c_and_python_touches(c, design, lib, design_hash, q2s, duration: float = 3.0):
    """For each touch angle q2 (and the plant, None: the design's) of q2s: the closed loop
    of the C controller and of the Python reference from that touch, as (plant, q2, C
    trajectory, Python trajectory)."""
    from pendubot.cside.cbinding import CController
    from pendubot.reference.controller import Controller
    from pendubot.sim.simulate import initial_state, simulate
    for plant, q2 in q2s:
        x0 = initial_state(c, touch_q2=q2)
        yield (plant, q2, simulate(c, CController(lib, design_hash), x0, duration, plant=plant),
               simulate(c, Controller(design), x0, duration, plant=plant))

"""Loading: every kind of bad configuration gives one line naming the key and the value."""
import re
import subprocess
import sys

import pytest

from pendubot_codegen.config import ConfigError, config_from_dict, default_config_path, load_config

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib


def raw():
    with open(default_config_path(), "rb") as fh:
        return tomllib.load(fh)


def test_default_is_the_paper(cfg):
    """The paper's plant, sample time, horizon and bounds; the weights are the robust
    ones of issue 11 (the paper's Q and r: configs/paper_original.toml, tested in
    test_swingup_catch.py)."""
    assert cfg.plant.m1 == 0.265 and cfg.plant.lc2 == 0.133 and cfg.plant.g == 9.81
    assert cfg.mpc.T == 0.01 and cfg.mpc.N == 100 and cfg.mpc.r == 10.0
    assert [cfg.mpc.Q[i][i] for i in range(4)] == [1.0, 1.0, 1.0, 0.1]
    assert (cfg.mpc.u_min, cfg.mpc.u_max, cfg.mpc.du_min, cfg.mpc.du_max) == (-1, 1, -0.5, 0.5)
    assert cfg.swingup.plan.enabled and cfg.compensation.observer_tau > 0


CASES = [
    # (section path, key, bad value, expected text in the message)
    ("plant", "m1", -0.2, "plant.m1 = -0.2: must be > 0"),
    ("plant", "l2", 0.0, "plant.l2 = 0.0: must be > 0"),
    ("plant", "I1", -1e-3, "plant.I1 = -0.001: must be > 0"),
    ("plant", "lc1", 0.3, "plant.lc1 = 0.3: must not exceed plant.l1"),
    ("plant", "b1", -0.1, "plant.b1 = -0.1: must be >= 0"),
    ("plant", "m2", "heavy", "plant.m2 = 'heavy': must be a number"),
    ("plant", "g", True, "plant.g = True: must be a number"),
    ("mpc", "T", 0.0, "mpc.T = 0.0: must be > 0"),
    ("mpc", "N", 0, "mpc.N = 0: must be >= 1"),
    ("mpc", "N", 10.5, "mpc.N = 10.5: must be an integer"),
    ("mpc", "r", 0.0, "mpc.r = 0.0: must be > 0"),
    ("mpc", "u_min", 1.0, "mpc.u_min = 1.0: must be below mpc.u_max = 1.0"),
    ("mpc", "du_min", 0.6, "mpc.du_min = 0.6: must be below mpc.du_max = 0.5"),
    ("mpc", "Q", [[1, 2, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], "must be symmetric"),
    ("mpc", "Q", [[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], "must be positive semi-definite"),
    ("mpc", "Q", [[1, 0], [0, 1]], "must be 4 x 4"),
    ("mpc", "Q", 3.0, "must be a matrix"),
    ("mpc.integral", "weight", 0.0, "mpc.integral.weight = 0.0: must be > 0"),
    ("mpc.integral", "enabled", 1, "mpc.integral.enabled = 1: must be true or false"),
    ("mpc.terminal_set", "method", "huge", "mpc.terminal_set.method = 'huge'"),
    ("swingup", "energy", "kinetic", "swingup.energy = 'kinetic'"),
    ("swingup", "k_s", -1.0, "swingup.k_s = -1.0: must be > 0"),
    ("switching", "exit_pendulum", 0.01, "switching.exit_pendulum = 0.01: must be >= switching.enter_pendulum"),
    ("solver", "alpha", 2.5, "solver.alpha = 2.5: must be in (0, 2)"),
    ("solver", "backend", "qpoases", "solver.backend = 'qpoases': must be \"daqp\", \"osqp\" or \"riccati\""),
    ("solver", "warm_start", "cold", "solver.warm_start = 'cold'"),
    ("solver", "primal_tol", 0.1, "solver.primal_tol = 0.1: must be in (0, 1e-3)"),
    ("simulation", "substeps", 0, "simulation.substeps = 0: must be >= 1"),
]


def _with(section, key, value):
    r = raw()
    node = r
    for p in section.split("."):
        node = node.setdefault(p, {})
    node[key] = value
    return r


@pytest.mark.parametrize("section,key,value,expected", CASES)
def test_bad_values_are_named(section, key, value, expected):
    with pytest.raises(ConfigError) as e:
        config_from_dict(_with(section, key, value))
    msg = str(e.value)
    assert expected in msg
    assert "\n" not in msg


def test_unknown_key_is_named():
    with pytest.raises(ConfigError, match=r"^plant\.mass3: unknown key"):
        config_from_dict(_with("plant", "mass3", 1.0))
    # (not "controller": that section exists since issue 20)
    with pytest.raises(ConfigError, match=r"^regulator: unknown key"):
        config_from_dict(_with("regulator", "x", 1.0))
    with pytest.raises(ConfigError, match=r"^controller\.x: unknown key"):
        config_from_dict(_with("controller", "x", 1.0))


def test_missing_key_is_named():
    r = raw()
    del r["plant"]["m1"]
    with pytest.raises(ConfigError, match=r"^plant\.m1: missing"):
        config_from_dict(r)


def test_unreadable_and_invalid_files(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant\nm1 = ")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_cli_exits_2_with_one_line(tmp_path):
    text = default_config_path().read_text().replace("m1  = 0.265", "m1  = -0.265")
    f = tmp_path / "neg.toml"
    f.write_text(text)
    p = subprocess.run([sys.executable, "-m", "pendubot.cli", "design", "--config", str(f),
                        "--out", str(tmp_path)], capture_output=True, text=True)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and re.search(r"plant\.m1 = -0\.265: must be > 0", lines[0])
    assert p.stdout == ""


def test_every_shipped_configuration_loads():
    from pathlib import Path
    shipped = sorted((Path(__file__).resolve().parents[1] / "configs").glob("*.toml"))
    assert len(shipped) >= 2
    for path in shipped:
        load_config(path)

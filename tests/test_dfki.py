"""DFKI's double pendulum as a configuration (python/pendubot/integrations, issue 19).

The truth for the conversion is their equations of motion written out here in their own
convention (dfki-ric-underactuated-lab/double_pendulum, double_pendulum/model/plant.py,
formulas "UnderactuatedLecture"): q from hanging, I about the joint axes, r to the centres
of mass, and ddq = M^-1 (B u - C dq + G - F) with their G = -dV/dq. Our CasADi model, fed
the converted plant and state, must give the same accelerations.
"""
from pathlib import Path

import numpy as np
import pytest

from pendubot.cli import main
from pendubot.integrations import dfki
from pendubot.integrations.import_command import import_text
from pendubot_codegen.config import ConfigError, Plant, load_config
from pendubot_codegen.model import build_model

ROOT = Path(__file__).resolve().parents[1]
C1 = Path("/work/shared/dfki/design_C.1/model_1.0/model_parameters.yml")
C1_TEXT = """I1: 0.031887199591513114
I2: 0.05086984812807257
Ir: 6.287203962819607e-05
b1: 0.001
b2: 0.001
cf1: 0.16
cf2: 0.12
g: 9.81
gr: 6.0
l1: 0.2
l2: 0.3
m1: 0.5234602302310271
m2: 0.6255677234174437
r1: 0.2
r2: 0.25569305436052964
tl1: 10.0
tl2: 10.0
"""   # design_C.1/model_1.0 as published (the test does not need /work/shared)
LEADERBOARD = ("b", "cf", "Ir")


def their_ddq(p: dict, x, tau1: float) -> np.ndarray:
    """Their forward dynamics at their state [q1, q2, dq1, dq2] (pendubot: B = diag(1, 0);
    cf = Ir = 0, which our model cannot hold)."""
    q1, q2, dq1, dq2 = x
    m1, m2, l1, r1, r2, I1, I2, g = (p[k] for k in ("m1", "m2", "l1", "r1", "r2", "I1", "I2", "g"))
    c2, s2 = np.cos(q2), np.sin(q2)
    M = np.array([[I1 + I2 + m2 * l1**2 + 2 * m2 * l1 * r2 * c2, I2 + m2 * l1 * r2 * c2],
                  [I2 + m2 * l1 * r2 * c2, I2]])
    h = m2 * l1 * r2 * s2
    C = np.array([[-2 * h * dq2, -h * dq2], [h * dq1, 0.0]])
    G = np.array([-m1 * g * r1 * np.sin(q1) - m2 * g * (l1 * np.sin(q1) + r2 * np.sin(q1 + q2)),
                  -m2 * g * r2 * np.sin(q1 + q2)])
    F = np.array([p["b1"] * dq1, p["b2"] * dq2])
    return np.linalg.solve(M, np.array([tau1, 0.0]) - C @ np.array([dq1, dq2]) + G - F)


def random_params(rng) -> dict:
    """A plausible DFKI plant with viscous friction (I about the axes > m r^2)."""
    m1, m2 = rng.uniform(0.2, 1.5, 2)
    l1, l2 = rng.uniform(0.1, 0.5, 2)
    r1, r2 = l1 * rng.uniform(0.2, 1.0), l2 * rng.uniform(0.2, 1.0)
    return {"m1": m1, "m2": m2, "l1": l1, "l2": l2, "r1": r1, "r2": r2,
            "I1": m1 * r1**2 + rng.uniform(1e-4, 0.05), "I2": m2 * r2**2 + rng.uniform(1e-4, 0.05),
            "b1": rng.uniform(0, 0.1), "b2": rng.uniform(0, 0.1), "cf1": 0.0, "cf2": 0.0,
            "Ir": 0.0, "gr": 6.0, "g": rng.uniform(9.0, 10.0)}


@pytest.mark.parametrize("seed", range(5))
def test_our_model_matches_their_equations(seed):
    rng = np.random.default_rng(seed)
    params = random_params(rng)
    if not seed:   # the leaderboards' plant itself, with its viscous friction kept
        params = dfki.parse_parameters(C1_TEXT)
        params.update(cf1=0.0, cf2=0.0, Ir=0.0)
    f = build_model(Plant(**dfki.plant_values(params))).f
    for _ in range(50):
        x_theirs = np.concatenate([rng.uniform(-2 * np.pi, 2 * np.pi, 2), rng.uniform(-10, 10, 2)])
        tau = rng.uniform(-6, 6)
        want = their_ddq(params, x_theirs, tau)
        xdot = np.asarray(f(dfki.state_to_ours(x_theirs), tau)).ravel()
        got = xdot[[1, 3]]
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * max(1.0, np.abs(want).max()))
        # the velocities come through the permutation unchanged
        np.testing.assert_array_equal(xdot[[0, 2]], x_theirs[2:])


def test_upright_and_hanging_map_to_our_equilibria():
    from pendubot_codegen.task import EQUILIBRIA
    np.testing.assert_allclose(dfki.state_to_ours([np.pi, 0, 0, 0]), EQUILIBRIA["up-up"], atol=1e-15)
    np.testing.assert_allclose(dfki.state_to_ours([0, 0, 0, 0]), EQUILIBRIA["down-down"], atol=1e-15)


def test_state_round_trip():
    rng = np.random.default_rng(7)
    for _ in range(20):
        x = rng.normal(size=4) * 3
        np.testing.assert_allclose(dfki.state_to_theirs(dfki.state_to_ours(x)), x, rtol=0, atol=1e-14)
        np.testing.assert_allclose(dfki.state_to_ours(dfki.state_to_theirs(x)), x, rtol=0, atol=1e-14)


def test_parameter_round_trip():
    rng = np.random.default_rng(3)
    for _ in range(10):
        p = random_params(rng)
        back = dfki.params_from_plant(dfki.plant_values(p), Ir=p["Ir"], gr=p["gr"])
        for k in dfki.KEYS:
            assert back[k] == pytest.approx(p[k], rel=1e-13, abs=1e-15), k


def test_leaderboard_plant_values():
    v = dfki.plant_values(dfki.parse_parameters(C1_TEXT), LEADERBOARD)
    assert v["b1"] == v["b2"] == 0.0
    assert v["lc1"] == 0.2 and v["lc2"] == 0.25569305436052964
    # parallel axes by hand: 0.0318872 - 0.5234602 * 0.2^2
    assert v["I1"] == pytest.approx(0.031887199591513114 - 0.5234602302310271 * 0.04, rel=1e-15)
    assert v["I2"] == pytest.approx(0.05086984812807257 - 0.6255677234174437 * 0.25569305436052964**2,
                                    rel=1e-15)


@pytest.mark.parametrize("text, drop, match", [
    (C1_TEXT, (), r"^cf1 = 0.16: our model has no Coulomb friction; drop it \(--drop cf\)"),
    (C1_TEXT, ("cf",), r"^Ir = 6.287203962819607e-05: our model has no motor inertia"),
    (C1_TEXT, ("friction",), r"^drop = 'friction': must be one of b, cf, Ir"),
    (C1_TEXT.replace("m2: 0.6255677234174437\n", ""), LEADERBOARD, r"^m2: missing"),
    (C1_TEXT.replace("I1: 0.031887199591513114", "I1: 0.01"), LEADERBOARD, r"^I1 = 0.01: must exceed m1 r1\^2"),
    (C1_TEXT.replace("l1: 0.2", "l1: -0.2"), LEADERBOARD, r"^l1 = -0.2: must be > 0"),
])
def test_plant_values_refuse(text, drop, match):
    with pytest.raises(ConfigError, match=match):
        dfki.plant_values(dfki.parse_parameters(text), drop)


@pytest.mark.parametrize("text, match", [
    ("m1: 0.5\nm2 0.6\n", r"^f:2 = 'm2 0.6': not a 'key: value' line"),
    ("m1: heavy\n", r"^f:1: m1 = 'heavy': must be a number"),
    ("m1: nan\n", r"^f:1: m1 = 'nan': must be finite"),
    ("m1: 1\nm1: 2\n", r"^f:2: m1 = '2': given twice"),
])
def test_parse_refuses(text, match):
    with pytest.raises(ConfigError, match=match):
        dfki.parse_parameters(text, "f")


def test_parse_skips_comments_and_blanks():
    assert dfki.parse_parameters("# a comment\n\nm1: 0.5  # kg\n") == {"m1": 0.5}


@pytest.fixture(scope="module")
def c1_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("dfki") / "model_parameters.yml"
    p.write_text(C1_TEXT)
    return p


def test_command_writes_a_loadable_config(c1_file, tmp_path, capsys):
    out = tmp_path / "my.toml"
    assert main(["import", "dfki", str(c1_file), "--out", str(out), "--torque-limit", "6",
                 "--drop", "b,cf,Ir"]) == 0
    cfg = load_config(out)
    assert cfg.task.equilibrium == "up-up"
    assert (cfg.mpc.u_min, cfg.mpc.u_max) == (-6.0, 6.0)
    assert cfg.plant == Plant(**dfki.plant_values(dfki.parse_parameters(C1_TEXT), LEADERBOARD))
    text = out.read_text()
    assert text.startswith(f"# Imported by `pendubot import dfki` from {c1_file}")
    assert "cf1 = 0.16" in text and "Ir =" in text    # the header names what was dropped
    # without --torque-limit the file's tl1
    assert main(["import", "dfki", str(c1_file), "--out", str(out), "--drop", "b,cf,Ir"]) == 0
    assert load_config(out).mpc.u_max == 10.0


@pytest.mark.parametrize("extra, match", [
    ([], "cf1 = 0.16: our model has no Coulomb friction"),
    (["--drop", "b,cf,Ir", "--torque-limit", "-1"], "--torque-limit = -1.0: must be > 0"),
    (["--drop", "b,cf,Ir", "--base", "/nonexistent/top.toml"], "--base = '/nonexistent/top.toml': cannot read"),
])
def test_command_errors(c1_file, tmp_path, capsys, extra, match):
    out = tmp_path / "bad.toml"
    assert main(["import", "dfki", str(c1_file), "--out", str(out)] + extra) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and match in err
    assert not out.exists()


def test_command_bad_files(tmp_path, capsys):
    missing = tmp_path / "none.yml"
    assert main(["import", "dfki", str(missing), "--out", str(tmp_path / "a.toml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot read the DFKI parameter file" in err
    bad = tmp_path / "bad.yml"
    bad.write_text("m1: 0.5\n- list item\n")
    assert main(["import", "dfki", str(bad), "--out", str(tmp_path / "a.toml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{bad}:2 = '- list item': not a 'key: value' line" in err


def test_committed_config_is_the_import_plus_the_noted_changes(c1_file):
    """configs/dfki_pendubot.toml's plant, task and bounds are what the import gives."""
    cfg = load_config(ROOT / "configs" / "dfki_pendubot.toml")
    text = import_text((ROOT / "configs" / "top.toml").read_text(), dfki.parse_parameters(C1_TEXT),
                       str(c1_file), 6.0, LEADERBOARD)
    from pendubot_codegen.config import config_from_dict, tomllib
    imported = config_from_dict(tomllib.loads(text))
    assert cfg.plant == imported.plant and cfg.task == imported.task
    assert (cfg.mpc.u_min, cfg.mpc.u_max) == (-6.0, 6.0)


def test_committed_config_designs():
    """The design with its planned swing-up succeeds (a few seconds: one design, here only)."""
    from pendubot_codegen.design import make_design
    d = make_design(load_config(ROOT / "configs" / "dfki_pendubot.toml"))
    np.testing.assert_allclose(d.x_ref, [np.pi / 2, 0, 0, 0])
    assert np.abs(np.linalg.eigvals(d.Phi)).max() < 1.0
    assert d.W.shape[0] >= 1
    # the plan ends at up-up within the shoulder's 6 N m
    assert d.plan_length > 0 and np.abs(d.plan_u).max() <= 6.0
    np.testing.assert_allclose(d.plan_x[-1], d.x_ref, atol=1e-3)


def test_set_keys_finds_a_key_after_a_matrix():
    """A matrix's continued rows start with "[" but are not sections (the importer sets
    mpc.u_max, which comes after mpc.Q)."""
    from pendubot_codegen.config_text import set_keys
    text = "[mpc]\nQ = [[1.0, 0.0],\n     [0.0, 1.0]]\nu_max = 1.0  # bound\n[other]\nu_max = 2.0\n"
    assert set_keys(text, "mpc", {"u_max": 6.0}) == (
        "[mpc]\nQ = [[1.0, 0.0],\n     [0.0, 1.0]]\nu_max = 6.0  # bound\n[other]\nu_max = 2.0\n")

"""pendubot identify and excite: accuracy against known truths, the bad-data errors,
the written configuration (loads, designs). Seeded; short experiments."""
import dataclasses
import json
import math

import numpy as np
import pytest

from pendubot.cli import main
from pendubot.ident import excitation as X
from pendubot.ident.command import run_identify
from pendubot.ident.data import Experiment, load
from pendubot.ident.estimator import Options, estimate
from pendubot.ident.mapping import IDENT_PARAMS, identifiable, table1_from_identified
from pendubot_codegen.config import ConfigError, load_config
from pendubot_codegen.design import make_design
from pendubot_codegen.model import thetas


def _truth(cfg):
    """An independent rig: each parameter off by its own factor, friction a rig's."""
    p = cfg.plant
    plant = dataclasses.replace(p, m1=p.m1 * 1.12, l1=p.l1 * 0.95, lc1=p.lc1 * 0.9, I1=p.I1 * 1.18,
                                m2=p.m2 * 0.87, lc2=p.lc2 * 1.09, I2=p.I2 * 1.14, b1=0.093, b2=1.6e-3)
    return X.truth_vector(plant, (0.022, 9e-4)), identifiable(plant, (0.022, 9e-4))


def _experiment(cfg, p, sensor, kind="multisine", duration=12.0, seed=3):
    rec = X.simulate_experiment(cfg, X.ExcitationSpec(kind=kind, duration=duration, seed=seed), p, sensor)
    assert not rec.stopped
    return rec


def _write(rec, path):
    X.write_csv(rec, path)
    return path


@pytest.fixture(scope="module")
def truth(cfg):
    return _truth(cfg)


def test_noiseless_within_one_percent_and_the_toml_designs(cfg, truth, tmp_path):
    p, want = truth
    rec = _experiment(cfg, p, X.Sensor(counts=(0.0, 0.0)))
    csv = _write(rec, tmp_path / "exp.csv")
    rc, lines, res = run_identify(cfg, [csv], Options(), tmp_path / "out")
    assert rc == 0, lines
    for n in IDENT_PARAMS:   # the offset (0 here): within 1 % of its scale, 0.01 N m
        assert res.estimate[n] == pytest.approx(want[n], rel=0.01, abs=1e-4 if n == "offset" else 0), n
    # the written configuration loads, keeps m1, m2, l2 and reproduces the thetas
    c2 = load_config(tmp_path / "out" / "identified.toml")
    assert (c2.plant.m1, c2.plant.m2, c2.plant.l2) == (cfg.plant.m1, cfg.plant.m2, cfg.plant.l2)
    np.testing.assert_allclose(thetas(c2.plant), [res.estimate[f"theta{i}"] for i in range(1, 6)], rtol=1e-12)
    assert c2.mpc == cfg.mpc and c2.swingup == cfg.swingup
    d = make_design(c2)
    assert np.all(np.abs(np.linalg.eigvals(d.Phi)) < 1)
    body = json.loads((tmp_path / "out" / "estimates.json").read_text())
    assert body["estimated"] == list(IDENT_PARAMS)
    assert (tmp_path / "out" / "holdout.png").stat().st_size > 20_000
    e = body["experiments"][0]
    assert e["holdout_rms"][0] < 0.1 * e["holdout_rms_config"][0]     # the held-out fit improves


def test_quantized_noisy_within_five_percent_and_three_standard_errors(cfg, truth):
    p, want = truth
    rec = _experiment(cfg, p, X.Sensor(counts=(8000.0, 8000.0), noise=(2e-4, 2e-4), seed=7), seed=5)
    exp = Experiment("noisy", rec.t, rec.q, rec.u, rec.T)
    res = estimate([exp], cfg, Options(weight_by_resolution=True))
    assert res.solver["success"]
    for n in IDENT_PARAMS:   # the offset (0 here): within 5 % of its scale, 0.01 N m
        err = res.estimate[n] - want[n]
        assert abs(err) <= 0.05 * (0.01 if n == "offset" else want[n]), (n, res.estimate[n], want[n])
        assert abs(err) <= 3 * res.se[n], (n, err, res.se[n])
    assert 1.0 < res.sigma < 1.6      # quantization (1) and noise (0.9 of it) together
    assert not res.warnings, res.warnings


def test_a_parameter_the_data_does_not_excite_is_named(cfg):
    # the paper's pendulum friction b2 = 1e-5 N m s: a short, gentle experiment cannot see it
    rec = _experiment(cfg, X.truth_vector(cfg.plant), X.Sensor(noise=(2e-4, 2e-4), seed=1), duration=6.0)
    exp = Experiment("gentle", rec.t, rec.q, rec.u, rec.T)
    res = estimate([exp], cfg, Options(free=("theta1", "theta2", "theta3", "theta4", "theta5", "b1", "b2")))
    assert any("hardly excites b2" in w for w in res.warnings), res.warnings


def test_excitation_respects_the_bounds_and_records_the_pd(cfg, truth):
    p, _ = truth
    m = cfg.mpc
    for kind in X.KINDS:
        spec = X.ExcitationSpec(kind=kind, duration=8.0, amplitude=0.6, seed=2)
        rec = X.simulate_experiment(cfg, spec, p, X.Sensor(seed=2))
        # the 800 samples of the signal, then the torque back to 0 at the rate bound
        assert not rec.stopped and 800 < len(rec.u) <= 800 + 3 and rec.u[-1] == 0.0
        du = np.diff(np.concatenate([[0.0], rec.u]))
        assert m.u_min <= rec.u.min() and rec.u.max() <= m.u_max
        assert m.du_min - 1e-12 <= du.min() and du.max() <= m.du_max + 1e-12
        # the recorded torque is the signal plus the PD on the measured arm angle, limited
        s = X.signal(spec, cfg)
        dq1 = np.concatenate([[0.0], np.diff(rec.q[:, 0]) / rec.T])
        want, prev = [], 0.0
        for k in range(len(rec.u)):
            v = s[k] - spec.kp * (rec.q[k, 0] - spec.q1_ref) - spec.kd * dq1[k] if k < 800 else 0.0
            prev = X.limit(v, prev, cfg)
            want.append(prev)
        np.testing.assert_allclose(rec.u, want, rtol=0, atol=1e-15)
    # leaving the box stops the experiment; the torque returns to 0 at the rate bound
    rec = X.simulate_experiment(cfg, X.ExcitationSpec(kind="prbs", duration=20.0, amplitude=0.9,
                                                      box_q1=0.2), p, X.Sensor())
    assert "left the box" in rec.stopped and rec.u[-1] == 0.0 and len(rec.u) < 2000


def test_excite_and_identify_commands(tmp_path, capsys):
    out = tmp_path / "ex"
    assert main(["excite", "--duration", "4", "--kind", "prbs", "--truth-scale", "1.1",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "max |u|" in text and "never left" in text
    head = (out / "experiment.csv").read_text().splitlines()
    assert head[0] == "t,q1,q2,u" and 401 < len(head) <= 404     # 400 samples and the ramp to 0
    meta = json.loads((out / "experiment.json").read_text())
    assert meta["identifiable"]["theta4"] == pytest.approx(thetas(load_config().plant.scaled(1.1))[3])
    assert main(["excite", "--scenario", "configs/campaigns/rig.toml", "--run", "2", "--duration", "2",
                 "--out", str(tmp_path / "ex2")]) == 0
    assert "scenario rig run 2, actuator offset +0.02 N m (not simulated here: measurement delay)" in capsys.readouterr().out
    assert main(["identify", "--data", str(out / "experiment.csv"), "--free", "theta9",
                 "--out", str(tmp_path / "id")]) == 2
    assert "--free: unknown parameter theta9" in capsys.readouterr().err


def _good(cfg, tmp_path):
    rec = _experiment(cfg, X.truth_vector(cfg.plant), X.Sensor(), duration=3.0)
    return _write(rec, tmp_path / "good.csv"), rec


def _rows(path):
    return [ln.split(",") for ln in path.read_text().splitlines()]


def _save(rows, path):
    path.write_text("\n".join(",".join(r) for r in rows) + "\n")
    return str(path)


@pytest.mark.parametrize("case, message", [
    ("missing", "missing column q2 (need t, q1, q2, u"),
    ("nan", "line 11: q1 = nan (NaN or infinite)"),
    ("short", "150 samples (1.5 s): too short (need at least 200 samples)"),
    ("torque", "line 21: u = 1.5 outside the torque bounds [-1, 1] of paper.toml"),
    ("saturated", "encoder q1 saturated"),
    ("still", "encoder q2 does not move"),
])
def test_bad_data_is_one_line_naming_it_and_exit_2(cfg, tmp_path, capsys, case, message):
    good, rec = _good(cfg, tmp_path)
    rows = _rows(good)
    if case == "missing":
        rows = [[r[0], r[1], r[3]] for r in rows]
    elif case == "nan":
        rows[10][1] = "nan"
    elif case == "short":
        rows = rows[:151]
    elif case == "torque":
        rows[20][3] = "1.5"
    elif case == "saturated":
        top = np.quantile(rec.q[:, 0], 0.9)
        for r in rows[1:]:
            r[1] = repr(float(min(float(r[1]), top)))
    elif case == "still":
        for r in rows[1:]:
            r[2] = "0.0"
    bad = _save(rows, tmp_path / "bad.csv")
    assert main(["identify", "--data", bad, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and message in err, err
    assert err.startswith("pendubot: error: ") and "bad.csv: " in err


def test_table1_mapping_refuses_masses_that_do_not_fit(cfg):
    est = identifiable(cfg.plant)
    back = table1_from_identified(est, cfg.plant)
    np.testing.assert_allclose(thetas(back), thetas(cfg.plant), rtol=1e-12)
    with pytest.raises(ConfigError, match="I1 = .* is not positive .*--masses"):
        table1_from_identified(est, cfg.plant, m2=0.6)

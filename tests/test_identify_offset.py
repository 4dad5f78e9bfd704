"""The actuator torque offset in `pendubot identify` (issue 12, item 2): applied torque =
u + offset, estimated with its standard error on simulated data of a known offset,
written as a comment that design ignores; fixed at 0 it biases the rest. Seeded."""
import dataclasses
import json

import numpy as np
import pytest

from pendubot.cli import main
from pendubot.ident import excitation as X
from pendubot.ident.data import Experiment
from pendubot.ident.estimator import Options, estimate
from pendubot.ident.mapping import IDENT_PARAMS, identifiable
from pendubot_codegen.config import load_config
from pendubot_codegen.design import make_design

OFFSET = 0.02      # N m, as configs/campaigns/rig.toml's actuator


def _rig(cfg):
    """The truth: every parameter off by its own factor, friction a rig's, the offset."""
    p = cfg.plant
    plant = dataclasses.replace(p, m1=p.m1 * 0.92, l1=p.l1 * 1.04, lc1=p.lc1 * 1.07, I1=p.I1 * 0.9,
                                m2=p.m2 * 1.08, lc2=p.lc2 * 0.94, I2=p.I2 * 0.88, b1=0.071, b2=1.2e-3)
    return X.truth_vector(plant, (0.018, 7e-4)), identifiable(plant, (0.018, 7e-4), OFFSET)


@pytest.fixture(scope="module")
def data(cfg):
    p, want = _rig(cfg)
    rec = X.simulate_experiment(cfg, X.ExcitationSpec(duration=12.0, seed=8), p,
                                X.Sensor(counts=(8000.0, 8000.0), noise=(2e-4, 2e-4), seed=3), offset=OFFSET)
    assert not rec.stopped
    return rec, want


def test_a_known_offset_is_recovered_within_five_percent_and_three_standard_errors(cfg, data):
    rec, want = data
    res = estimate([Experiment("offset", rec.t, rec.q, rec.u, rec.T)], cfg, Options(weight_by_resolution=True))
    assert res.solver["success"] and "offset" in res.names     # free by default
    for n in IDENT_PARAMS:
        err = res.estimate[n] - want[n]
        assert abs(err) <= 0.05 * abs(want[n]), (n, res.estimate[n], want[n])
        assert abs(err) <= 3 * res.se[n], (n, err, res.se[n])
    assert abs(res.estimate["offset"] - OFFSET) <= 1e-3        # an absolute tolerance, too
    assert 0 < res.se["offset"] < 2e-3 and not res.warnings, (res.se, res.warnings)


def test_fixed_at_zero_the_offset_biases_the_others(cfg, data):
    """What the parameter is for: the same data without it fits worse and moves some
    estimate by more than three of its standard errors."""
    rec, want = data
    exp = Experiment("offset", rec.t, rec.q, rec.u, rec.T)
    free = estimate([exp], cfg, Options(weight_by_resolution=True))
    fixed = estimate([exp], cfg, Options(weight_by_resolution=True, free=IDENT_PARAMS[:-1]))
    assert fixed.sigma > 1.3 * free.sigma
    z = max(abs(fixed.estimate[n] - want[n]) / fixed.se[n] for n in fixed.names)
    assert z > 3, z


def test_the_command_reports_and_writes_the_offset_and_design_ignores_it(cfg, data, tmp_path, capsys):
    rec, want = data
    X.write_csv(rec, tmp_path / "exp.csv")
    truth = tmp_path / "exp.json"
    truth.write_text(json.dumps({"identifiable": want}))
    out = tmp_path / "id"
    assert main(["identify", "--data", str(tmp_path / "exp.csv"), "--weight-by-resolution",
                 "--truth", str(truth), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    row = next(ln for ln in text.splitlines() if ln.startswith("offset "))
    assert "N m" in row and f"{OFFSET:g} (" in row, row
    body = json.loads((out / "estimates.json").read_text())
    po = body["parameters"]["offset"]
    assert po["free"] and po["unit"] == "N m" and po["std_error"] > 0
    assert po["estimate"] == pytest.approx(OFFSET, abs=1e-3)
    toml = (out / "identified.toml").read_text()
    line = next(ln for ln in toml.splitlines() if ln.startswith("# actuator_offset = "))
    assert repr(po["estimate"]) in line and "estimated" in line and "ignores it" in line
    c2 = load_config(out / "identified.toml")    # a comment: the configuration loads ...
    assert not hasattr(c2.plant, "offset")
    assert np.all(np.abs(np.linalg.eigvals(make_design(c2).Phi)) < 1)   # ... and designs
    # with --free leaving it out, it is reported fixed, and so written
    out2 = tmp_path / "id2"
    assert main(["identify", "--data", str(tmp_path / "exp.csv"), "--free", ",".join(IDENT_PARAMS[:-1]),
                 "--out", str(out2)]) == 0
    text = capsys.readouterr().out
    assert next(ln for ln in text.splitlines() if ln.startswith("offset ")).split()[3] == "(fixed)"
    assert "(fixed, not estimated)" in (out2 / "identified.toml").read_text()

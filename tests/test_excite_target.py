"""The excitation experiment on pendubot_target (issue 12, item 1): the C law against
the Python one (excitation.py) on the same simulated plant and on the same logged
angles, the box stop and a lost measurement with their exit codes and ramps, the
scenario plant of the sim driver, and bad input, in the plain and the ASan/UBSan
builds. The target runs in real time: the experiments are a few seconds long."""
import dataclasses
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pendubot.cli import main
from pendubot.cside.build import build
from pendubot.ident import excitation as X
from pendubot.ident.data import read_csv
from pendubot.ident.excite_c import C_FILE, emit, load
from pendubot.target.excite import build_excite_target, law_check
from pendubot.target.run import read_telemetry
from pendubot_codegen.config import load_config

ROOT = Path(__file__).resolve().parents[1]
GEN = ROOT / "generated"
RIG = ROOT / "configs" / "campaigns" / "rig.toml"


def _truth(cfg):
    """A rig that is not the design: its own parameters, viscous and Coulomb friction."""
    p = cfg.plant
    plant = dataclasses.replace(p, m1=p.m1 * 1.1, lc1=p.lc1 * 0.93, I1=p.I1 * 1.15, m2=p.m2 * 0.9,
                                lc2=p.lc2 * 1.06, I2=p.I2 * 1.1, b1=0.09, b2=1.4e-3)
    return X.truth_vector(plant, (0.02, 8e-4))


@pytest.fixture(scope="module")
def experiment(cfg, tmp_path_factory):
    folder = tmp_path_factory.mktemp("exc")
    spec = X.ExcitationSpec(kind="multisine", duration=4.0, seed=4)
    emit(cfg, spec, folder)
    return load(folder, cfg)


@pytest.fixture(scope="module", params=["plain", "asan-ubsan"])
def exc_build(request, experiment, tmp_path_factory):
    san = request.param != "plain"
    return build_excite_target(GEN, experiment, sanitize=san,
                               build_dir=tmp_path_factory.mktemp("b-" + request.param))


def _run(build_dir, log, *args, timeout=60):
    return subprocess.run([str(build_dir / "pendubot_target"), "--excite", "1", "--log", str(log), *args],
                          capture_output=True, text=True, timeout=timeout)


def test_the_c_law_is_the_python_law_on_the_same_plant(cfg, experiment, exc_build, tmp_path):
    """The same truth plant stepped by the target's sim driver (pdb_truth_rk4) and by
    excitation.simulate_experiment (CasADi in Python), exact angles: the same torques
    and angles, sample for sample, to 1e-12; the same length (signal, then the ramp)."""
    p = _truth(cfg)
    r = _run(exc_build, tmp_path / "tel.csv", "--truth-params", ",".join(repr(float(v)) for v in p))
    assert r.returncode == 0, r.stderr
    assert "ended" in r.stdout and "400 of 400 signal samples played" in r.stdout
    tr = read_telemetry(tmp_path / "tel.csv", cfg.mpc.T)
    py = X.simulate_experiment(cfg, experiment.spec, p, X.Sensor(counts=(0.0, 0.0), random_zero=False))
    n = len(tr.u)
    assert n == len(py.u) and n > 400 and tr.u[-1] == 0.0 and not py.stopped
    assert np.abs(tr.u - py.u).max() <= 1e-12
    assert np.abs(tr.x[:n][:, [0, 2]] - py.q).max() <= 1e-12
    assert np.all(tr.status[:400] == X.PLAYING) and np.all(tr.status[400:] == X.ENDED)
    assert np.abs(tr.u).max() > 0.1        # it did excite


@pytest.fixture(scope="module")
def small_box(cfg, tmp_path_factory):
    """An experiment whose box the arm of the design's own plant leaves (0.05 rad)."""
    folder = tmp_path_factory.mktemp("box")
    emit(cfg, X.ExcitationSpec(kind="prbs", duration=4.0, amplitude=0.8, box_q1=0.05, seed=1), folder)
    data = load(folder, cfg)
    return data, build_excite_target(GEN, data, sanitize=True, build_dir=tmp_path_factory.mktemp("bbox"))


def test_the_box_stop_ramps_to_zero_and_exits_4(cfg, small_box, tmp_path):
    """The arm leaves the box: the signal and the PD stop, the torque goes back to 0 at
    the rate bound, the log ends there, exit status 4 (ASan/UBSan build), and the
    Python law stops at the same sample for the same reason."""
    data, b = small_box
    r = _run(b, tmp_path / "tel.csv")
    assert r.returncode == 4, r.stderr
    assert "q1 - q1_ref left the box (measured +" in r.stdout or "q1 - q1_ref left the box (measured -" in r.stdout
    tr = read_telemetry(tmp_path / "tel.csv", cfg.mpc.T)
    stop = int(np.flatnonzero(tr.status == X.STOP_Q1)[0])
    assert 0 < stop < 400 and np.all(tr.status[stop:] == X.STOP_Q1) and np.all(tr.status[:stop] == X.PLAYING)
    assert abs(tr.x[stop, 0] - data.spec.q1_ref) > 0.05 >= abs(tr.x[stop - 1, 0] - data.spec.q1_ref)
    du = np.diff(np.concatenate([[0.0], tr.u]))
    m = cfg.mpc
    assert m.du_min - 1e-15 <= du.min() and du.max() <= m.du_max + 1e-15
    assert tr.u[-1] == 0.0 and np.all(tr.u[stop:-1] != 0.0)       # the ramp, then over
    law = law_check(cfg, data.spec, tr.x[:len(tr.u)][:, [0, 2]], tr.u, tr.extra["io_flags"], tr.status)
    assert law["max_abs_gap"] == 0.0 and law["status_mismatches"] == 0 and "left the box" in law["stopped"]


def test_the_box_stop_through_the_command(cfg, small_box, tmp_path, capsys):
    data, _ = small_box
    out = tmp_path / "run"
    rc = main(["target", "run", "--excite", str(data.folder), "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 1, text
    assert "stopped at t = " in text and "measured q1 - q1_ref = " in text and "left the box +-0.05" in text
    assert "max |u_C - u_Py| 0.0e+00" in text and "statuses identical" in text
    tr = read_telemetry(out / "telemetry.csv", cfg.mpc.T)
    assert tr.u[-1] == 0.0 and np.all(tr.status[-1] == X.STOP_Q1)
    meta = json.loads((out / "experiment.json").read_text())
    assert meta["target_returncode"] == 4 and "left the box" in meta["stopped"]


def test_a_lost_measurement_stops_it_on_the_udp_driver(cfg, small_box, tmp_path, capsys):
    """Any driver: the udp plant (a separate process) falls silent; after the target's
    timeout the experiment stops (no measurement), ramps to 0 and exits 4."""
    data, _ = small_box
    exp = tmp_path / "exc"
    emit(cfg, X.ExcitationSpec(kind="multisine", duration=4.0, seed=2), exp)
    out = tmp_path / "run"
    rc = main(["target", "run", "--excite", str(exp), "--driver", "udp", "--out", str(out),
               "--plant-arg=--silent-after", "--plant-arg=1.0"])
    text = capsys.readouterr().out
    assert rc == 1 and "no finite measured angle" in text, text
    tr = read_telemetry(out / "telemetry.csv", cfg.mpc.T)
    st = tr.status
    assert np.any(st == X.STOP_NO_MEASUREMENT) and st[-1] == X.STOP_NO_MEASUREMENT
    k = int(np.flatnonzero(st == X.STOP_NO_MEASUREMENT)[0])
    assert 100 <= k <= 115                      # 1.0 s, then the 50 ms timeout
    assert tr.u[-1] == 0.0 and np.abs(np.diff(tr.u[k - 1:])).max() <= cfg.mpc.du_max + 1e-15


def test_a_scenario_plant_with_encoders_and_offset(cfg, experiment, tmp_path, capsys):
    """--scenario S --run I: that run's truth plant, its actuator offset and its 8000
    counts/rev on the sim driver; the truth is recorded for identify, and identify
    reads the target's telemetry.csv directly, as experiment.csv."""
    out = tmp_path / "run"
    rc = main(["target", "run", "--excite", str(experiment.folder), "--scenario", str(RIG), "--run", "3",
               "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "scenario rig run 3 (truth plant, actuator offset +0.02 N m" in text
    meta = json.loads((out / "experiment.json").read_text())
    from pendubot.sim.rig import draw_run
    from pendubot.sim.scenario import load_scenario
    spec = draw_run(load_scenario(RIG), cfg, 3)
    assert meta["truth_params"] == dict(zip(meta["truth_params"], spec.p))
    assert meta["identifiable"]["offset"] == spec.offset == 0.02
    a, b = read_csv(out / "telemetry.csv"), read_csv(out / "experiment.csv")
    assert np.array_equal(a.q, b.q) and np.array_equal(a.u, b.u) and a.T == pytest.approx(b.T)
    q = 2 * np.pi / 8000
    assert np.allclose(np.round(b.q / q) * q, b.q, atol=1e-12)   # whole encoder counts


def test_bad_input_is_named_with_exit_2(cfg, experiment, exc_build, tmp_path, capsys):
    exe = exc_build / "pendubot_target"
    for args, what in ((["--excite", "2"], "--excite = 2: must be 0 or 1"),
                       (["--excite", "1", "--duration", "3"], "drop --duration"),
                       (["--truth-params", "1,2"], "--truth-params = 1,2: must be the truth plant's parameters"),
                       (["--truth-params", ",".join(["0.1"] * 3 + ["-1"] + ["0.1"] * 10)],
                        "masses, lengths, inertias, g and the width must be > 0")):
        p = subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=10)
        assert p.returncode == 2 and what in p.stderr and p.stderr.count("\n") == 1, (args, p.stderr)
    # a target built without an experiment refuses --excite 1
    plain = build(GEN).parent
    p = subprocess.run([str(plain / "pendubot_target"), "--excite", "1"], capture_output=True, text=True)
    assert p.returncode == 2 and "built without an experiment" in p.stderr
    # the commands: one line each, exit 2
    changed = tmp_path / "changed"
    emit(cfg, experiment.spec, changed)
    (changed / C_FILE).write_text((changed / C_FILE).read_text().replace("0x1", "0x2", 1))
    other = tmp_path / "other.toml"
    other.write_text((ROOT / "configs" / "paper.toml").read_text().replace("u_max = 1.0", "u_max = 0.8"))
    cases = [
        (["target", "run", "--excite", str(tmp_path / "none"), "--out", str(tmp_path / "o")],
         "not an experiment folder"),
        (["target", "run", "--excite", str(changed), "--out", str(tmp_path / "o")],
         f"{C_FILE} changed since pendubot excite wrote it"),
        (["target", "run", "--excite", str(experiment.folder), "--duration", "3", "--out", str(tmp_path / "o")],
         "an experiment's length is its data's"),
        (["target", "run", "--scenario", str(RIG), "--out", str(tmp_path / "o")], "--scenario: only with --excite"),
        (["target", "run", "--excite", str(experiment.folder), "--driver", "udp", "--scenario", str(RIG),
          "--out", str(tmp_path / "o")], "the sim driver's plant"),
        (["excite", "--duration", "2"], "--out DIR (the simulated experiment) or --emit-c DIR"),
        (["excite", "--emit-c", str(tmp_path / "e"), "--scenario", str(RIG)], "--scenario: the simulated rig's"),
        (["excite", "--emit-c", str(tmp_path / "e"), "--amplitude", "2"], "excitation amplitude = 2.0"),
    ]
    for argv, what in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and what in err, (argv, err)
    # an experiment made from another configuration than the design's
    emit(load_config(other), experiment.spec, tmp_path / "e80")
    assert main(["target", "run", "--excite", str(tmp_path / "e80"), "--out", str(tmp_path / "o")]) == 2
    assert "made with u_max = 0.8, but paper.toml has 1.0" in capsys.readouterr().err


def test_the_c_check_refuses_data_it_cannot_play(cfg, experiment, tmp_path):
    """Data that bypassed the Python checks (edited by hand): the target names the bad
    value and exits 2 before it starts the driver."""
    bad = tmp_path / "bad"
    bad.mkdir()
    text = (experiment.folder / C_FILE).read_text()
    text = text.replace("0x1.47ae147ae147bp-7 /* T */", "0x1.47ae147ae147bp-6 /* T */")
    assert "p-6 /* T */" in text
    (bad / C_FILE).write_text(text)
    b = build_excite_target(GEN, dataclasses.replace(experiment, folder=bad), build_dir=tmp_path / "b")
    p = _run(b, tmp_path / "tel.csv")
    assert p.returncode == 2 and "excitation T = 0.02" in p.stderr and "not this design's T = 0.01" in p.stderr

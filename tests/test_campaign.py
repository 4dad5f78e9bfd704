"""Campaigns: scenarios checked, rigs drawn as pure functions of (scenario, index),
pdb_campaign against its Python reference, faults recorded, Dask results that do
not depend on the workers or the scheduler."""
import dataclasses
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pendubot.cli import main
from pendubot.cside.build import build
from pendubot.sim import campaign_report as R
from pendubot.sim.campaign import chunk_task, run_chunk
from pendubot.sim.replay import TRAJECTORY_GAP, compare, reference_run, trace_run
from pendubot.sim.rig import RunSpec, Xoshiro256, draw_run
from pendubot.sim.scenario import load_scenario, scenario_from_dict
from pendubot_codegen.config import ConfigError
from pendubot_codegen.model import TRUTH_PARAMS, truth_functions

REPO = Path(__file__).resolve().parents[1]
LIB = REPO / "configs" / "campaigns"

# a rig with everything at once: spreads, friction, offset, deadband, both delays,
# encoders with zero errors, noise and a rate filter
HARD = {"campaign": {"runs": 20, "seed": 11, "duration": 4.0},
        "truth": {"spread": 0.1, "spreads": {"b1": 0.1},
                  "friction": {"viscous2": [0, 2e-3], "coulomb1": [0, 0.03], "coulomb2": [0, 1e-3]},
                  "actuator": {"offset": [-0.02, 0.02], "deadband": 0.002, "delay": 1}},
        "measurement": {"kind": "encoder", "counts": [8000, 4096], "noise": [1e-4, 0, 2e-4, 0],
                        "angle_offset1": [-2e-3, 2e-3], "angle_offset2": [-1e-3, 1e-3],
                        "delay": 1, "rate_filter": 0.005, "rates": "chain"}}
# the same rig handing the angles to the controller's angle step (its estimator)
HARD_ANGLES = {**HARD, "measurement": {**{k: v for k, v in HARD["measurement"].items()
                                          if k not in ("rate_filter", "rates")}}}

# the angle-step rig with every glitch of the encoder angles, often
GLITCHY = {**HARD_ANGLES, "measurement": {**HARD_ANGLES["measurement"], "glitch_rate": 2.0,
                                          "nonfinite_rate": 2.0, "dropout_rate": 1.0,
                                          "freeze_rate": 1.0}}
# spinning starts anywhere, through the angle step: the brake, the plan and the catch
ANYWHERE = {**HARD_ANGLES, "campaign": {"runs": 20, "seed": 3, "duration": 4.0},
            "initial": {"kind": "anywhere"}}


@pytest.fixture(scope="module")
def exe():
    lib = build(REPO / "generated")
    return lib.with_name("pdb_campaign")


# --- scenarios -------------------------------------------------------------------

def test_the_library_loads():
    names = sorted(p.stem for p in LIB.glob("*.toml"))
    for want in ("nominal", "mismatch10", "mismatch20", "encoder", "friction", "delay", "kicks", "rig"):
        assert want in names
    for p in LIB.glob("*.toml"):
        assert load_scenario(p).campaign.runs >= 1000


@pytest.mark.parametrize("raw, key", [
    ({"campaign": {"runs": 0}}, "campaign.runs"),
    ({"campaign": {"duration": -1.0}}, "campaign.duration"),
    ({"campaign": {"rums": 3}}, "campaign.rums"),
    ({"truth": {"spread": 1.5}}, "truth.spread"),
    ({"truth": {"distribution": "normal", "spread": 0.5}}, "truth.spread"),
    ({"truth": {"friction": {"coulomb1": [0.1, 0.0]}}}, "truth.friction.coulomb1"),
    ({"truth": {"friction": {"viscous2": -1e-3}}}, "truth.friction.viscous2"),
    ({"truth": {"actuator": {"delay": 17}}}, "truth.actuator.delay"),
    ({"measurement": {"kind": "camera"}}, "measurement.kind"),
    ({"measurement": {"counts": [8000.5, 8000]}}, "measurement.counts"),
    ({"measurement": {"noise": [0, 0, 0]}}, "measurement.noise"),
    ({"measurement": {"rate_filter": 0.02}}, "measurement.rate_filter"),
    ({"measurement": {"kind": "encoder", "rate_filter": 0.02}}, "measurement.rate_filter"),
    ({"measurement": {"kind": "encoder", "rates": "board"}}, "measurement.rates"),
    ({"initial": {"kind": "drop"}}, "initial.kind"),
    ({"initial": {"kind": "anywhere", "anywhere_dq2": 60.0}}, "initial.anywhere_dq2"),
    ({"initial": {"kick_either_sign": 1}}, "initial.kick_either_sign"),
    ({"initial": {"kick_time": 20.0}}, "initial.kick_time"),
    ({"initial": {"kick_time": 2.0}}, "initial.kick_time"),
    ({"measurement": {"angle_offset1": [0, 1.0]}}, "measurement.angle_offset1"),
    ({"report": {"map": ["m2", "m2"]}}, "report.map"),
    ({"success": {"tol": 0.0}}, "success.tol"),
    ({"report": {"map": ["m2", "colour"]}}, "report.map"),
    ({"plant": {}}, "plant"),
    ({"measurement": {"kind": "encoder", "glitch_rate": -0.1}}, "measurement.glitch_rate"),
    ({"measurement": {"kind": "encoder", "nonfinite_rate": 11.0}}, "measurement.nonfinite_rate"),
    ({"measurement": {"kind": "encoder", "glitch_size": [2.0, 1.0]}}, "measurement.glitch_size"),
    ({"measurement": {"kind": "encoder", "glitch_size": [0.5, 200.0]}}, "measurement.glitch_size"),
    ({"measurement": {"kind": "encoder", "dropout_length": 0.0}}, "measurement.dropout_length"),
    ({"measurement": {"kind": "encoder", "freeze_length": 11.0}}, "measurement.freeze_length"),
    ({"measurement": {"dropout_rate": 0.1}}, "measurement.dropout_rate"),
    ({"measurement": {"kind": "encoder", "rates": "chain", "freeze_rate": 0.1}},
     "measurement.freeze_rate"),
])
def test_bad_scenarios_name_the_key(raw, key):
    with pytest.raises(ConfigError) as e:
        scenario_from_dict(raw)
    assert str(e.value).startswith(key), str(e.value)


def test_bad_scenario_file_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[truth]\nspread = 2.0\n")
    assert main(["campaign", "--scenario", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "truth.spread = 2.0" in err[0]
    assert main(["campaign", "--scenario", str(LIB / "nominal.toml"), "--inject", "5:explode"]) == 2


# --- drawing ------------------------------------------------------------------------

def test_a_run_is_a_pure_function_of_scenario_and_index(cfg):
    sc = scenario_from_dict(HARD)
    a = [draw_run(sc, cfg, i) for i in range(6)]
    b = [draw_run(sc, cfg, i) for i in reversed(range(6))][::-1]
    assert a == b
    assert len({s.noise_seed for s in a}) == 6 and len({s.p for s in a}) == 6
    other = scenario_from_dict({**HARD, "campaign": {**HARD["campaign"], "seed": 12}})
    assert draw_run(other, cfg, 0) != a[0]


def test_draws_stay_in_their_ranges(cfg):
    sc = scenario_from_dict(HARD)
    p = cfg.plant
    for i in range(200):
        s = draw_run(sc, cfg, i)
        v = dict(zip(TRUTH_PARAMS, s.p))
        for name in ("m1", "l1", "lc1", "I1", "m2", "l2", "lc2", "I2"):
            assert 0.9 * getattr(p, name) <= v[name] <= 1.1 * getattr(p, name)
        assert 0.9 * p.b2 <= v["b2"] <= 1.1 * p.b2 + 2e-3
        assert 0 <= v["coulomb1"] <= 0.03 and -0.02 <= s.offset <= 0.02
        assert 0.1 <= abs(s.x0[3]) <= 1.0 and abs(s.x0[2]) <= 0.15
        assert 0 <= s.zero[0] < 1 and s.kick_k == -1 and abs(s.angle_offset[0]) <= 2e-3


def test_xoshiro256_matches_the_reference_algorithm():
    # xoshiro256** with state (1, 2, 3, 4): the first output is rotl(2 * 5, 7) * 9 = 11520
    r = Xoshiro256(0)
    r.s = [1, 2, 3, 4]
    assert r.next() == 11520
    assert r.next() == 0            # s[1] became 0 after the first update: 0 * 5 -> 0
    u = [Xoshiro256(7).uniform() for _ in range(3)]
    assert all(0 <= v < 1 for v in u)
    z = np.array([Xoshiro256(9).normal()] + [0.0])
    g = Xoshiro256(3)
    zs = np.array([g.normal() for _ in range(20000)])
    assert abs(zs.mean()) < 0.03 and abs(zs.std() - 1) < 0.03 and np.isfinite(z).all()


# --- C against Python -----------------------------------------------------------------

def test_truth_plant_is_the_design_model_at_the_design_parameters(cfg):
    from pendubot_codegen.model import build_model
    f, rk4 = truth_functions(cfg.simulation.substeps)
    m = build_model(cfg.plant, cfg.simulation.substeps)
    pv = [getattr(cfg.plant, k) for k in TRUTH_PARAMS[:11]] + [0.0, 0.0, 0.01]
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = rng.uniform(-3, 3, 4)
        u = rng.uniform(-1, 1)
        want = np.array(m.f(x, u)).ravel()
        assert np.max(np.abs(np.array(f(x, u, pv)).ravel() - want)) <= 1e-13 * max(1, np.abs(want).max())


def test_coulomb_friction_against_finite_energy_balance(cfg):
    """With only Coulomb friction c on the arm and u = 0, the total energy falls at
    the rate c tanh(dq1/w) dq1 (an independent identity of the mechanics)."""
    from pendubot_codegen.model import build_model
    f, _ = truth_functions(1)
    p0 = dataclasses.replace(cfg.plant, b1=0.0, b2=0.0)
    pv = [getattr(p0, k) for k in TRUTH_PARAMS[:11]] + [0.05, 0.0, 0.01]
    e = build_model(p0).energy_total
    x = np.array([-1.2, 2.0, 2.5, -1.0])
    xdot = np.array(f(x, 0.0, pv)).ravel()
    h = 1e-6
    de = (float(e(x + h * xdot)) - float(e(x - h * xdot))) / (2 * h)
    assert de == pytest.approx(-0.05 * math.tanh(2.0 / 0.01) * 2.0, rel=1e-6)


def test_anywhere_and_either_sign_draws(cfg):
    """The new draws come after every other: a scenario that uses them draws the same
    rig, noise and touch as one that does not; the states fill their ranges."""
    base = {"campaign": {"seed": 5}, "truth": HARD["truth"]}
    touch = scenario_from_dict(base)
    anywhere = scenario_from_dict({**base, "initial": {"kind": "anywhere", "anywhere_dq1": 6.0,
                                                      "anywhere_dq2": 12.0}})
    kicks = scenario_from_dict({**base, "initial": {
        "kind": "balance", "kick_time": 1.0, "kick_either_sign": True,
        "kick_dq1": [0.0, 2.0], "kick_dq2": [3.0, 6.0]}})
    starts, k1, k2 = [], [], []
    for i in range(300):
        a, b, c = (draw_run(sc, cfg, i) for sc in (touch, anywhere, kicks))
        assert a.p == b.p == c.p and a.noise_seed == b.noise_seed == c.noise_seed
        assert a.offset == b.offset and a.zero == b.zero
        assert b.start_mode == 0 and c.start_mode == 1
        starts.append(b.x0)
        k1.append(c.kick[1])
        k2.append(c.kick[3])
    x = np.array(starts)
    assert np.all(np.abs(x[:, [0, 2]]) <= math.pi)
    assert np.all(np.abs(x[:, 1]) <= 6.0) and np.all(np.abs(x[:, 3]) <= 12.0)
    assert x[:, 0].min() < -3.0 and x[:, 0].max() > 3.0 and np.abs(x[:, 3]).max() > 11.0
    k1, k2 = np.array(k1), np.array(k2)
    assert np.all(np.abs(k1) <= 2.0) and np.all((3.0 <= np.abs(k2)) & (np.abs(k2) <= 6.0))
    assert 100 < np.count_nonzero(k2 > 0) < 200 and 100 < np.count_nonzero(k1 > 0) < 200


@pytest.mark.parametrize("raw", [HARD, HARD_ANGLES, GLITCHY, ANYWHERE],
                         ids=["chain rates", "angle step", "glitches", "anywhere"])
def test_c_rig_matches_the_python_reference(exe, cfg, design, raw):
    """Same rig in pdb_campaign and in Python (CasADi truth, Python controller, the
    chain written again): the same trajectory to 1e-9 over the first 2 s, and each
    sample's plant step is the CasADi RK4 of the state and applied torque. From
    anywhere, the runs go through the brake, the plan and the catch."""
    sc = scenario_from_dict(raw)
    _, rk4 = truth_functions(cfg.simulation.substeps)
    T = cfg.mpc.T
    braked = 0
    for i in range(4):
        spec = draw_run(sc, cfg, i)
        row, ctr = trace_run(exe, spec)
        pym, pytr = reference_run(spec, design)
        gap = compare(ctr, pytr, T)
        assert gap["ok"] and gap["mode_equal"], gap
        assert gap["measurement_gap"] <= TRAJECTORY_GAP
        for k in range(0, 300, 7):
            want = np.asarray(rk4(ctr.x[k], ctr.u_applied[k], np.array(spec.p), T)).ravel()
            assert np.max(np.abs(ctr.x[k + 1] - want)) <= 1e-12 * max(1, np.abs(want).max())
        if gap["parted_at_s"] is None:    # the whole run agrees: so must its figures
            assert row["class"] == pym["class"]
            assert row["switch_time"] == pytest.approx(pym["switch_time"], nan_ok=True)
        assert (row["glitches"], row["glitch_falls"]) == (pym["glitches"], pym["glitch_falls"])
        assert (row["glitches"] > 0) == (raw is GLITCHY)
        braked += int(np.any(ctr.mode == 2))
    assert braked > 0 or raw is not ANYWHERE


def test_c_metrics_match_the_python_metrics_on_one_trace(exe, cfg):
    """pdb_rig.c computes its figures online; rig_metrics from the trajectory."""
    from pendubot.sim.rig import reference_angles, rig_metrics
    for raw in (HARD, HARD_ANGLES, GLITCHY, {"campaign": {"runs": 3, "seed": 1, "duration": 8.0}},
                {"initial": {"kind": "balance", "kick_time": 1.0, "kick_dq2": [2.5, 2.8]},
                 "campaign": {"duration": 6.0}}):
        sc = scenario_from_dict(raw)
        for i in range(3):
            spec = draw_run(sc, cfg, i)
            row, tr = trace_run(exe, spec)
            m = rig_metrics(tr, spec, cfg.mpc.T, reference_angles(cfg))
            assert row["class"] == m["class"]
            for k in ("switch_time", "settling_time", "kick_recovery", "chatter", "max_abs_u"):
                assert row[k] == pytest.approx(m[k], rel=1e-12, abs=1e-15, nan_ok=True), k
            for k in ("max_err", "rms_err", "p2p_err"):
                assert [row[f"{k}_q1"], row[f"{k}_q2"]] == pytest.approx(m[k], rel=1e-9, nan_ok=True)
            assert (row["catches"], row["falls"]) == (m["catches"], m["falls"])
            assert [row[f"steps_{n}"] for n in ("ok", "nonfinite", "qp_maxiter", "qp_infeasible",
                                                 "qp_nonfinite", "qp_failed")] == m["status_counts"][:6]


def test_glitches_are_their_own_stream(exe, cfg):
    """Glitch keys change no other draw of a run, and without glitches the glitch seed
    changes nothing in C (the noise stream is not consumed for them)."""
    plain, glitchy = scenario_from_dict(HARD_ANGLES), scenario_from_dict(GLITCHY)
    names = [f.name for f in dataclasses.fields(RunSpec)
             if not f.name.startswith(("glitch_rate", "glitch_size", "nonfinite", "dropout", "freeze"))]
    for i in range(4):
        a, b = draw_run(plain, cfg, i), draw_run(glitchy, cfg, i)
        assert [getattr(a, n) for n in names] == [getattr(b, n) for n in names]
    spec = draw_run(plain, cfg, 0)
    other = dataclasses.replace(spec, glitch_seed=spec.glitch_seed ^ 12345)
    assert (json.dumps(run_chunk(exe, [spec], 60), sort_keys=True)         # NaN-safe
            == json.dumps(run_chunk(exe, [other], 60), sort_keys=True))


def test_a_fall_after_a_single_sample_glitch_is_counted(cfg):
    """rig_metrics' glitch_falls: falls at most 0.5 s (50 samples) after a jump or a
    non-finite sample, counted once each, a fall before the glitch or later not."""
    from pendubot.sim.rig import RigTrajectory, reference_angles, rig_metrics
    spec = draw_run(scenario_from_dict({"campaign": {"duration": 3.0}}), cfg, 0)
    mode = np.ones(300, int)
    mode[[20, 130, 260]] = 0                 # three falls (and catches again)
    z = np.zeros(300)
    tr = RigTrajectory(t=z, x=np.zeros((300, 4)), y=np.zeros((300, 4)), u=z, u_applied=z,
                       mode=mode, status=np.zeros(300, int), iterations=np.zeros(300, int),
                       nonfinite=False, glitches=3, single_glitches=(30, 80, 200))
    spec = dataclasses.replace(spec, start_mode=1)
    m = rig_metrics(tr, spec, cfg.mpc.T, reference_angles(cfg))
    assert (m["falls"], m["glitches"], m["glitch_falls"]) == (3, 3, 1)   # 130 - 80 = 50


def test_balancing_at_rest_is_a_success_from_the_first_sample(exe, cfg):
    """Closed form: start at the equilibrium, balancing, no kick, ideal rig: every
    sample is inside the tolerance, so settling is at 0 s and nothing is ever caught."""
    sc = scenario_from_dict({"initial": {"kind": "balance"}, "campaign": {"duration": 3.0}})
    row = run_chunk(exe, [draw_run(sc, cfg, 0)], 30)[0]
    assert row["class"] == "success" and row["catches"] == 0 and row["falls"] == 0
    assert row["settling_time"] == 0.0 and row["switch_time"] == 0.0
    assert row["max_err_q1"] < 1e-12 and row["max_abs_u"] < 1e-9


def test_a_run_does_not_depend_on_what_ran_before_it(exe, cfg):
    sc = scenario_from_dict(HARD)
    specs = [draw_run(sc, cfg, i) for i in range(5)]
    fwd = run_chunk(exe, specs, 30)
    back = run_chunk(exe, specs[::-1], 30)[::-1]
    alone = [run_chunk(exe, [s], 30)[0] for s in specs]
    assert _same(fwd, back) and _same(fwd, alone)


def _same(a, b) -> bool:
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


# --- faults ---------------------------------------------------------------------------------

def test_crashes_hangs_and_nonfinite_runs_are_recorded(exe, cfg):
    sc = scenario_from_dict({"campaign": {"runs": 8, "seed": 1, "duration": 1.0,
                                          "per_run_timeout": 3.0},
                             "success": {"hold": 0.5, "window": 0.5}})
    rows = chunk_task(str(exe), sc, cfg, list(range(8)), {2: "crash", 4: "hang", 5: "nonfinite"})
    assert [r["index"] for r in rows] == list(range(8))
    cls = {r["index"]: r["class"] for r in rows}
    assert cls[2] == "crashed" and "SIGSEGV" in rows[2]["message"]
    assert cls[4] == "hung" and "killed" in rows[4]["message"]
    assert cls[5] == "nonfinite"
    healthy = chunk_task(str(exe), sc, cfg, [0, 1, 3, 6, 7])
    assert _same([r for r in rows if r["index"] not in (2, 4, 5)], healthy)


def test_a_bad_spec_is_a_tool_error_not_a_failed_run(exe, cfg):
    from pendubot.sim.campaign import CampaignToolError
    sc = scenario_from_dict({"campaign": {"duration": 1.0}, "success": {"hold": 0.5}})
    spec = dataclasses.replace(draw_run(sc, cfg, 0), tol=-1.0)
    with pytest.raises(CampaignToolError, match="tol"):
        run_chunk(exe, [spec], 10)


# --- Dask -----------------------------------------------------------------------------------

def _campaign_files(out: Path) -> dict:
    return {n: (out / n).read_bytes() for n in ("runs.parquet", "summary.json")}


def test_one_and_two_workers_give_identical_files(tmp_path, capsys):
    outs = []
    for w in (1, 2):
        out = tmp_path / f"w{w}"
        assert main(["campaign", "--scenario", str(LIB / "rig.toml"), "--runs", "24",
                     "--workers", str(w), "--chunk", "5", "--no-progress", "--worst", "1",
                     "--out", str(out), "--csv"]) == 0
        outs.append(out)
    assert _campaign_files(outs[0]) == _campaign_files(outs[1])
    assert (outs[0] / "runs.csv").read_bytes() == (outs[1] / "runs.csv").read_bytes()
    rows = R.read_table(outs[0] / "runs.parquet")
    assert [r["index"] for r in rows] == list(range(24))
    s = json.loads((outs[0] / "summary.json").read_text())
    assert s["runs"] == 24 and sum(s["classes"].values()) == 24
    for f in ("success_map.png", "switch_settling.png", "timing.json", "scenario.toml"):
        assert (outs[0] / f).is_file()
    assert list((outs[0] / "worst_runs").glob("run_*.png"))
    printed = capsys.readouterr().out
    assert "scenario rig:" in printed and "runs/s" in printed


def test_an_injected_failure_is_in_the_result_files(tmp_path):
    out = tmp_path / "f"
    assert main(["campaign", "--scenario", str(LIB / "nominal.toml"), "--runs", "6",
                 "--workers", "1", "--no-progress", "--worst", "0", "--out", str(out),
                 "--inject", "3:crash", "--inject", "4:nonfinite"]) == 0
    rows = R.read_table(out / "runs.parquet")
    assert [r["class"] for r in rows][3:5] == ["crashed", "nonfinite"]
    assert json.loads((out / "summary.json").read_text())["failed_runs"]["crashed"] == [3]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_campaign_through_a_separate_scheduler_and_worker(tmp_path):
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    bindir = Path(sys.executable).parent
    sched = subprocess.Popen([str(bindir / "dask"), "scheduler", "--host", "127.0.0.1", "--port",
                              str(port), "--no-dashboard"], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, env=env, start_new_session=True)
    worker = None
    try:
        worker = subprocess.Popen([str(bindir / "dask"), "worker", addr, "--nthreads", "1",
                                   "--nworkers", "1", "--no-dashboard"], stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL, env=env, start_new_session=True)
        from dask.distributed import Client
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                with Client(addr, timeout="5s") as c:
                    if c.scheduler_info()["workers"]:
                        break
            except OSError:
                pass
            time.sleep(0.5)
        else:
            pytest.fail("the Dask scheduler and worker did not come up within 60 s")
        out = tmp_path / "s"
        assert main(["campaign", "--scenario", str(LIB / "kicks.toml"), "--runs", "12",
                     "--scheduler", addr, "--no-progress", "--worst", "0", "--out", str(out)]) == 0
        local = tmp_path / "l"
        assert main(["campaign", "--scenario", str(LIB / "kicks.toml"), "--runs", "12",
                     "--workers", "1", "--no-progress", "--worst", "0", "--out", str(local)]) == 0
        assert _campaign_files(out) == _campaign_files(local)
        assert json.loads((out / "timing.json").read_text())["where"] == addr
    finally:
        for p in (worker, sched):
            if p is not None:
                os.killpg(p.pid, signal.SIGTERM)
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)


def test_replay_gives_the_run_again_in_c_and_python(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["campaign", "--scenario", str(LIB / "encoder.toml"), "--runs", "3",
                 "--workers", "1", "--no-progress", "--worst", "0", "--out", str(out)]) == 0
    assert main(["campaign", "--replay", str(out), "--run", "2"]) == 0
    printed = capsys.readouterr().out
    assert "run 2: C" in printed and "within 1e-9" in printed
    r = json.loads((out / "replay" / "run_2.json").read_text())
    assert r["gap"]["ok"] and r["c"]["index"] == 2
    assert R.read_table(out / "runs.parquet")[2]["class"] == r["c"]["class"]
    for f in ("run_2_c.png", "run_2_python.png", "run_2_c.csv"):
        assert (out / "replay" / f).is_file()
    assert main(["campaign", "--replay", str(out), "--run", "3"]) == 2
    assert main(["campaign", "--replay", str(tmp_path), "--run", "0"]) == 2


def test_wilson_interval_closed_form():
    lo, hi = R.wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = R.wilson(50, 100)
    assert (lo, hi) == pytest.approx((0.4038, 0.5962), abs=1e-4)


def _campaign_processes() -> set:
    """pdb_campaign processes of this checkout's build (not another checkout's)."""
    exe = str(REPO / "build" / "generated" / "pdb_campaign")
    p = subprocess.run(["pgrep", "-f", "^" + exe], capture_output=True, text=True)
    return set(p.stdout.split())


def test_ctrl_c_stops_cleanly_and_keeps_what_finished(tmp_path):
    out = tmp_path / "int"
    before = _campaign_processes()
    p = subprocess.Popen([str(Path(sys.executable).parent / "pendubot"), "campaign", "--scenario",
                          str(LIB / "nominal.toml"), "--runs", "20000", "--workers", "2", "--chunk", "20",
                          "--no-progress", "--worst", "0", "--out", str(out), "--inject", "45:hang"],
                         start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, cwd=REPO)
    try:
        # Ctrl-C once runs are in flight (a pdb_campaign of this build is running) and a few
        # seconds of them are done: on a busy machine the design, the build check and the
        # cluster's start can take longer than a fixed wait, and a Ctrl-C during the
        # cluster's start is ignored (its workers must not inherit it)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and p.poll() is None and not (_campaign_processes() - before):
            time.sleep(0.5)
        time.sleep(5)
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err
    assert "Traceback" not in err and "interrupted: the runs that finished are kept" in err
    s = json.loads((out / "summary.json").read_text())
    rows = R.read_table(out / "runs.parquet")
    assert s["interrupted"] and not s["complete"] and 0 < s["runs"] == len(rows) < 20000
    assert len({r["index"] for r in rows}) == len(rows)
    time.sleep(2)   # the hung run's pdb_campaign died with its worker, none is left behind
    assert _campaign_processes() - before == set()


def test_a_catch_inside_the_hold_window_is_caught_late_not_fell(exe, cfg):
    """Nominal touch, 1.5 s run, hold 1 s: the catch comes at about 1.3 s."""
    sc = scenario_from_dict({"campaign": {"duration": 1.5, "seed": 1},
                             "success": {"hold": 1.0, "window": 0.2}})
    rows = run_chunk(exe, [draw_run(sc, cfg, i) for i in range(6)], 30)
    late = [r for r in rows if r["catches"] >= 1 and r["falls"] == 0]
    assert late and all(r["class"] == "caught_late" for r in late)


def test_coulomb_hunting_of_the_arm_is_a_limit_cycle(exe, cfg):
    """Balancing with 0.25 N m of Coulomb friction on the arm (beyond the default's
    Coulomb estimate, clipped at 0.1 N m) and the full state, nudged by a kick: the arm
    hunts."""
    sc = scenario_from_dict({"campaign": {"duration": 8.0, "seed": 2},
                             "success": {"hold": 3.0},
                             "initial": {"kind": "balance", "kick_time": 0.5, "kick_dq1": [0.5, 1.0]},
                             "truth": {"friction": {"coulomb1": 0.25}}})
    assert cfg.compensation.coulomb_max < 0.25
    rows = run_chunk(exe, [draw_run(sc, cfg, i) for i in range(3)], 30)
    for r in rows:
        assert r["class"] == "limit_cycle", r
        assert r["flips_q1"] >= 3 and r["p2p_err_q1"] > 0.01


def test_a_window_shorter_than_a_sample_is_refused(cfg):
    sc = scenario_from_dict({"success": {"window": 0.004}})
    with pytest.raises(ConfigError, match="success.window"):
        draw_run(sc, cfg, 0)


def test_campaign_bad_outputs_and_scheduler_are_one_line(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    assert main(["campaign", "--scenario", str(LIB / "nominal.toml"), "--runs", "2",
                 "--out", str(f), "--no-progress"]) == 2
    assert "is a file" in capsys.readouterr().err
    assert main(["campaign", "--scenario", str(LIB / "nominal.toml"), "--runs", "2",
                 "--table", str(f / "x.md"), "--no-progress"]) == 2
    assert main(["campaign", "--scenario", str(LIB / "nominal.toml"), "--runs", "2",
                 "--scheduler", f"tcp://127.0.0.1:{_free_port()}", "--no-progress",
                 "--out", str(tmp_path / "o")]) == 2
    assert "no Dask scheduler answers" in capsys.readouterr().err
    assert main(["campaign", "--scenario", str(LIB / "nominal.toml"), "--require", "2"]) == 2
    assert main(["campaign", "--scenario", str(LIB / "nominal.toml"), "--run", "3"]) == 2


def test_a_value_the_c_refuses_is_bad_input_before_any_run(tmp_path, capsys, exe, cfg):
    from pendubot.sim.campaign import CampaignToolError, check_specs
    spec = dataclasses.replace(draw_run(scenario_from_dict({}), cfg, 0), tol=-1.0)
    with pytest.raises(CampaignToolError, match="tol"):
        check_specs(exe, [spec])
    # a subnormal noise is a number all the same
    ok = dataclasses.replace(spec, tol=0.01, noise=(1e-310, 0.0, 0.0, 0.0))
    check_specs(exe, [ok])

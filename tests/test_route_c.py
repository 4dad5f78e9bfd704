"""The route supervisor's C (runtime_c/pdb_route.c, cside/route_cbinding.py) against the Python
supervisor it ports (nmpc/route_controller.RouteController on the same C NMPC, estimator and
linear MPC): the same torque at every sample, to the bit, on the campaigns' rigs (from rest and
from anywhere, a route that times out, glitched angles), the same judged rows; its refusals of
bad routes; the closed loop under ASan and UBSan."""
import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pendubot.cside.build import build, build_folder
from pendubot.cside.nmpc_cbinding import CNmpcLib, sanitizer_env
from pendubot.cside.route_cbinding import CRoute
from pendubot.nmpc.problem import ocp_from_config
from pendubot.nmpc.route import RouteSpec
from pendubot.nmpc.route_campaign import (build_nmpc, choose_supervisor, draw_route_run, judge,
                                          make_route_controller)
from pendubot.sim.rig import simulate_rig
from pendubot.sim.scenario import load_scenario
from pendubot_codegen.config import ConfigError, load_config
from pendubot_codegen.export import generate
from pendubot_codegen.design import make_design
from pendubot_codegen.model import build_model, truth_functions
from pendubot_codegen.task import EQUILIBRIA
from pendubot_codegen.nmpc_export import rows_per_stage

ROOT = Path(__file__).resolve().parents[1]
ROUTE_CFG = ROOT / "configs" / "route.toml"
SC = ROOT / "configs" / "campaigns"


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """(cfg, generated folder, libpdb.so) of configs/route.toml."""
    cfg = load_config(ROUTE_CFG)
    gen = tmp_path_factory.mktemp("route_c") / "generated"
    generate(make_design(cfg), gen)
    return cfg, gen, build(gen, tmp_path_factory.mktemp("route_c_build"))


@pytest.fixture(scope="module")
def pair(built, tmp_path_factory):
    """(the Python supervisor, the C one, the ocp, the truth's RK4) on one build."""
    cfg, gen, lib = built
    ocp = ocp_from_config(cfg)
    nmpc = CNmpcLib(build_nmpc(cfg, tmp_path_factory.mktemp("route_c_nmpc")), ocp.N,
                    max(max(rows_per_stage(ocp)), 1))
    py, _ = make_route_controller(cfg, nmpc, lib, "c", gen)
    return py, CRoute(lib.with_name("libpdb_route.so"), cfg.mpc.T), ocp, truth_functions(
        cfg.simulation.substeps)[1]


def _fly(ctl, spec, rk4):
    ctl.spec = spec.route
    return simulate_rig(spec.rig, ctl, rk4, ctl.T, until=lambda k: ctl.done())


@pytest.mark.parametrize("scenario, index, glitched", [
    ("route_rig_top.toml", 0, False),     # down-down -> mid (the linear MPC) -> up-up
    ("route_rig_top.toml", 67, False),    # a route whose top times out (the NMPC cold again)
    ("route_anywhere_rig_top.toml", 3, False),   # from a spinning start
    ("route_rig.toml", 5, True),          # four legs, on angles with jumps, NaNs, dropouts
])
def test_c_supervisor_is_the_python_one(built, pair, scenario, index, glitched):
    cfg = built[0]
    py, c, ocp, rk4 = pair
    sc = load_scenario(SC / scenario)
    spec = draw_route_run(sc, cfg, index)
    if glitched:
        spec = dataclasses.replace(spec, rig=dataclasses.replace(
            spec.rig, glitch_seed=7, glitch_rate=1.0, glitch_size=(0.5, 1.5), nonfinite_rate=1.0,
            dropout_rate=1.0, dropout_max=5, freeze_rate=1.0, freeze_max=5))
    t_py, t_c = _fly(py, spec, rk4), _fly(c, spec, rk4)
    assert len(t_py.u) == len(t_c.u) > 500
    np.testing.assert_array_equal(t_c.u, t_py.u)
    np.testing.assert_array_equal(t_c.mode, t_py.mode)       # the leg index
    np.testing.assert_array_equal(t_c.status, t_py.status)
    if glitched:
        assert t_c.glitches > 0
    r_py, r_c = judge(spec, py, t_py, ocp), judge(spec, c, t_c, ocp)
    assert r_c == r_py
    for name in ("restarts", "qp_failures", "no_state", "hold_switches"):
        assert getattr(c, name) == getattr(py, name), name
    if index == 67:
        assert r_c["class"] == "timeout"


def test_full_state_step_holds_the_route(pair):
    """pdb_route_step on the exact state, nominal plant: down-down -> mid -> up-up reached."""
    c, ocp = pair[1], pair[2]
    c.spec = RouteSpec(("down-down", "mid", "up-up"), dwell=1.0)
    c.reset()
    x = np.array(EQUILIBRIA["down-down"]) + [0.0, 0.0, 0.05, 0.0]
    plant = build_model(ocp.plant, substeps=10)
    for _ in range(3000):
        r = c.step(x)
        x = plant.step(x, r.u, 0.01)
        if c.done():
            break
    seq = c.seq
    assert seq.state == "complete" and [lg.target for lg in seq.legs] == ["mid", "up-up"]
    assert all(lg.k_reached is not None for lg in seq.legs)
    assert abs(x[0] - np.pi / 2) < 0.05 and abs(x[2]) < 0.05


@pytest.mark.parametrize("field, value, says", [
    ("legs", ("mid",), "needs"),
    ("legs", ("down-down", "mid", "mid"), "twice"),   # (alone, mid -> mid is the regulator's)
    ("legs", ("mid", "top"), "not an equilibrium"),
    ("dwell", -1.0, "dwell"),
    ("tol_angle", float("nan"), "tol_angle"),
    ("leg_timeout", 1e9, "leg_timeout"),
])
def test_bad_routes_are_named(pair, field, value, says):
    """The binding checks as the Python does (route.check_spec, parse_route's rules), the C
    again (PDB_ROUTE_ERR_ARG), nothing changed."""
    c = pair[1]
    good = RouteSpec(("down-down", "mid"))
    c.spec = dataclasses.replace(good, **{field: value})
    with pytest.raises((ConfigError, ValueError), match=says):
        c.reset()
    c.spec = good
    c.reset()


def test_c_refuses_what_the_binding_would_not_send(pair):
    """pdb_route_set itself: a leg index out of range, two legs the same in a route of more
    than one leg, a NaN dwell, a restart_bad_guess neither 0 nor 1: ERR_ARG; one leg from an
    equilibrium to itself (the regulator's) taken."""
    import ctypes as C
    from pendubot.cside.route_cbinding import Spec
    c = pair[1]
    for legs, dwell, bad_guess, want in (((0, 9), 1.0, 0, 1), ((0, 1, 1), 1.0, 0, 1),
                                         ((0, 1), float("nan"), 0, 1), ((0, 1), 1.0, 2, 1),
                                         ((1, 1), 1.0, 1, 0)):
        s = Spec()
        s.n_legs = len(legs) - 1
        for i, leg in enumerate(legs):
            s.legs[i] = leg
        for i in range(s.n_legs):
            s.dwell[i] = dwell
        s.settle, s.tol_angle, s.tol_rate, s.leg_timeout = 0.5, 0.05, 0.5, 10.0
        s.restart_bad_guess = bad_guess
        assert c.lib.pdb_route_set(c.buf, C.byref(s)) == want, legs
    assert c.lib.pdb_route_step_angles(None, None, None) == 1


def test_a_route_set_mid_run_waits_for_the_reset(pair):
    """pdb_route_set during a run changes the next run's route, not this one's (a shorter
    route set after its legs had started would have overrun the leg table), and a step
    before any reset is refused (PDB_ROUTE_ERR_INIT, nothing run)."""
    import ctypes as C
    from pendubot.cside.route_cbinding import Spec
    c = pair[1]
    fresh = CRoute(c.lib._name, c.T, RouteSpec(("down-down", "mid")))
    with pytest.raises(ValueError, match="not ready"):
        fresh.step([0.0, 0.0, 0.0, 0.0])
    long_route = ("down-down", "mid", "up-up", "up-down", "mid", "up-up")
    c.spec = RouteSpec(long_route, dwell=0.0, settle=0.01)
    c.reset()
    for k in range(4):   # at each leg's equilibrium: a leg reached and ended every sample
        c.step(np.array(EQUILIBRIA[long_route[k + 1]]))
    assert len(c.seq.legs) == 4
    s = Spec()
    s.n_legs, s.legs[0], s.legs[1], s.dwell[0] = 1, 0, 1, 0.0
    s.settle, s.tol_angle, s.tol_rate, s.leg_timeout = 0.5, 0.05, 0.5, 10.0
    assert c.lib.pdb_route_set(c.buf, C.byref(s)) == 0
    for _ in range(3):   # the fifth leg, then the end of the route
        c.step(np.array(EQUILIBRIA[long_route[-1]]))
    seq = c.seq
    assert [lg.target for lg in seq.legs] == list(long_route[1:]) and seq.state == "complete"


def test_supervisor_choice(built):
    cfg = built[0]
    assert choose_supervisor(cfg, None) == "c"
    assert choose_supervisor(cfg, "python") == "python"
    with pytest.raises(ConfigError, match="--supervisor"):
        choose_supervisor(cfg, "matlab")
    plan = load_config(ROOT / "configs" / "dfki_plan_nmpc.toml")   # NMPC bounds not the LMPC's
    assert choose_supervisor(plan, None) == "python"
    with pytest.raises(ConfigError, match="must be the linear MPC's"):
        choose_supervisor(plan, "c")
    # what the Python supervisor refuses, the C is not chosen for either
    from conftest import replace_section
    kf = replace_section(cfg, "estimator", kind="kf")
    with pytest.raises(ConfigError, match='"kf"'):
        choose_supervisor(kf, "c")
    wide = replace_section(cfg, "nmpc", u_min=-0.8, u_max=0.8)
    with pytest.raises(ConfigError, match="must be the linear MPC's"):
        choose_supervisor(wide, "c")


SANITIZED = r"""
import json, sys
from pathlib import Path
import numpy as np
sys.path[:0] = [sys.argv[3], sys.argv[4]]
from pendubot.cside.route_cbinding import CRoute
from pendubot.nmpc.route import RouteSpec
c = CRoute(Path(sys.argv[1]), 0.01, RouteSpec(("down-down", "mid", "up-up"), dwell=0.5))
c.reset()
q = np.loadtxt(sys.argv[2])
print(json.dumps([c.step_angles(qk).u for qk in q]))
"""


def _sanitized_replay(gen, tmp: Path, script: str, q: np.ndarray) -> list:
    """The torques `script` prints, run on a -fsanitize=address,undefined build of gen's
    libpdb_route.so fed the angles q; no sanitizer report (else the test fails)."""
    san = build_folder(gen, tmp / "san", sanitize=True, target="pdb_route_shared") / "libpdb_route.so"
    np.savetxt(tmp / "q.txt", q)
    (tmp / "run.py").write_text(script)
    out = subprocess.run([sys.executable, str(tmp / "run.py"), str(san), str(tmp / "q.txt"),
                          str(ROOT / "python"), str(ROOT / "codegen")], env=sanitizer_env(),
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "runtime error" not in out.stderr and "AddressSanitizer" not in out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_route_under_sanitizers(built, pair, tmp_path):
    """The C supervisor on a -fsanitize=address,undefined build, fed the angles of a plain run
    (with a NaN sample and a 1 rad jump): no report, the plain build's torques."""
    cfg, gen, _ = built
    c, rk4 = pair[1], pair[3]
    spec = draw_route_run(load_scenario(SC / "route_rig_top.toml"), cfg, 1)
    c.spec = RouteSpec(("down-down", "mid", "up-up"), dwell=0.5)
    c.reset()
    tr = simulate_rig(dataclasses.replace(spec.rig, duration=6.0), c, rk4, cfg.mpc.T)
    q = tr.y[:, [0, 2]].copy()   # the estimates the plain run flew on: fed back as angles here
    q[150] = np.nan
    q[400, 1] += 1.0
    c.reset()
    plain = [c.step_angles(qk).u for qk in q]
    np.testing.assert_array_equal(_sanitized_replay(gen, tmp_path, SANITIZED, q), plain)


def test_target_flies_the_route(built, tmp_path, capsys):
    """`pendubot target run` with controller.kind = "nmpc": pendubot_target_route in real time
    on the sim driver's encoder angles, down-down -> mid, held at mid to the end; the legs the
    Python leg logic finds again in the telemetry are the ones the C printed."""
    from pendubot.cli import main
    cfg, gen, _ = built
    rc = main(["target", "run", "--config", str(ROUTE_CFG), "--generated", str(gen),
               "--duration", "4", "--route", "down-down,mid", "--dwell", "0.5",
               "--out", str(tmp_path), "--target-arg=--angles-only", "--target-arg=1",
               "--target-arg=--counts-per-rev", "--target-arg=8000"])
    out = capsys.readouterr().out
    assert rc == 0, out
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["complete"] and m["held_at_end"] and m["timing"]["steps"] == 400
    t_py = m["legs"][0]["t_start_s"] + m["legs"][0]["time_to_reach_s"]
    assert f"mid reached at {t_py:.2f} s" in m["target"]
    assert (tmp_path / "route.png").is_file()


@pytest.mark.parametrize("opts, says", [
    (["--route", "down-down,top"], "not an equilibrium"),
    (["--dwell", "-1"], "dwell"),
])
def test_target_route_options_named(built, tmp_path, capsys, opts, says):
    from pendubot.cli import main
    _, gen, _ = built
    assert main(["target", "run", "--config", str(ROUTE_CFG), "--generated", str(gen),
                 "--duration", "1", "--out", str(tmp_path), *opts]) == 2
    assert says in capsys.readouterr().err
    assert not (tmp_path / "telemetry.csv").exists()   # refused before the target ran


def test_target_exe_names_a_bad_route(built):
    """The executable's own check (a caller other than `pendubot target run`): exit 2, named."""
    exe = built[2].parent / "pendubot_target_route"
    p = subprocess.run([str(exe), "--route", "mid,mid", "--duration", "0.1"], capture_output=True,
                       text=True, timeout=30)
    assert p.returncode == 2 and "--route = mid,mid" in p.stderr
    p = subprocess.run([str(exe), "--tol-angle", "9", "--duration", "0.1"], capture_output=True,
                       text=True, timeout=30)
    assert p.returncode == 2 and "--tol-angle = 9: must be 1.25e-6..pi" in p.stderr
    p = subprocess.run([str(exe), "--route", "mid,,up-up", "--duration", "0.1"], capture_output=True,
                       text=True, timeout=30)
    assert p.returncode == 2 and "--route = mid,,up-up" in p.stderr


def _have_cross_tools() -> bool:
    return all(shutil.which(t) for t in ("arm-none-eabi-gcc", "qemu-system-arm"))


@pytest.mark.skipif(not _have_cross_tools() and os.environ.get("PDB_REQUIRE_PIL") != "1",
                    reason="needs gcc-arm-none-eabi and qemu-system-arm (.ci/run installs them)")
def test_supervisor_on_the_board(built, tmp_path, capsys):
    """`pendubot pil --supervisor`: a rig's route (route_rig_top's run 2, 8000-count angles) on
    the Cortex-M7 under QEMU: the host's torques to rounding, the same legs, sources and
    statuses at every sample, each sample within T at 480 MHz (instruction counts)."""
    from pendubot.cli import main
    _, gen, _ = built
    js = tmp_path / "pil.json"
    rc = main(["pil", "--config", str(ROUTE_CFG), "--generated", str(gen), "--build-dir",
               str(tmp_path / "b"), "--supervisor", "--run", "2", "--json", str(js)])
    assert rc == 0, capsys.readouterr().out
    r = json.loads(js.read_text())
    assert r["torque_gap"] <= 1e-6 and r["legs_identical"] and r["sources_identical"]
    assert r["run"]["host_class"] == "complete" and r["run"]["samples"] > 1000
    assert set(r["instructions"]["by_source"]) == {"lmpc", "nmpc", "held"}
    assert r["instructions"]["within_T"] and r["stack_measured_bytes"] > 1000


@pytest.mark.parametrize("opts, says", [
    (["--supervisor", "--route", "mid,up-up"], "--route: not with --supervisor"),
    (["--supervisor", "--scenario", str(SC / "rig.toml")], "not a route scenario"),
    (["--supervisor", "--run", "5000"], "--run = 5000"),
    (["--run", "1"], "--run: with --supervisor only"),
])
def test_pil_supervisor_options_named(built, tmp_path, capsys, opts, says):
    from pendubot.cli import main
    _, gen, _ = built
    assert main(["pil", "--config", str(ROUTE_CFG), "--generated", str(gen), "--build-dir",
                 str(tmp_path), *opts]) == 2
    assert says in capsys.readouterr().err


def test_spin_brake_guess_restarts_and_recentre_as_the_python(tmp_path_factory):
    """configs/dfki_nmpc.toml (DFKI's plant; the NMPC flies every leg, [nmpc] spin_rate 30
    rad/s, guess_rate 60 rad/s) from route_anywhere_rig_top's spinning starts: the paths the
    route campaigns' configuration never takes (the spin brake, a diverged guess's cold
    restart, a reference moved by a turn), the same torques to the bit and the same counts."""
    cfg = load_config(ROOT / "configs" / "dfki_nmpc.toml")
    gen = tmp_path_factory.mktemp("dfki_route") / "generated"
    generate(make_design(cfg), gen)
    b = tmp_path_factory.mktemp("dfki_route_build")
    for target in ("pdb_shared", "pdb_route_shared"):   # the two libraries this test loads
        build_folder(gen, b, target=target)
    lib = b / "libpdb.so"
    ocp = ocp_from_config(cfg)
    nmpc = CNmpcLib(build_nmpc(cfg, tmp_path_factory.mktemp("dfki_route_nmpc")), ocp.N,
                    max(max(rows_per_stage(ocp)), 1))
    py, _ = make_route_controller(cfg, nmpc, lib, "c", gen)
    c = CRoute(lib.with_name("libpdb_route.so"), cfg.mpc.T)
    rk4 = truth_functions(cfg.simulation.substeps)[1]
    sc = load_scenario(SC / "route_anywhere_rig_top.toml")
    seen = dict(spins=0, diverged_guesses=0, recentred=0)
    for index in (1, 3):
        spec = draw_route_run(sc, cfg, index)
        t_py, t_c = _fly(py, spec, rk4), _fly(c, spec, rk4)
        np.testing.assert_array_equal(t_c.u, t_py.u)
        np.testing.assert_array_equal(t_c.status, t_py.status)
        for name in ("spins", "diverged_guesses", "restarts", "qp_failures"):
            assert getattr(c, name) == getattr(py, name), name
        assert c.seq.recentred == py.seq.recentred
        seen["spins"] += c.spins
        seen["diverged_guesses"] += c.diverged_guesses
        seen["recentred"] += c.seq.recentred
    assert all(v > 0 for v in seen.values()), seen   # each path taken


def test_supervisor_bench_replays_the_loop(built):
    """`pendubot bench`'s supervisor rows: the harness (runtime_c/pdb_route_replay.c) fed the
    recorded angles reproduces the host loop's torques and sources (else it raises), the
    samples split by source, every time positive."""
    from pendubot.cside.bench_nmpc import bench_supervisor, supervisor_lines
    cfg, _, lib = built
    s = bench_supervisor(cfg, lib.with_name("libpdb_route.so"), repeats=2)
    assert s["samples"] > 1000 and set(s["by_source_us"]) == {"lmpc", "nmpc", "held"}
    assert sum(v["samples"] for v in s["by_source_us"].values()) == s["samples"]
    assert all(v["median"] > 0 for v in s["by_source_us"].values())
    assert any("every sample" in ln for ln in supervisor_lines(s))


def test_target_starts_at_the_routes_first_equilibrium(built, tmp_path, capsys):
    """A route from mid starts the sim plant at mid (touched), not hanging: mid -> up-up by the
    NMPC alone, the arm never near hanging."""
    from pendubot.cli import main
    _, gen, _ = built
    rc = main(["target", "run", "--config", str(ROUTE_CFG), "--generated", str(gen),
               "--duration", "5", "--route", "mid,up-up", "--dwell", "0.5", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0, out
    x = np.loadtxt(tmp_path / "trajectory.csv", delimiter=",", skiprows=1, usecols=(1, 2, 3, 4))
    assert abs(x[0, 0] + np.pi / 2) < 1e-9 and abs(x[0, 2] - np.pi) < 0.1   # mid, touched
    assert x[:, 0].min() > -np.pi / 2 - 0.5                                  # no swing from hanging
    assert "every leg reached" in out


def test_route_campaign_refuses_a_linear_mpc_configuration(tmp_path, capsys):
    """A route is the NMPC's: a route scenario with the default (linear MPC) configuration is
    refused before anything runs, naming both."""
    from pendubot.cli import main
    assert main(["campaign", "--scenario", str(SC / "route_top.toml"), "--runs", "2",
                 "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert 'controller.kind is "nmpc"' in err and "route_top.toml" in err
    assert not (tmp_path / "c").exists()


def _fly_dfki(ctl, sc, spec, angles=None):
    """(their run's row without its wall time, (torque, status) of every C sample) of one
    run of DFKI's board sc through their interface; the angles each sample got appended to
    `angles` if given."""
    from pendubot.integrations.dfki_benchmark import run_one
    inner = ctl.c
    seen, step = [], inner.step_angles

    def recorded(q):
        r = step(q)
        seen.append((r.u, r.status))
        if angles is not None:
            angles.append([float(q[0]), float(q[1])])
        return r
    inner.step_angles = recorded
    try:
        row = run_one(sc, spec, ctl)
    finally:
        del inner.step_angles
    row.pop("wall_s")
    return row, np.array(seen)


SANITIZED_REGULATOR = r"""
import json, sys
from pathlib import Path
import numpy as np
sys.path[:0] = [sys.argv[3], sys.argv[4]]
from pendubot.cside.route_cbinding import c_regulator
c = c_regulator(Path(sys.argv[1]), "up-up", 0.01, lmpc=True)
q = np.loadtxt(sys.argv[2])
print(json.dumps([c.step_angles(qk).u for qk in q]))
"""


def test_dfki_regulator_as_the_python(tmp_path_factory):
    """The regulator behind DFKI's interface on its C (make_controller's supervisor "c":
    route_cbinding.c_regulator) against the Python regulator on the same C NMPC: dfki_nmpc.toml
    with guess_rate 0, so diverged guesses reach their QP (PDB_NMPC_QP_BADARG) and restart the
    NMPC cold at once (restart_bad_guess). Their robustness board's run 160 (a model level) and
    v3's run 0 (random resets: the reset and the counters summed over them): the same torques
    and statuses at every sample, the same rows; without restart_bad_guess run 160 flies
    otherwise, so that path is taken."""
    from pendubot.cside.route_cbinding import c_regulator
    from pendubot.integrations.dfki_benchmark import load_dfki_scenario
    from pendubot.integrations.double_pendulum import PendubotController, _nmpc_regulator
    text = (ROOT / "configs" / "dfki_nmpc.toml").read_text()
    assert text.count("guess_rate = 60.0\n") == 1
    cfg_path = tmp_path_factory.mktemp("dfki_reg") / "dfki_no_guess_rate.toml"
    cfg_path.write_text(text.replace("guess_rate = 60.0\n", "guess_rate = 0.0\n"))
    cfg = load_config(cfg_path)
    gen = cfg_path.parent / "generated"
    generate(make_design(cfg), gen)
    b = tmp_path_factory.mktemp("dfki_reg_build")
    for target in ("pdb_shared", "pdb_route_shared"):
        build_folder(gen, b, target=target)
    lib = b / "libpdb.so"
    nmpc = build_nmpc(cfg, tmp_path_factory.mktemp("dfki_reg_nmpc"))
    py = _nmpc_regulator(cfg, lib, gen, nmpc)
    c = c_regulator(lib.with_name("libpdb_route.so"), cfg.task.equilibrium, cfg.mpc.T)

    def fly(inner, sc, spec):
        return _fly_dfki(PendubotController(inner, cfg.mpc.T, sc.measure, sc.hold), sc, spec)

    for board, index in (("robustness_v2", 160), ("simulation_v3", 0)):
        sc = load_dfki_scenario(SC / "dfki" / f"{board}.toml")
        spec = sc.specs()[index]
        (row_c, u_c), (row_py, u_py) = fly(c, sc, spec), fly(py, sc, spec)
        assert len(u_c) > 900
        np.testing.assert_array_equal(u_c, u_py)
        assert row_c == row_py
        if board == "robustness_v2":
            assert (u_c[:, 1] == 6).sum() > 0   # PDB_NMPC_QP_BADARG: the path is taken
            c.restart_bad_guess = False
            u_rule = fly(c, sc, spec)[1]
            c.restart_bad_guess = True
            assert len(u_rule) != len(u_c) or not np.array_equal(u_rule, u_c)
        else:
            assert row_c["restarts"] > 0 and row_c["nmpc_restarts"] > 0   # their resets


def test_regulator_supervisor_choice():
    """make_controller's supervisor: "c" where the configuration has the C regulator (the NMPC
    alone, or behind the linear MPC on an EKF of its own), "python" (with the reason named for
    "c") where the NMPC's estimator is not the linear MPC's model with other data, or the
    estimator a kf; a bad value named."""
    from pendubot.integrations.double_pendulum import choose_regulator
    cfgs = ROOT / "configs"
    assert choose_regulator(load_config(cfgs / "dfki_nmpc.toml"), None) == "c"
    assert choose_regulator(load_config(cfgs / "dfki_nmpc.toml"), "python") == "python"
    plan = load_config(cfgs / "dfki_plan_nmpc.toml")   # the linear MPC first, an EKF of its own
    assert choose_regulator(plan, None) == "c"
    from conftest import replace_section
    for key, value in (("substeps", 3), ("kind", "difference"), ("disturbance_noise", 0.0)):
        over = type(plan.nmpc.estimator)(tuple({**plan.nmpc.estimator.as_dict(), key: value}.items()))
        other = dataclasses.replace(plan, nmpc=dataclasses.replace(plan.nmpc, estimator=over))
        assert choose_regulator(other, None) == "python"
        with pytest.raises(ConfigError, match="nmpc.estimator"):
            choose_regulator(other, "c")
    with pytest.raises(ConfigError, match='"kf"'):
        choose_regulator(replace_section(plan, "estimator", kind="kf"), "c")
    with pytest.raises(ConfigError, match="'rust'"):
        choose_regulator(load_config(cfgs / "dfki_nmpc.toml"), "rust")


@pytest.fixture(scope="module")
def plan_built(tmp_path_factory):
    """(config path, cfg, generated folder, {folder: libpdb.so}) of configs/dfki_plan_nmpc.toml,
    its nmpc_estimator/ built too."""
    from pendubot_codegen.config import NMPC_ESTIMATOR_DIR
    config = ROOT / "configs" / "dfki_plan_nmpc.toml"
    cfg = load_config(config)
    gen = tmp_path_factory.mktemp("dfki_plan") / "generated"
    generate(make_design(cfg), gen)
    b = tmp_path_factory.mktemp("dfki_plan_build")
    for target in ("pdb_shared", "pdb_route_shared"):
        build_folder(gen, b, target=target)
    est = build_folder(gen / NMPC_ESTIMATOR_DIR, tmp_path_factory.mktemp("dfki_plan_est"),
                       target="pdb_shared") / "libpdb.so"
    return config, cfg, gen, {gen.resolve(): b / "libpdb.so", (gen / NMPC_ESTIMATOR_DIR).resolve(): est}


def _prebuilt(monkeypatch, libs):
    """make_controller's own build (everything) replaced by the libraries built here."""
    monkeypatch.setattr("pendubot.command_common.generated_lib",
                        lambda d, folder, sanitize=False: (libs[Path(folder).resolve()], "test"))


def test_dfki_plan_regulator_as_the_python(plan_built, tmp_path_factory, monkeypatch):
    """dfki_plan_nmpc.toml behind DFKI's interface, make_controller's "c" against its "python":
    the linear MPC flying each start on its own angle step until its first brake, then the NMPC
    on the lost weights ([nmpc] lost_Q) and its own EKF ([nmpc.estimator]: pdb_route_est.c, the
    EKF compiled again on its delay and noises). Their robustness board's run 111 (a model
    level: the plan lost, the NMPC takes over on the lost weights, up at the end), run 111 again
    on the same controllers (the reset after a take-over on the lost weights: the OCP's back),
    and v3's run 0 (15 resets: the first start flown by the linear MPC throughout, the others
    braked at once): the same torques and statuses at every sample, the same rows; run 111's
    angles replayed on an ASan/UBSan build: no report, the same torques."""
    from pendubot.cside.route_cbinding import CRoute
    from pendubot.integrations.dfki_benchmark import load_dfki_scenario
    from pendubot.integrations.double_pendulum import make_controller
    from pendubot.nmpc.route_controller import RouteController
    config, cfg, gen, libs = plan_built
    _prebuilt(monkeypatch, libs)
    nmpc = build_nmpc(cfg, tmp_path_factory.mktemp("dfki_plan_nmpc"))
    for board, index in (("robustness_v2", 111), ("simulation_v3", 0)):
        sc = load_dfki_scenario(SC / "dfki" / f"{board}.toml")
        c = make_controller(config, gen, sc.measure, sc.hold)              # the default: the C
        py = make_controller(config, gen, sc.measure, sc.hold, nmpc_lib=nmpc, supervisor="python")
        assert isinstance(c.c, CRoute) and isinstance(py.c, RouteController)
        spec = sc.specs()[index]
        for again in ((False, True) if board == "robustness_v2" else (False,)):
            angles = []
            (row_c, u_c), (row_py, u_py) = _fly_dfki(c, sc, spec, angles), _fly_dfki(py, sc, spec)
            assert len(u_c) > 900
            np.testing.assert_array_equal(u_c, u_py)
            assert row_c == row_py
            assert row_c["nmpc_lmpc_samples"] > 0
            if board == "robustness_v2":
                assert row_c["nmpc_lost_takeovers"] == 1 and row_c["success"]
                if not again:   # (one run, no restart: the angles alone decide the torques)
                    q, u_111 = np.array(angles), u_c[:, 0]
                else:           # the reset restored the OCP's weights: the first flight again
                    np.testing.assert_array_equal(u_c[:, 0], u_111)
            else:
                assert row_c["restarts"] > 0
    # the brake, the lost weights and the second EKF under ASan/UBSan: robustness run 111's
    # angles replayed, no report, the plain build's torques
    np.testing.assert_array_equal(_sanitized_replay(
        gen, tmp_path_factory.mktemp("dfki_plan_san"), SANITIZED_REGULATOR, q), u_111)


@pytest.mark.skipif(not _have_cross_tools() and os.environ.get("PDB_REQUIRE_PIL") != "1",
                    reason="needs gcc-arm-none-eabi and qemu-system-arm (.ci/run installs them)")
def test_dfki_regulator_on_the_board(plan_built, monkeypatch, tmp_path, capsys):
    """`pendubot pil --supervisor --scenario <a DFKI board>`: dfki_plan_nmpc's regulator on the
    Cortex-M7 under QEMU, fed the angles of their robustness run 111 (the linear MPC, its brake,
    the NMPC on the lost weights): the host's torques to rounding, the same sources and
    statuses; the instruction counts reported (within T or not, the samples over it counted);
    a board run with resets refused, named."""
    from pendubot.cli import main
    config, _, gen, libs = plan_built
    _prebuilt(monkeypatch, libs)
    js = tmp_path / "pil.json"
    board = SC / "dfki" / "robustness_v2.toml"
    rc = main(["pil", "--config", str(config), "--generated", str(gen), "--build-dir",
               str(tmp_path / "b"), "--supervisor", "--scenario", str(board), "--run", "111",
               "--json", str(js)])
    out = capsys.readouterr().out
    assert rc == 0, out
    r = json.loads(js.read_text())
    assert r["torque_gap"] <= 1e-6 and r["sources_identical"] and r["statuses_identical"]
    assert r["run"]["regulator"] and r["run"]["lmpc_until_brake"]
    by = r["instructions"]["by_source"]
    assert by["lmpc"]["samples"] > 0 and by["nmpc"]["samples"] > 0
    ins = r["instructions"]
    assert (ins["samples_over_T"] == 0) == ins["within_T"] == ("NOT within T" not in out)
    assert main(["pil", "--config", str(config), "--generated", str(gen), "--build-dir",
                 str(tmp_path / "b"), "--supervisor", "--scenario",
                 str(SC / "dfki" / "simulation_v3.toml"), "--run", "0"]) == 2
    assert "restarts the controller" in capsys.readouterr().err


def test_route_on_the_mhe_builds_and_flies(tmp_path_factory):
    """An NMPC configuration whose [estimator] is the MHE (no [nmpc.estimator]): the route
    supervisor runs the linear MPC folder's own estimator (pdb_estimator.c, any kind), its
    library builds, and a route's first samples step."""
    from conftest import replace_section
    cfg = replace_section(load_config(ROUTE_CFG), "estimator", kind="mhe")
    gen = tmp_path_factory.mktemp("route_mhe") / "generated"
    generate(make_design(cfg), gen)
    assert (gen / "pdb_route_data.h").is_file()
    lib = build_folder(gen, tmp_path_factory.mktemp("route_mhe_build"),
                       target="pdb_route_shared") / "libpdb_route.so"
    c = CRoute(lib, cfg.mpc.T, RouteSpec(("down-down", "mid")))
    c.reset()
    u = [c.step_angles([-np.pi / 2, 0.01]).u for _ in range(5)]
    assert all(np.isfinite(u)) and c.seq.legs[0].target == "mid"

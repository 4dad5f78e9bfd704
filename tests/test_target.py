"""The real-time target: the sim driver against the Python closed loop, the UDP
link against a Python plant with packet faults and a silent plant, signals, and
bad arguments. Real time runs here (seconds of wall clock); timing is reported,
never asserted (shared machines)."""
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pendubot.target import packets
from pendubot.cside.build import build
from pendubot.cside.cbinding import CController
from pendubot.sim.simulate import initial_state, simulate
from pendubot.target.run import IO_TIMEOUT, free_udp_port, read_telemetry, run_target

GEN = Path(__file__).resolve().parents[1] / "generated"


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory):
    return build(GEN, tmp_path_factory.mktemp("build")).parent


def test_sim_driver_is_the_closed_loop(build_dir, cfg, tmp_path):
    """Noise-free, the target's telemetry is the Python plant + C controller run."""
    res, traj = run_target(cfg, build_dir, tmp_path, "sim", 4.0)
    h = json.loads((GEN / "design.json").read_text())["hash"]
    ref = simulate(cfg, CController(build_dir / "libpdb.so", h), initial_state(cfg), 4.0)
    # the switch the target reports is the reference run's first balancing sample
    k = int(np.argmax(np.asarray(ref.mode) == 1))
    assert ref.mode[k] == 1 and k * cfg.mpc.T < 3.0
    assert res["returncode"] == 0 and res["metrics"]["switch_time_s"] == pytest.approx(k * cfg.mpc.T)
    assert np.abs(traj.x - ref.x).max() <= 1e-9 and np.abs(traj.u - ref.u).max() <= 1e-9
    t = res["timing"]
    assert t["steps"] == 400 and t["exec_us"]["max"] > 0 and t["stale_steps"] == 0


def test_sim_driver_with_disturbance_noise_and_quantization(build_dir, cfg, tmp_path):
    res, traj = run_target(cfg, build_dir, tmp_path, "sim", 6.0,
                           target_args=["--disturbance", "0.02", "--noise-angle", "2e-4",
                                        "--noise-rate", "2e-3", "--counts-per-rev", "4096", "--seed", "3"])
    assert res["metrics"]["balanced"], res["metrics"]
    # the angles are whole encoder counts
    q = 2 * np.pi / 4096
    assert np.allclose(np.round(traj.x[:-1, 0] / q) * q, traj.x[:-1, 0], atol=1e-12)


def test_udp_link_balances(build_dir, cfg, tmp_path):
    res, _ = run_target(cfg, build_dir, tmp_path, "udp", 5.0)
    assert res["returncode"] == 0 and res["metrics"]["balanced"], res
    assert res["plant"]["commands"] >= 495 and res["plant"]["bad"] == 0


def test_udp_faults_are_survived(build_dir, cfg, tmp_path):
    """Lost, duplicated, corrupted and reordered measurements, lost commands."""
    res, traj = run_target(cfg, build_dir, tmp_path, "udp", 5.0,
                           plant_args=["--drop", "0.05", "--duplicate", "0.05", "--corrupt", "0.05",
                                       "--reorder", "0.05", "--drop-commands", "0.02", "--seed", "4"])
    assert res["returncode"] == 0
    pl = res["plant"]
    assert min(pl["dropped"], pl["duplicated"], pl["corrupted"], pl["reordered"],
               pl["commands_dropped"]) > 5, pl
    out = res["target_stdout"]
    rejected_bad = int(out.split("rejected bad ")[1].split(",")[0])
    rejected_old = int(out.split("rejected old ")[1].split(",")[0])
    assert rejected_bad >= pl["corrupted"] * 0.9 and rejected_old > 0, out
    assert res["timing"]["stale_steps"] > 0
    assert np.all(np.isfinite(traj.u)) and np.abs(traj.u).max() <= cfg.mpc.u_max
    assert res["metrics"]["balanced"], res["metrics"]


def test_silent_plant_brings_the_torque_to_zero(build_dir, cfg, tmp_path):
    res, traj = run_target(cfg, build_dir, tmp_path, "udp", 3.0,
                           target_args=["--timeout-ms", "50"], plant_args=["--silent-after", "1.0"])
    assert res["returncode"] == 0
    t = traj.t[: len(traj.u)]
    io = traj.extra["io_flags"]
    late = t >= 1.0 + 0.05 + 0.03        # timeout, then the ramp at 0.5 N m per sample
    assert np.all(io[late] & IO_TIMEOUT) and np.all(traj.u[late] == 0.0)
    assert np.all(traj.status[late] == 1)          # PDB_ERR_NONFINITE: the documented ramp
    # from the last measurement on: the held one, then a ramp, no jump (the swing-up
    # law before it is a saturated sign law and jumps by design)
    quiet = t >= 1.0
    du = np.abs(np.diff(traj.u[quiet]))
    assert du.max() <= cfg.mpc.du_max + 1e-12


def test_sigint_stops_cleanly_with_zero_torque(build_dir, tmp_path):
    port = free_udp_port()
    stats = tmp_path / "plant.json"
    plant = subprocess.Popen([sys.executable, "-m", "pendubot.target.udp_plant", "--port", str(port),
                              "--stats", str(stats), "--idle-exit", "1.0"])
    time.sleep(0.5)
    log = tmp_path / "tel.csv"
    tgt = subprocess.Popen([str(build_dir / "pendubot_target"), "--driver", "udp", "--duration", "60",
                            "--plant-port", str(port), "--log", str(log)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(2.5)
    tgt.send_signal(signal.SIGINT)
    out, err = tgt.communicate(timeout=20)
    plant.wait(timeout=20)
    assert tgt.returncode == 0 and "stopped by signal" in out, err
    traj = read_telemetry(log, 0.01)
    assert 100 < len(traj.u) < 6000
    assert json.loads(stats.read_text())["last_command"] == 0.0


@pytest.mark.parametrize("args, what", [
    (["--driver", "can"], "--driver = can: must be sim or udp"),
    (["--duration", "-3"], "--duration = -3: must be > 0"),
    (["--noise-angle", "x"], "--noise-angle = x"),
    (["--x0", "1,2"], "--x0 = 1,2: must be q1,dq1,q2,dq2"),
    (["--plant-port", "70000"], "--plant-port = 70000"),
    (["--bogus", "1"], "--bogus = 1: unknown option"),
])
def test_bad_arguments_are_named(build_dir, args, what):
    p = subprocess.run([str(build_dir / "pendubot_target"), *args], capture_output=True, text=True)
    assert p.returncode == 2 and what in p.stderr


def test_no_plant_is_a_clear_error(build_dir, tmp_path):
    p = subprocess.run([str(build_dir / "pendubot_target"), "--driver", "udp", "--plant-port",
                        str(free_udp_port()), "--connect-ms", "200", "--log", str(tmp_path / "t.csv")],
                       capture_output=True, text=True)
    assert p.returncode == 1 and "no measurement from the plant" in p.stderr


def test_packets_round_trip_and_reject_damage():
    data = packets.encode_sensor(7, [1.0, -2.0, 3.5, 0.25], 1)
    assert len(data) == packets.SENSOR_LEN == 52
    assert packets.decode_sensor(data) == (7, 1, [1.0, -2.0, 3.5, 0.25])
    for i in range(len(data)):
        bad = data[:i] + bytes([data[i] ^ 0x01]) + data[i + 1:]
        assert packets.decode_sensor(bad) is None
    assert packets.decode_sensor(data[:-1]) is None
    a = packets.encode_actuator(3, 0.5)
    assert len(a) == 28 and packets.decode_actuator(a) == (3, 0, 0.5)
    assert packets.decode_actuator(packets.encode_actuator(3, float("nan"))) is None


def test_a_burst_from_the_plants_address_is_drained_in_its_step(build_dir, cfg, tmp_path):
    """Issue 13, finding 8 (freshness): 200 old measurements before each new one, from
    the plant's own address, fill the queue; each step drains them all, so the real
    measurement is fresh and balance is kept."""
    res, traj = run_target(cfg, build_dir, tmp_path, "udp", 4.0, plant_args=["--flood", "200"])
    assert res["returncode"] == 0 and res["plant"]["flooded"] > 50_000, res["plant"]
    assert res["metrics"]["balanced"], (res["metrics"], res["target_stdout"])
    assert res["timing"]["stale_steps"] <= 0.05 * res["timing"]["steps"], res["timing"]


def test_implausible_measurements_are_dropped_and_flagged(build_dir, cfg, tmp_path):
    """Issue 13, finding 8 (plausibility): a CRC-valid measurement carrying 1.7e308 (1.8e308 is inf, refused as non-finite) is
    dropped (io flag 16, counted), the real one of the same sample is taken."""
    res, traj = run_target(cfg, build_dir, tmp_path, "udp", 4.0,
                           plant_args=["--implausible", "0.1", "--seed", "5"])
    assert res["returncode"] == 0 and res["plant"]["implausible"] > 10, res["plant"]
    n = int(res["target_stdout"].split("rejected implausible ")[1].split(",")[0])
    assert n == res["plant"]["implausible"], res["target_stdout"]
    assert res["timing"]["implausible_steps"] == n
    assert np.abs(traj.x).max() <= 1e3 and res["metrics"]["balanced"], res["metrics"]
    # off with a limit of 0: then the absurd value is taken (status 0 from the controller)
    res, traj = run_target(cfg, build_dir, tmp_path / "off", "udp", 2.0,
                           target_args=["--max-angle", "0", "--max-rate", "0"],
                           plant_args=["--implausible", "0.1", "--seed", "5"])
    assert "rejected implausible 0" in res["target_stdout"]
    assert np.abs(traj.x).max() > 1e300


@pytest.mark.parametrize("opt,val", [("--max-angle", "-1"), ("--max-rate", "nan")])
def test_bad_plausibility_limits_are_named(build_dir, opt, val):
    p = subprocess.run([str(build_dir / "pendubot_target"), "--driver", "udp", opt, val],
                       capture_output=True, text=True, timeout=10)
    assert p.returncode == 2 and opt in p.stderr


def test_sensor_packet_version_2_holds_the_angles_only():
    import struct
    import zlib
    data = packets.encode_sensor_v2(9, [1.25, -3.5], 0)
    assert len(data) == packets.SENSOR_V2_LEN == 36
    # the layout, built by hand: magic, version 2, length, seq, flags, q1, q2, crc
    body = struct.pack("<IHHII2d", 0x53424450, 2, 36, 9, 0, 1.25, -3.5)
    assert data == body + struct.pack("<I", zlib.crc32(body))
    seq, flags, y = packets.decode_sensor(data)
    assert (seq, flags, y[0], y[2]) == (9, 0, 1.25, -3.5) and np.isnan(y[1]) and np.isnan(y[3])
    for i in range(len(data)):
        assert packets.decode_sensor(data[:i] + bytes([data[i] ^ 0x01]) + data[i + 1:]) is None
    # a version 1 packet cut to version 2's length is not one
    assert packets.decode_sensor(packets.encode_sensor(1, [0, 0, 0, 0])[:36]) is None


def test_sim_driver_with_angles_only_runs_the_estimator(build_dir, cfg, tmp_path):
    res, traj = run_target(cfg, build_dir, tmp_path, "sim", 6.0,
                           target_args=["--angles-only", "1", "--counts-per-rev", "8000"])
    assert res["returncode"] == 0 and res["metrics"]["balanced"], res["metrics"]
    assert res["metrics"]["switch_time_s"] < 3.0
    assert np.all(np.isfinite(traj.x[:-1]))   # the log holds the estimate, rates included


def test_udp_link_with_angles_only_version_2(build_dir, cfg, tmp_path):
    res, _ = run_target(cfg, build_dir, tmp_path, "udp", 5.0,
                        plant_args=["--angles-only", "--counts-per-rev", "8000"])
    assert res["returncode"] == 0 and res["metrics"]["balanced"], res
    assert res["plant"]["bad"] == 0 and res["plant"]["commands"] >= 495

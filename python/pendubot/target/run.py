"""`pendubot target run`: start the built real-time target (and, for the udp
driver, a Python plant process on loopback), collect its telemetry, and write the
same trajectory CSV, metrics JSON and figures as `pendubot simulate`, plus the
timing of every step."""
from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from pendubot_codegen.config import Config, ConfigError

from pendubot.sim.simulate import Trajectory, metrics

IO_STALE, IO_TIMEOUT, IO_REJECTED, IO_PLANT_FLAG, IO_IMPLAUSIBLE = 1, 2, 4, 8, 16


def read_telemetry(path: Path, T: float) -> Trajectory:
    """The target's log as a Trajectory (measured states; timing in .extra)."""
    lines = Path(path).read_text().splitlines()
    final = None
    rows = []
    for ln in lines:
        if ln.startswith("# final,"):
            final = [float(v) for v in ln.split(",")[1:]]
        elif ln and not ln.startswith(("#", "k,")):
            rows.append([float(v) for v in ln.split(",")])
    a = np.array(rows, float).reshape(-1, 14)
    K = a.shape[0]
    x = np.vstack([a[:, 2:6], [final if final is not None else a[-1, 2:6]]])
    return Trajectory(t=np.arange(K + 1) * T, x=x, u=a[:, 6], mode=a[:, 7].astype(int),
                      iterations=a[:, 9].astype(int), status=a[:, 8].astype(int), T=T,
                      extra=dict(exec_us=a[:, 10], jitter_us=a[:, 11], overrun=a[:, 12].astype(int),
                                 io_flags=a[:, 13].astype(int)))


def timing_summary(traj: Trajectory) -> dict:
    e, j, io = traj.extra["exec_us"], traj.extra["jitter_us"], traj.extra["io_flags"]
    return dict(steps=len(traj.u), overruns=int(traj.extra["overrun"].sum()),
                exec_us=dict(median=float(np.median(e)), p99=float(np.percentile(e, 99)), max=float(e.max())),
                jitter_us=dict(median=float(np.median(j)), p99=float(np.percentile(j, 99)), max=float(j.max())),
                stale_steps=int(np.count_nonzero(io & IO_STALE)),
                timeout_steps=int(np.count_nonzero(io & IO_TIMEOUT)),
                rejected_steps=int(np.count_nonzero(io & IO_REJECTED)),
                implausible_steps=int(np.count_nonzero(io & IO_IMPLAUSIBLE)))


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_target(cfg: Config, build_dir: Path, out: Path, driver: str = "sim", duration: float = 10.0,
               target_args=(), plant_args=(), timeout_s: float | None = None) -> dict:
    """Run pendubot_target from build_dir; return its summary, metrics and paths."""
    p, res = launch(cfg, build_dir, out, driver, ["--duration", repr(float(duration)), *target_args],
                    plant_args, timeout_s if timeout_s else duration * 3 + 30)
    traj = read_telemetry(res["telemetry"], cfg.mpc.T)
    res.update(metrics=metrics(traj, cfg), timing=timing_summary(traj))
    return res, traj


def launch(cfg: Config, build_dir: Path, out: Path, driver: str, target_args, plant_args,
           timeout_s: float, accept=(0, 3), exe_name: str = "pendubot_target") -> tuple:
    """Start pendubot_target (or exe_name: pendubot_target_route) from build_dir (and, for
    udp, the Python plant) with these arguments, wait, and return (the process result, a
    dict of its outputs' paths and words). Exit 2 (a bad option, named) is a ConfigError;
    an exit code not in accept, a RuntimeError."""
    exe = Path(build_dir) / exe_name
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log = out / "telemetry.csv"
    cmd = [str(exe), "--driver", driver, "--log", str(log), *map(str, target_args)]
    plant = None
    stats_path = out / "plant_stats.json"
    if driver == "udp":
        port = free_udp_port()
        pcmd = [sys.executable, "-m", "pendubot.target.udp_plant", "--port", str(port), "--stats", str(stats_path),
                "--idle-exit", "1.0", *map(str, plant_args)]
        if cfg.source and cfg.source != "<dict>":
            pcmd += ["--config", cfg.source]
        plant = subprocess.Popen(pcmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(0.5)    # let it bind (the target retries its hello for connect-ms anyway)
        cmd += ["--plant-port", str(port)]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    finally:
        plant_out = None
        if plant is not None:
            try:
                plant_out = plant.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                plant.kill()
                plant_out = plant.communicate()
    if p.returncode == 2:     # the target named a bad option
        raise ConfigError(p.stderr.strip().splitlines()[-1] if p.stderr.strip() else "bad target option")
    if plant is not None and plant_out is not None and plant.returncode == 2:
        raise ConfigError("udp plant: " + plant_out[1].strip().splitlines()[-1])
    if p.returncode not in accept or not log.is_file():
        raise RuntimeError(f"{exe_name} exited with {p.returncode}:\n{p.stderr[-2000:]}"
                           + (f"\nplant: {plant_out[1][-2000:]}" if plant_out else ""))
    res = dict(returncode=p.returncode, target_stdout=p.stdout.strip(), target_stderr=p.stderr.strip(),
               telemetry=str(log))
    if driver == "udp" and stats_path.is_file():
        res["plant"] = json.loads(stats_path.read_text())
    return p, res


def plot_timing(traj: Trajectory, path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = traj.t[: len(traj.u)]
    fig, ax = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    ax[0].semilogy(t, np.maximum(traj.extra["exec_us"], 1e-2), lw=0.7)
    ax[0].set_ylabel("execution, µs")
    ax[1].semilogy(t, np.maximum(np.abs(traj.extra["jitter_us"]), 1e-2), lw=0.7, color="C1")
    over = traj.extra["overrun"] > 0
    if over.any():
        ax[1].plot(t[over], np.maximum(np.abs(traj.extra["jitter_us"][over]), 1e-2), "rx", ms=4,
                   label="overrun")
        ax[1].legend(loc="upper right", fontsize=8)
    ax[1].set_ylabel("start jitter, µs")
    ax[1].set_xlabel("time, s")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    ax[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

"""The plant over UDP: the nonlinear model served to the real-time target
(`pendubot_target --driver udp`), as a rig's I/O box would serve the real one.

    python -m pendubot.target.udp_plant --port P [--config F] [--x0 q1,dq1,q2,dq2]
        [--drop p] [--duplicate p] [--corrupt p] [--reorder p] [--drop-commands p]
        [--silent-after S] [--cmd-timeout-ms MS] [--idle-exit S] [--seed N] [--stats FILE]
        [--target HOST:PORT] [--seq-window N] [--flood N] [--implausible p]

It answers the target's hello with the measurement of sample 0. Each new command
(seq k) is held for one period of plant time: the model steps from sample k to
k + 1 and the measurement of k + 1 goes back. Commands that skip samples (lost on
the way) are made up with the held command, and a command held for longer than
--cmd-timeout-ms is replaced by zero torque (flagged in the sensor packets): a
stale command is never applied for ever. Fault injection on the way back: drop,
duplicate, corrupt (one flipped byte) or reorder (sent after the next one) each
measurement with the given probabilities, or stop answering at plant time S;
--flood N sends N copies of the previous measurement (valid, old) before each new
one, and --implausible p sends, with probability p, a CRC-valid copy carrying
1.7e308 ahead of the real measurement (the target's plausibility check drops it).

It serves one target only: the address given by --target, else the sender of the
first valid hello; packets from any other address are counted and dropped. A
command whose sequence number jumps more than --seq-window samples ahead (default:
one second of samples) is refused, so the samples made up for lost commands are
bounded by the window; every torque is clipped to the configuration's
[mpc.u_min, mpc.u_max] (counted as "clipped").
"""
from __future__ import annotations

import argparse
import json
import math
import socket
import sys
import time

import numpy as np

from pendubot_codegen.config import ConfigError, load_config
from pendubot_codegen.model import build_model

from pendubot.target import packets
from pendubot.sim.simulate import initial_state


def serve(args) -> dict:
    cfg = load_config(args.config)
    T = cfg.mpc.T
    model = build_model(cfg.plant, substeps=cfg.simulation.substeps)
    x = np.array(initial_state(cfg) if args.x0 is None else args.x0, float)
    rng = np.random.default_rng(args.seed)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", args.port))
    sock.settimeout(0.05)
    stats = dict(commands=0, hello=0, bad=0, old=0, made_up=0, zeroed=0, sent=0, dropped=0,
                 duplicated=0, corrupted=0, reordered=0, silent=0, commands_dropped=0,
                 foreign=0, jumps=0, clipped=0, flooded=0, implausible=0)
    timeout_steps = int(args.cmd_timeout_ms * 1e-3 / T)
    window = args.seq_window if args.seq_window is not None else max(10, int(round(1.0 / T)))
    u_min, u_max = cfg.mpc.u_min, cfg.mpc.u_max
    k_next, u_held, held_for, pending, flags = 0, 0.0, 0, None, 0
    last_data = None
    # the one target served: given, or the first valid hello's sender
    peer = _resolve(args.target) if args.target else None
    last_heard = time.monotonic()

    def send(seq: int, y, f: int) -> None:
        nonlocal pending
        if args.silent_after is not None and seq * T >= args.silent_after:
            stats["silent"] += 1
            return
        nonlocal last_data
        if args.angles_only:
            q = [y[0], y[2]]
            if args.counts_per_rev:   # the encoders' counts, as a rig's board reads them
                res = 2 * math.pi / args.counts_per_rev
                q = [res * math.floor(a / res) for a in q]
            data = packets.encode_sensor_v2(seq, q, f)
        else:
            data = packets.encode_sensor(seq, y, f)
        if args.flood and last_data is not None:
            for _ in range(args.flood):
                sock.sendto(last_data, peer)
            stats["flooded"] += args.flood
        last_data = data
        if args.implausible and rng.random() < args.implausible:
            sock.sendto(packets.encode_sensor(seq, [1.7e308] * 4, f), peer)
            stats["implausible"] += 1
        r = rng.random(4)
        if r[0] < args.drop:
            stats["dropped"] += 1
            return
        if r[1] < args.corrupt:
            i = int(rng.integers(len(data)))
            data = data[:i] + bytes([data[i] ^ 0x5A]) + data[i + 1:]
            stats["corrupted"] += 1
        if r[2] < args.reorder and pending is None:
            pending = data             # goes out after the next one
            stats["reordered"] += 1
            return
        sock.sendto(data, peer)
        stats["sent"] += 1
        if r[3] < args.duplicate:
            sock.sendto(data, peer)
            stats["duplicated"] += 1
        if pending is not None:
            sock.sendto(pending, peer)
            pending = None

    def advance(u: float) -> None:
        nonlocal x
        x = model.step(x, u, T)

    while time.monotonic() - last_heard < args.idle_exit:
        try:
            data, addr = sock.recvfrom(256)
        except socket.timeout:
            continue
        last_heard = time.monotonic()
        cmd = packets.decode_actuator(data)
        if cmd is None:
            stats["bad"] += 1
            continue
        seq, _, u = cmd
        if peer is None and seq == packets.HELLO_SEQ:
            peer = addr
        if addr != peer:
            stats["foreign"] += 1       # not our target: neither applied nor answered
            continue
        if seq == packets.HELLO_SEQ:
            stats["hello"] += 1
            if k_next == 0:
                send(0, x, 0)
            continue
        if seq < k_next:
            stats["old"] += 1
            continue
        if seq - k_next > window:
            stats["jumps"] += 1         # beyond the window: refused, nothing made up
            continue
        if not u_min <= u <= u_max:
            u = min(u_max, max(u_min, u))
            stats["clipped"] += 1
        if rng.random() < args.drop_commands:
            stats["commands_dropped"] += 1
            continue
        while k_next < seq:           # commands lost on the way: the held one, then zero
            held_for += 1
            if held_for > timeout_steps:
                u_held, flags = 0.0, packets.CMD_TIMEOUT
                stats["zeroed"] += 1
            advance(u_held)
            stats["made_up"] += 1
            k_next += 1
        stats["commands"] += 1
        stats["last_command"] = u
        u_held, held_for, flags = u, 0, 0
        advance(u)
        k_next = seq + 1
        send(k_next, x, flags)
    stats["final_state"] = [float(v) for v in x]
    stats["samples"] = k_next
    return stats


def _resolve(target: str):
    host, _, port = target.rpartition(":")
    return (socket.gethostbyname(host or "127.0.0.1"), int(port))


def _target(text: str) -> str:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: must be HOST:PORT (port 1 to 65535)")
    return text


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: must be numbers separated by commas") from None


class _Parser(argparse.ArgumentParser):
    """exit_on_error False: a bad option raises ConfigError (one line) instead of exiting."""

    def __init__(self, *a, raise_errors: bool = False, **kw):
        super().__init__(*a, **kw)
        self.raise_errors = raise_errors

    def error(self, message):
        if self.raise_errors:
            raise ConfigError(f"udp plant: {message}")
        super().error(message)


# the plant's options: finite, and in ranges that keep the loop and its counters sane
X0_MAX = 1e3          # |angle| rad, |rate| rad/s
CMD_TIMEOUT_MS_MAX = 60_000.0
SEQ_WINDOW_MAX = 1_000_000


def parse_args(argv=None, raise_errors: bool = False):
    """The plant's options, checked; with raise_errors a bad one raises ConfigError (as
    `pendubot target run` checks its --plant-arg before it starts anything)."""
    p = _Parser(prog="python -m pendubot.target.udp_plant", description=__doc__.split("\n")[0],
                raise_errors=raise_errors)
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--config", default=None)
    p.add_argument("--x0", type=_floats, default=None)
    p.add_argument("--target", type=_target, default=None,
                   help="serve only this HOST:PORT (default: the first hello's sender)")
    p.add_argument("--seq-window", type=int, default=None,
                   help="refuse a command this many samples or more ahead (default: 1 s of samples)")
    for name in ("drop", "duplicate", "corrupt", "reorder", "drop-commands", "implausible"):
        p.add_argument("--" + name, type=float, default=0.0, help="probability per packet")
    p.add_argument("--flood", type=int, default=0,
                   help="old measurements sent before each new one (0 to 10000)")
    p.add_argument("--silent-after", type=float, default=None, help="stop answering at this plant time, s")
    p.add_argument("--cmd-timeout-ms", type=float, default=50.0)
    p.add_argument("--idle-exit", type=float, default=3.0, help="exit after this long without a command, s")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--angles-only", action="store_true",
                   help="send version 2 sensor packets: the two angles only (the target estimates the rates)")
    p.add_argument("--counts-per-rev", type=int, default=0,
                   help="with --angles-only: quantize the angles to this many counts (0: none)")
    p.add_argument("--stats", default=None, help="write the counters here (JSON)")
    args = p.parse_args(argv)
    if not 0 <= args.flood <= 10_000:
        p.error(f"--flood = {args.flood!r}: must be 0 to 10000")
    for name in ("drop", "duplicate", "corrupt", "reorder", "drop_commands", "implausible"):
        v = getattr(args, name)
        if not 0.0 <= v <= 1.0:
            p.error(f"--{name.replace('_', '-')} = {v!r}: must be a probability in [0, 1]")
    if args.x0 is not None and len(args.x0) != 4:
        p.error(f"--x0 = {args.x0!r}: must be q1,dq1,q2,dq2")
    if args.x0 is not None and not all(math.isfinite(v) and abs(v) <= X0_MAX for v in args.x0):
        p.error(f"--x0 = {args.x0!r}: every value must be finite, |v| <= {X0_MAX:g}")
    if not 0 <= args.counts_per_rev <= 2**31:
        p.error(f"--counts-per-rev = {args.counts_per_rev!r}: must be 0 to 2**31")
    if not 1 <= args.port <= 65535:
        p.error(f"--port = {args.port!r}: must be 1 to 65535")
    if not (math.isfinite(args.cmd_timeout_ms) and 0 < args.cmd_timeout_ms <= CMD_TIMEOUT_MS_MAX):
        p.error(f"--cmd-timeout-ms = {args.cmd_timeout_ms!r}: must be finite, > 0 and <= "
                f"{CMD_TIMEOUT_MS_MAX:g}")
    if not (math.isfinite(args.idle_exit) and 0 < args.idle_exit <= 3600):
        p.error(f"--idle-exit = {args.idle_exit!r}: must be finite, > 0 and <= 3600 s")
    if args.silent_after is not None and not (math.isfinite(args.silent_after) and args.silent_after >= 0):
        p.error(f"--silent-after = {args.silent_after!r}: must be finite and >= 0")
    if not 0 <= args.seed < 2**64:
        p.error(f"--seed = {args.seed!r}: must be 0 to 2**64 - 1")
    if args.seq_window is not None and not 1 <= args.seq_window <= SEQ_WINDOW_MAX:
        p.error(f"--seq-window = {args.seq_window!r}: must be 1 to {SEQ_WINDOW_MAX}")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    stats = serve(args)
    if args.stats:
        with open(args.stats, "w") as fh:
            json.dump(stats, fh, indent=1, sort_keys=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

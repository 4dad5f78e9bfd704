"""The generated C NMPC's SQP-RTI step (runtime_c/pdb_nmpc.c; docs/nmpc_c.md): preparation,
feedback and their total per sample along a closed loop, median and max, best of 10 repeats,
at N = 50 and N = 100, against issue 20's targets.

    python benchmarks/nmpc_c_timing.py [--config configs/paper.toml] [--samples 500]
                                       [--N 50 100] [--repeats 10] [--cflags "-O2; -O3 ..."]

The loop: the paper's plant (nominal, RK4 with 20 substeps) from mid (-pi/2, 0, pi, 0) to the
top (pi/2, 0, 0, 0) under the C RTI (N intervals of 10 ms, RK4 with 1 step, Q = diag(1, 1, 1,
0.1), R = 10, the DARE's P, |u| <= 1 N m, |du| <= 0.5 N m a sample: [nmpc]'s defaults). Its
measured states are then replayed through the C RTI in C (benchmarks/nmpc_c_bench.c: no
Python between the calls; the RTI is deterministic, so the replay is that loop again, checked
by its torques), each phase timed by clock_gettime. "best of 10": each sample's time is its
minimum over the repeats; median and max are over the samples. "one run" gives the max of
the single fastest repeat, for the VM's noise.
"""
from __future__ import annotations

import argparse
import ctypes as C
import platform
import tempfile
from pathlib import Path

import numpy as np

from pendubot_codegen.config import load_config
from pendubot_codegen.model import build_model

from pendubot.cside.nmpc_cbinding import CNmpc, build_for
from pendubot.nmpc.problem import equilibrium_reference, ocp_from_config

REPO = Path(__file__).resolve().parents[1]
MID = np.array([-np.pi / 2, 0.0, np.pi, 0.0])
TOP = np.array([np.pi / 2, 0.0, 0.0, 0.0])
TARGETS = {50: (50.0, 200.0), 100: (125.0, None)}        # issue 20: median, worst (us)
ACADOS = {50: "100 / 317 (full cond.), 168 / 411 (partial)", 100: "254 (full), 216 (partial, 10 blocks)"}
DP = C.POINTER(C.c_double)
#: the project's -O2, and -O3 for this machine with FMA contraction (IEEE semantics kept:
#: no -ffast-math, the status checks need NaN and infinity)
FLAGS = "-O2; -O3 -march=native -ffp-contract=fast -fno-trapping-math -fno-math-errno"


def measure(cfg, N: int, samples: int, repeats: int, cflags: str, workdir: Path) -> dict:
    ocp = ocp_from_config(cfg, N=N, substeps=1)
    ref = equilibrium_reference("up-up")
    lib, _ = build_for(ocp, ref, workdir / f"N{N}", opt=cflags,
                       extra_sources=(str(REPO / "benchmarks" / "nmpc_c_bench.c"),))
    plant = build_model(ocp.plant, substeps=20)
    c = CNmpc(lib)
    x = MID.copy()
    c.reset(x, 0.0, ref)
    xs, us = [], []
    for _ in range(samples):
        xs.append(x)
        s = c.step(x, ref)
        us.append(s.u)
        x = plant.step(x, s.u, ocp.dt)
    xs = np.ascontiguousarray(xs)
    err = np.abs((np.array(xs)[:, [0, 2]] - TOP[[0, 2]] + np.pi) % (2 * np.pi) - np.pi).max(axis=1)
    outside = np.nonzero(err >= 0.05)[0]
    reach = (outside[-1] + 1) * ocp.dt if len(outside) else 0.0
    n = len(xs)
    f = lib.lib.pdb_nmpc_bench_replay
    f.argtypes = [C.c_void_p, DP, C.c_int, C.c_double, C.c_void_p, DP, DP, DP, C.POINTER(C.c_int)]
    ws = C.create_string_buffer(lib.lib.pdb_nmpc_ws_size())
    r = lib.Ref()
    r.x[:] = list(ref.x)
    r.u = ref.u
    tf, tp = np.zeros((repeats, n)), np.zeros((repeats, n))
    it = np.zeros(n, np.intc)
    for rep in range(repeats):
        u = np.zeros(n)
        a, b = np.zeros(n), np.zeros(n)
        bad = f(C.cast(ws, C.c_void_p), xs.ctypes.data_as(DP), n, 0.0, C.addressof(r),
                u.ctypes.data_as(DP), a.ctypes.data_as(DP), b.ctypes.data_as(DP),
                it.ctypes.data_as(C.POINTER(C.c_int)))
        assert bad == 0 and np.array_equal(u, us), "the replay is not the loop"
        tf[rep], tp[rep] = a, b
    fb, pr, tot = tf.min(0) * 1e6, tp.min(0) * 1e6, (tf + tp).min(0) * 1e6
    one = (tf + tp)[np.argmin(np.median(tf + tp, axis=1))] * 1e6
    return {"N": N, "prep": pr, "fb": fb, "tot": tot, "one_max": one.max(), "iters": it.copy(),
            "reach": reach, "umax": float(np.abs(us).max()), "ws": lib.lib.pdb_nmpc_ws_size()}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(REPO / "configs" / "paper.toml"))
    ap.add_argument("--samples", type=int, default=500)
    ap.add_argument("--N", type=int, nargs="+", default=[50, 100])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--cflags", default=FLAGS,
                    help="compiler flag sets separated by ';' (default: %(default)s)")
    a = ap.parse_args(argv)
    cfg = load_config(a.config)
    print("C SQP-RTI step (runtime_c/pdb_nmpc.c), mid -> top on the paper's plant, "
          f"{a.samples} samples, RK4 1 step, Q = diag(1, 1, 1, 0.1), R = 10, |u| <= 1")
    print(f"machine: {platform.processor() or platform.machine()}, {platform.system()} -- a SHARED "
          "2-core VM (other jobs run beside this one): times are noisy, the max most of all")
    print("times in us; each sample the best of the repeats, then median / max over the samples")
    sets = [f.strip() for f in a.cflags.split(";") if f.strip()]
    for i, flags in enumerate(sets):
        print(f"flags {chr(65 + i)}: cc -std=c99 -Wall -Wextra -Werror -pedantic {flags}")
    hdr = (f"{'flags':<5} {'N':>4} {'prep med':>9} {'max':>7} {'fb med':>8} {'max':>7} "
           f"{'total med':>10} {'max':>7} {'1 run max':>10} {'QP it med/max':>14}  target (med / max)")
    print(hdr)
    print("-" * len(hdr))
    with tempfile.TemporaryDirectory() as tmp:
        for i, flags in enumerate(sets):
            for N in a.N:
                m = measure(cfg, N, a.samples, a.repeats, flags, Path(tmp) / flags.replace(" ", "_"))
                tmed, tmax = TARGETS.get(N, (None, None))
                target = (f"{tmed:g}" if tmed else "-") + " / " + (f"{tmax:g}" if tmax else "-")
                print(f"{chr(65 + i):<5} {N:>4} {np.median(m['prep']):>9.1f} {m['prep'].max():>7.1f} "
                      f"{np.median(m['fb']):>8.1f} {m['fb'].max():>7.1f} {np.median(m['tot']):>10.1f} "
                      f"{m['tot'].max():>7.1f} {m['one_max']:>10.1f} "
                      f"{np.median(m['iters']):>7.0f} / {m['iters'].max():<4d}  {target}")
                print(f"{'':<5} {'':>4} reached the top (0.05 rad) at {m['reach']:.2f} s, "
                      f"max |u| {m['umax']:.3f}, workspace {m['ws']} bytes; acados here: "
                      f"{ACADOS.get(N, '-')} us")


if __name__ == "__main__":
    main()

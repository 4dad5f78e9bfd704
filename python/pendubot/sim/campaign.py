"""A campaign's runs in compiled code, one chunk at a time (no Dask here).

`run_chunk` hands a chunk of runs to `pdb_campaign` (runtime_c/sim/pdb_campaign.c,
built with the generated controller) in one subprocess, and reads one result
line per run as it finishes. The subprocess is the isolation a crash or a hang
needs: a run that kills the process is recorded as `crashed` (with the signal),
one that prints nothing for `per_run_timeout` seconds as `hung`, and the rest of
the chunk goes on in a fresh process. No run is ever lost or done twice.

`chunk_task` is what a Dask worker executes: draw the chunk's rigs (a pure
function of scenario and index) and run them. The Dask edge is campaign_dask.py.
"""
from __future__ import annotations

import math
import os
import selectors
import signal
import subprocess
import tempfile
import time
from pathlib import Path

from pendubot_codegen.config import Config

from .rig import CLASSES, RunSpec, draw_run, drawn_row
from .scenario import Scenario

#: pdb_status_t names of the status counts (pdb_controller.h), in order.
STATUS_NAMES = ("ok", "nonfinite", "qp_maxiter", "qp_infeasible", "qp_nonfinite", "qp_failed",
                "arg")

#: Result columns from pdb_campaign (besides index, class and the drawn columns).
METRIC_COLUMNS = ("switch_time", "settling_time", "kick_recovery", "catches", "falls",
                  "max_err_q1", "max_err_q2", "rms_err_q1", "rms_err_q2", "p2p_err_q1",
                  "p2p_err_q2", "flips_q1", "flips_q2", "chatter", "max_abs_u",
                  "qp_iter_max") + tuple(
                      f"steps_{s}" for s in STATUS_NAMES[:6]) + ("glitches", "glitch_falls")


class CampaignToolError(RuntimeError):
    """pdb_campaign refused its input: a bug on this side, not a failed run."""


def parse_result(line: str) -> dict:
    """One pdb_campaign output line -> a row (index, class, success, metrics)."""
    kv = dict(tok.split("=", 1) for tok in line.split())
    row = {"index": int(kv["index"]), "class": CLASSES[int(kv["class"])]}
    for k in ("switch_time", "settling_time", "kick_recovery", "chatter", "max_abs_u"):
        row[k] = float(kv[k])
    for k in ("catches", "falls", "qp_iter_max", "glitches", "glitch_falls"):
        row[k] = int(kv[k])
    for k in ("max_err", "rms_err", "p2p_err"):
        a, b = (float(v) for v in kv[k].split(","))
        row[f"{k}_q1"], row[f"{k}_q2"] = a, b
    row["flips_q1"], row["flips_q2"] = (int(v) for v in kv["flips"].split(","))
    counts = [int(v) for v in kv["status_counts"].split(",")]
    for name, n in zip(STATUS_NAMES[:6], counts):
        row[f"steps_{name}"] = n
    row["success"] = row["class"] == "success"
    row["message"] = ""
    return row


def failed_row(index: int, cls: str, message: str) -> dict:
    """A run that did not report (crashed, hung): its figures are unknown (NaN)."""
    row = {"index": index, "class": cls, "success": False, "message": message}
    for k in METRIC_COLUMNS:
        counted = k.startswith(("steps_", "flips_")) or k in ("catches", "falls", "qp_iter_max",
                                                              "glitches", "glitch_falls")
        row[k] = -1 if counted else math.nan
    return row


def _describe_exit(rc: int) -> str:
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exit status {rc}"


def _child_setup() -> None:
    """In pdb_campaign before exec: Ctrl-C is its own again (the worker ignores it), and
    it dies with the worker that started it (Linux), so a hung run never outlives it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def run_chunk(exe, specs: list[RunSpec], per_run_timeout: float) -> list[dict]:
    """Run `specs` through pdb_campaign; one row per spec, in the order given."""
    rows: list[dict] = []
    pending = list(specs)
    while pending:
        with tempfile.TemporaryFile("w+b") as fin:
            fin.write("".join(s.line() + "\n" for s in pending).encode())
            fin.seek(0)
            proc = subprocess.Popen([str(exe)], stdin=fin, stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, preexec_fn=_child_setup)
            done, stopped = _read_results(proc, pending, per_run_timeout, rows)
        pending = pending[done + (1 if stopped else 0):]
    return rows


def _read_results(proc, pending, per_run_timeout, rows):
    """Collect result lines; returns (runs reported, whether the next one failed)."""
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    buf, done = b"", 0
    deadline = time.monotonic() + per_run_timeout
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                proc.kill()
                proc.wait()
                rows.append(failed_row(pending[done].index, "hung",
                                       f"no result within {per_run_timeout:g} s (killed)"))
                return done, True
            if not sel.select(left):
                continue
            data = os.read(proc.stdout.fileno(), 1 << 16)
            if not data:
                break
            buf += data
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                rows.append(parse_result(line.decode()))
                if rows[-1]["index"] != pending[done].index:
                    raise CampaignToolError(f"pdb_campaign answered run {rows[-1]['index']} "
                                            f"for run {pending[done].index}")
                done += 1
                deadline = time.monotonic() + per_run_timeout
        rc = proc.wait()
        err = proc.stderr.read().decode(errors="replace").strip()
        if rc == 2 and err.startswith("pdb_campaign:"):
            raise CampaignToolError(err.splitlines()[-1])
        if done == len(pending) and rc == 0:
            return done, False
        why = _describe_exit(rc) + (f": {err.splitlines()[-1]}" if err else "")
        rows.append(failed_row(pending[done].index, "crashed", why))
        return done, True
    finally:
        if proc.poll() is None:     # an error on this side: the run must not go on alone
            proc.kill()
            proc.wait()
        sel.close()
        proc.stdout.close()
        proc.stderr.close()


def chunk_task(exe: str, sc: Scenario, cfg: Config, indices: list[int],
               inject: dict | None = None) -> list[dict]:
    """A Dask task: draw runs `indices` of `sc` and run them (rows with drawn columns)."""
    inject = inject or {}
    specs = [draw_run(sc, cfg, i, inject.get(i, "none")) for i in indices]
    rows = run_chunk(exe, specs, sc.campaign.per_run_timeout)
    for spec, row in zip(specs, rows):
        row.update(drawn_row(spec, sc))
    return rows


def check_specs(exe, specs: list[RunSpec]) -> None:
    """pdb_campaign --check on these runs: a value the C refuses is bad input (exit 2),
    said before any run starts, not a campaign of crashed runs."""
    p = subprocess.run([str(exe), "--check"], input="".join(s.line() + "\n" for s in specs),
                       capture_output=True, text=True, timeout=60)
    if p.returncode != 0:
        err = p.stderr.strip().splitlines()
        raise CampaignToolError(err[-1] if err else f"pdb_campaign --check: exit {p.returncode}")


def campaign_exe(lib_path) -> Path:
    """pdb_campaign beside the libpdb.so that `pendubot build` made."""
    return Path(lib_path).with_name("pdb_campaign")

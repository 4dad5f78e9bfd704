"""The campaign on Dask: chunks of run indices mapped onto workers, with progress.

The simulation knows nothing of Dask: a task is campaign.chunk_task (draw the
chunk's rigs, run them in pdb_campaign), so a test, one run and a cluster job
execute the same code. By default a local cluster of W worker processes (one
thread each: a run is single-threaded C); with `scheduler`, an existing cluster,
whose workers must have this package installed and see the same pdb_campaign
path (a shared file system, as on one machine).

Rows come back in any order and are sorted by run index, so the result does not
depend on W, the scheduler or the timing. A chunk whose task itself fails (its
worker died, the executable is missing there) has every run recorded as
`crashed` with the reason; Ctrl-C cancels what is left and keeps what finished.
"""
from __future__ import annotations

import logging
import os
import signal
import sys
import time
from dataclasses import dataclass, field

from pendubot_codegen.config import Config, ConfigError

from .campaign import chunk_task, failed_row
from .rig import draw_run, drawn_row
from .scenario import Scenario


@dataclass
class CampaignRun:
    rows: list            # one dict per finished run, sorted by index
    requested: int        # runs asked for
    interrupted: bool
    wall_s: float
    workers: int
    where: str            # "local cluster" or the scheduler's address
    failed_tasks: list = field(default_factory=list)


def default_chunk(runs: int, workers: int) -> int:
    """About 8 chunks per worker (an even finish), at most 50 runs each (a lost
    chunk loses little time, the progress bar moves)."""
    return max(1, min(50, runs // (8 * max(1, workers)) or 1))


def chunks(runs: int, size: int) -> list[list[int]]:
    return [list(range(a, min(runs, a + size))) for a in range(0, runs, size)]


def run_campaign(sc: Scenario, cfg: Config, exe, runs: int | None = None,
                 workers: int | None = None, scheduler: str | None = None,
                 chunk: int | None = None, inject: dict | None = None,
                 progress: bool = True) -> CampaignRun:
    import warnings

    from dask.distributed import Client, LocalCluster, as_completed
    # a dashboard of another program on Dask's default port is no concern of a campaign
    warnings.filterwarnings("ignore", message="Port .* is already in use")

    runs = runs or sc.campaign.runs
    t0 = time.monotonic()
    cluster = None
    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, ValueError, TimeoutError) as exc:
            raise ConfigError(f"--scheduler = {scheduler!r}: no Dask scheduler answers there "
                              f"({type(exc).__name__}: {exc})") from None
        try:
            client.wait_for_workers(1, timeout=60)
        except (TimeoutError, OSError):
            client.close()
            raise ConfigError(f"--scheduler = {scheduler!r}: the scheduler has no worker "
                              "(none joined within 60 s)") from None
        n_workers = max(1, len(client.scheduler_info().get("workers", {})))
        where = scheduler
    else:
        n_workers = workers or os.cpu_count() or 1
        # Ctrl-C is the client's to handle: worker processes inherit an ignored SIGINT
        # (kept across exec), so they stay quiet until the client closes the cluster
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            # CRITICAL: a worker's heartbeat in flight when the cluster closes logs an ERROR
            # with a traceback after a good campaign (2 of 30 campaigns here); a task that
            # fails reaches the client as its future's exception and is recorded either way
            cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.CRITICAL)
        finally:
            signal.signal(signal.SIGINT, previous)
        client = Client(cluster)
        where = "local cluster"
    size = chunk or default_chunk(runs, n_workers)
    parts = chunks(runs, size)
    inject = inject or {}
    rows, failed, interrupted = [], [], False
    bar = _progress(runs, progress)
    futures = {}
    try:
        for idx in parts:
            fut = client.submit(chunk_task, str(exe), sc, cfg, idx,
                                {i: inject[i] for i in idx if i in inject}, pure=False)
            futures[fut] = idx
        ok = 0
        for fut in as_completed(list(futures)):
            idx = futures[fut]
            try:
                got = fut.result()
            except Exception as exc:   # the task itself failed: every run of it is recorded
                why = f"task failed: {type(exc).__name__}: {exc}"
                failed.append({"runs": [idx[0], idx[-1]], "reason": why})
                got = []
                for i in idx:
                    r = failed_row(i, "crashed", why)
                    r.update(drawn_row(draw_run(sc, cfg, i), sc))
                    got.append(r)
            rows.extend(got)
            ok += sum(r["success"] for r in got)
            bar.update(len(got), ok)
    except KeyboardInterrupt:
        interrupted = True
        for fut in futures:
            fut.cancel()
    finally:
        bar.close()
        client.close()
        if cluster is not None:
            cluster.close()
    rows.sort(key=lambda r: r["index"])
    return CampaignRun(rows, runs, interrupted, time.monotonic() - t0, n_workers, where, failed)


class _progress:
    """tqdm's bar with the successes so far; quiet when asked."""

    def __init__(self, total: int, enabled: bool):
        self.bar = None
        if enabled:
            from tqdm import tqdm
            self.bar = tqdm(total=total, unit="run", file=sys.stderr, dynamic_ncols=True,
                            mininterval=0.5, desc="campaign")

    def update(self, n: int, ok: int) -> None:
        if self.bar is not None:
            self.bar.update(n)
            done = self.bar.n
            self.bar.set_postfix_str(f"success {ok}/{done} ({100 * ok / max(done, 1):.1f} %)",
                                     refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()

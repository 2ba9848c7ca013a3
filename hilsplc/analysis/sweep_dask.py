"""Sweep points on a Dask distributed cluster: :func:`run_on_cluster`, the contract of :func:`.batch.run_all`.

``run_on_cluster(work, jobs, address)`` connects a ``distributed.Client`` to the scheduler at
``address`` (``tcp://host:8786``), submits ``work(job)`` for every job (``client.map``, not
cached: each job runs once), and returns the rows in job order, as :func:`.batch.run_all`
does: a job that raises gives ``{"ended": "error", "reason": "<Type>: <message>"}``,
``on_done(index, row)`` is called in this process as each job ends (completion order), and
once ``should_stop()`` is true the jobs not started are cancelled (``{"ended": "not run"}``)
while the running ones finish. The work runs in the cluster's worker processes, which import
``work`` by name: every worker needs hilsplc and the plugins of the station installed, and
the station file, the ``against`` run and the sweep directory at the same paths (a shared file
system; the run directories are written there by the workers). ``docs/sweeps.md`` shows a
multi-machine set-up. Without the ``distributed`` package this is a UsageError naming
``pip install 'hilsplc[dask]'``; a scheduler that cannot be reached is one too.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from hilsplc.analysis.batch import Row, failed_row
from hilsplc.errors import UsageError

J = TypeVar("J")

CONNECT_TIMEOUT = 10.0
"""Seconds to wait for the scheduler before giving up."""
POLL = 0.05
"""Seconds between two looks at the jobs' futures (and at ``should_stop``)."""


def run_on_cluster(work: Callable[[J], Row], jobs: Sequence[J], address: str, *,
                   should_stop: Callable[[], bool] | None = None,
                   on_done: Callable[[int, Row], None] | None = None) -> list[Row]:
    """``[work(job) for job in jobs]`` on the Dask cluster at ``address``; see the module docstring."""
    try:
        from distributed import Client
    except ImportError:
        raise UsageError("running on a Dask cluster needs dask's distributed package: "
                         "pip install 'hilsplc[dask]'", option="--scheduler") from None
    rows: list[Row] = [{"ended": "not run"} for _ in jobs]
    if not jobs:
        return rows
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise UsageError(f"cannot reach the Dask scheduler at {address}: {type(exc).__name__}: {exc}",
                         option="--scheduler") from None
    try:
        futures = client.map(work, list(jobs), pure=False)
        index: dict[Any, int] = {f.key: i for i, f in enumerate(futures)}
        pending = set(futures)
        while pending:
            if should_stop is not None and should_stop():
                busy = _assigned(client)
                client.cancel([f for f in pending if f.key not in busy])
                should_stop = None  # cancel once; wait for the runs already going
            done = [f for f in pending if f.done()]  # finished, failed or cancelled
            if not done:
                time.sleep(POLL)
                continue
            pending.difference_update(done)
            for future in sorted(done, key=lambda f: index[f.key]):
                i = index[future.key]
                if future.cancelled():
                    continue
                try:
                    rows[i] = future.result()
                except Exception as exc:  # a run that broke: say so in its row, keep the others
                    rows[i] = failed_row(jobs[i], exc)
                if on_done is not None:
                    on_done(i, rows[i])
    finally:  # also on Ctrl-C: the caller writes what finished
        client.close()
    return rows


def _assigned(client: Any) -> set[Any]:
    """The keys a worker holds to run now (those must finish, not be cut off)."""
    try:
        processing = client.processing()
    except Exception:  # the scheduler is gone: nothing to keep
        return set()
    return {key for keys in processing.values() for key in keys}

"""Many simulated runs at once: worker processes, cancellation on a stop, progress on a terminal.

Contract:

* :func:`run_station` runs one station (with ``--set``-style overrides) on the virtual clock
  into a run directory, in the calling process, and returns a row: ``run`` (the directory),
  ``ended``, ``reason``, ``scans``. Station errors raise :class:`~hilsplc.errors.HilsError`.
* :func:`run_all` calls ``work(job)`` for every job in worker processes (at most ``workers``,
  default the number of CPUs; never more than the jobs) and returns the results in job order.
  A job that raises gives the row ``{"ended": "error", "reason": "<Type>: <message>"}`` (plus
  ``"run"`` if the job has an ``out`` attribute or key) and the others go on. ``should_stop``
  is polled about every 0.2 s: once true, the jobs not started are cancelled (their rows say
  ``{"ended": "not run"}``) and the running ones finish. ``on_done(index, row)`` is called in
  the calling process as each job ends, in completion order (a :class:`Progress` prints).
  With ``workers=1`` the jobs run in the calling process, in order (no pool: for tests and
  small batches).
* :class:`Progress` prints ``[k/n] label: ended (elapsed, ETA)``: one line rewritten in place on
  a terminal, a line per finished job otherwise (so a log keeps every one).
"""
from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, TextIO, TypeVar

from ..errors import UsageError

J = TypeVar("J")
Row = dict[str, Any]


def run_station(station_path: str, overrides: Sequence[str], duration: float | None, out: str | Path) -> Row:
    """Run one station on the virtual clock into ``out`` (a new run directory); its end as a row.

    ``duration`` None: the station's ``scan.duration`` (a station without one is a UsageError)."""
    from ..assembly import build
    from ..clock import VirtualClock
    from ..executive import Executive
    from ..plugins import load_registry
    from ..record import Recorder
    from ..station import load_station

    st = load_station(station_path, load_registry(), list(overrides))
    assembly = build(st, VirtualClock())
    rec = Recorder(Path(out), assembly.image, station_text=st.text, fsync_interval=0)
    if duration is None:
        duration = st.scan.duration
    if duration is None:
        raise UsageError(f"{station_path}: a batch run needs a duration (scan.duration or --duration)",
                         option="--duration")
    result = Executive(assembly, recorder=rec, duration=duration).run()
    return {"run": str(out), "ended": result.ended, "reason": result.reason, "scans": result.scans}


def _failed(job: object, exc: BaseException) -> Row:
    row: Row = {"ended": "error", "reason": f"{type(exc).__name__}: {exc}"}
    out = job.get("out") if isinstance(job, dict) else getattr(job, "out", None)
    if out is not None:
        row["run"] = str(out)
    return row


def run_all(work: Callable[[J], Row], jobs: Sequence[J], *, workers: int | None = None,
            should_stop: Callable[[], bool] | None = None,
            on_done: Callable[[int, Row], None] | None = None) -> list[Row]:
    """``[work(job) for job in jobs]`` in worker processes; see the module docstring."""
    rows: list[Row] = [{"ended": "not run"} for _ in jobs]
    n = min(workers or os.cpu_count() or 1, len(jobs))
    if n <= 1:
        for i, job in enumerate(jobs):
            if should_stop is not None and should_stop():
                break
            try:
                rows[i] = work(job)
            except Exception as exc:  # a run that broke: say so in its row, keep the others
                rows[i] = _failed(job, exc)
            if on_done is not None:
                on_done(i, rows[i])
        return rows
    pool = ProcessPoolExecutor(max_workers=n)
    try:
        futures: dict[Future[Row], int] = {pool.submit(work, job): i for i, job in enumerate(jobs)}
        pending = set(futures)
        while pending:
            if should_stop is not None and should_stop():
                for future in pending:
                    future.cancel()
                pending = {f for f in pending if not f.cancelled()}
                should_stop = None  # cancel once; wait for the runs already going
            done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            for future in done:
                i = futures[future]
                try:
                    rows[i] = future.result()
                except Exception as exc:
                    rows[i] = _failed(jobs[i], exc)
                if on_done is not None:
                    on_done(i, rows[i])
    finally:  # also on Ctrl-C: the caller writes what finished
        pool.shutdown(wait=False, cancel_futures=True)
    return rows


class Progress:
    """``on_done`` for :func:`run_all`: ``[k/n] label: ended (elapsed, ETA)`` on ``stream``."""

    def __init__(self, total: int, labels: Sequence[str] | None = None, stream: TextIO | None = None):
        self.total, self.labels, self.done = total, labels, 0
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty()
        self.start = time.monotonic()

    def __call__(self, index: int, row: Row) -> None:
        self.done += 1
        elapsed = time.monotonic() - self.start
        eta = elapsed / self.done * (self.total - self.done)
        label = self.labels[index] if self.labels else str(index)
        text = f"[{self.done}/{self.total}] {label}: {row.get('ended', '?')} ({elapsed:.1f} s, ETA {eta:.1f} s)"
        if self.tty:
            end = "\n" if self.done == self.total else ""
            self.stream.write(f"\r\x1b[K{text}{end}")
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

"""Many simulated runs at once: worker processes, cancellation on a stop, progress on a terminal.

Contract:

* :func:`run_station` runs one station (with ``--set``-style overrides) on the virtual clock
  into a run directory, in the calling process, and returns a row: ``run`` (the directory),
  ``ended``, ``reason``, ``scans``. Station errors raise :class:`~hilsplc.errors.HilsError`.
  :func:`run_recorded` does the same and also returns the run's rows as a
  :class:`~hilsplc.analysis.compare.Run`, kept in memory as they were written (the same floats
  as ``scan.csv`` holds: it writes them exactly), so a summary need not read the record back.
  The plugin registry is loaded once per process (:func:`registry`), and a worker process
  loads it, and the modules a run needs, when it starts (before the first job).
* :func:`run_all` calls ``work(job)`` for every job in worker processes (at most ``workers``,
  default the number of CPUs; never more than the jobs) and returns the results in job order.
  A job that raises gives the row ``{"ended": "error", "reason": "<Type>: <message>"}`` (plus
  ``"run"`` if the job has an ``out`` attribute or key) and the others go on. ``should_stop``
  is polled about every 0.2 s: once true, the jobs not started are cancelled (their rows say
  ``{"ended": "not run"}``) and the running ones finish. ``on_done(index, row)`` is called in
  the calling process as each job ends, in completion order (a :class:`Progress` prints).
  With ``workers=1`` the jobs run in the calling process, in order (no pool: for tests and
  small batches). A worker never outlives the calling process: its initializer
  (:func:`worker_init`) asks the kernel to SIGKILL it when its parent dies (``PR_SET_PDEATHSIG``
  through ``prctl``), then checks that the parent is still the one that started it (a parent killed
  before the call would leave it orphaned), and a watchdog thread polls ``os.getppid()`` every
  :data:`ORPHAN_POLL` s where ``prctl`` is missing: a SIGKILLed sweep leaves no worker writing into
  run directories that ``--resume`` then renames.
* :class:`Progress` prints ``[k/n] label: ended (elapsed, ETA)``: one line rewritten in place on
  a terminal, a line per finished job otherwise (so a log keeps every one).
"""
from __future__ import annotations

import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO, TypeVar

from hilsplc.errors import UsageError
from hilsplc.record.recorder import Recorder
from hilsplc.record.ring import picker
from hilsplc.scan.tasks import record_every, record_layout

if TYPE_CHECKING:
    from hilsplc.analysis.runs import Run
    from hilsplc.station.registry import Registry

J = TypeVar("J")
Row = dict[str, Any]


_REGISTRIES: dict[tuple[str, str], Registry] = {}


def registry() -> Registry:
    """The plugin registry of this process, loaded once (per value of ``HILSPLC_PLUGINS``/``_DISABLE_PLUGINS``)."""
    from hilsplc.station.registry import load_registry

    key = (os.environ.get("HILSPLC_PLUGINS", ""), os.environ.get("HILSPLC_DISABLE_PLUGINS", ""))
    reg = _REGISTRIES.get(key)
    if reg is None:
        reg = _REGISTRIES[key] = load_registry()
    return reg


def warm_up() -> None:
    """Load the registry and the modules a run and its summary need (a worker's initializer)."""
    registry()
    from hilsplc.analysis import compare, metrics  # noqa: F401  (imported now, not in the first job)


PR_SET_PDEATHSIG = 1
ORPHAN_POLL = 0.5
"""Seconds between two checks of a worker's watchdog that its parent is still alive (without prctl)."""


def _set_pdeathsig(sig: int) -> bool:
    """``prctl(PR_SET_PDEATHSIG, sig)``: the kernel sends ``sig`` to this process when its parent dies."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes
    try:
        return int(ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, sig, 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(ORPHAN_POLL)
    os._exit(128 + signal.SIGKILL)


def worker_init(parent: int) -> None:
    """A worker's initializer: die with the parent ``parent`` (module docstring), then :func:`warm_up`."""
    if not _set_pdeathsig(signal.SIGKILL):
        threading.Thread(target=_watch_parent, args=(parent,), name="hilsplc-orphan-watch", daemon=True).start()
    if os.getppid() != parent:  # the parent died before the kernel was told: nobody would kill this worker
        os._exit(128 + signal.SIGKILL)
    warm_up()


class _KeepingRecorder(Recorder):
    """A :class:`~hilsplc.record.recorder.Recorder` that also keeps every row of ``scan.csv`` it writes, as a tuple
    of floats (of a multi-task run: the default task's; the other tasks' tables are written, not kept)."""

    def __init__(self, *args: Any, **kw: Any):
        super().__init__(*args, **kw)
        self.kept: list[tuple[float, ...]] = []

    def bind_row(self, task: str | None = None) -> Callable[[float], None]:
        if task is not None:
            return super().bind_row(task)
        write, keep, values = super().bind_row(), self.kept.append, self.image.values
        pick = picker(self.columns) if self.columns is not None else None

        def row(t: float) -> None:
            write(t)
            keep((t, *(values if pick is None else pick(values))))

        return row


def run_recorded(station_path: str, overrides: Sequence[str], duration: float | None,
                 out: str | Path) -> tuple[Row, Run]:
    """:func:`run_station`, and the run's rows as a :class:`~hilsplc.analysis.compare.Run` (the module docstring)."""
    import numpy as np

    from hilsplc.analysis.runs import Run, read_summary
    from hilsplc.errors import CompareError
    from hilsplc.session import Session

    session = Session(station_path, overrides=overrides, clock="virtual", registry=registry())
    st, assembly = session.station, session.assembly
    if duration is None:
        duration = st.scan.duration
    if duration is None:
        raise UsageError(f"{station_path}: a batch run needs a duration (scan.duration or --duration)",
                         option="--duration")
    columns, tables = record_layout(assembly)
    every, task_every = record_every(st)
    rec = _KeepingRecorder(Path(out), assembly.image, station_text=st.text, fsync_interval=0, durable=False,
                           columns=columns, tables=tables, every=every, task_every=task_every)
    result = session.executive(duration=duration, recorder=rec).run()
    names = ("t",) + tuple(assembly.image.names[c] for c in (columns or range(len(assembly.image.names))))
    data = np.array(rec.kept, dtype=float).reshape(len(rec.kept), len(names))
    try:  # how it ended and its resolved station: what the divergence verdict reads (hilsplc.analysis.divergence)
        summary = read_summary(Path(out) / "summary.json")
    except CompareError:
        summary = {}
    run = Run(Path(out), data[:, 0], {n: data[:, i] for i, n in enumerate(names)}, st.main_period, st.name,
              summary)
    return {"run": str(out), "ended": result.ended, "reason": result.reason, "scans": result.scans}, run


def run_station(station_path: str, overrides: Sequence[str], duration: float | None, out: str | Path) -> Row:
    """Run one station on the virtual clock into ``out`` (a new run directory); its end as a row.

    ``duration`` None: the station's ``scan.duration`` (a station without one is a UsageError)."""
    return run_recorded(station_path, overrides, duration, out)[0]


def failed_row(job: object, exc: BaseException) -> Row:
    """The row of a job that raised ``exc`` (see the module docstring)."""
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
                rows[i] = failed_row(job, exc)
            if on_done is not None:
                on_done(i, rows[i])
        return rows
    warm_up()  # in this process first: forked workers start with it loaded
    pool = ProcessPoolExecutor(max_workers=n, initializer=worker_init, initargs=(os.getpid(),))
    try:
        futures: dict[Future[Row], int] = {pool.submit(work, job): i for i, job in enumerate(jobs)}
        ended: queue.SimpleQueue[Future[Row]] = queue.SimpleQueue()
        for future in futures:  # each future reports itself once done (O(1) a job, however many wait)
            future.add_done_callback(ended.put)
        left = len(futures)
        while left:
            if should_stop is not None and should_stop():
                for future in futures:
                    future.cancel()  # only those not started: a running one finishes
                should_stop = None  # cancel once; wait for the runs already going
            try:
                future = ended.get(timeout=0.2)
            except queue.Empty:
                continue
            left -= 1
            if future.cancelled():
                continue
            i = futures[future]
            try:
                rows[i] = future.result()
            except Exception as exc:
                rows[i] = failed_row(jobs[i], exc)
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

"""Cyclic tasks at their own periods, PLC-style: one thread, one clock, one base tick.

A station with ``tasks:`` (:mod:`hilsplc.station.tasks`) is split into one :class:`TaskRun` per
task: its own :class:`~hilsplc.scan.plan.ScanPlan` (its devices' reads, its blocks, its writes
and end-of-scan actions, in station order), its own timing statistics, overrun policy and stale
limits (in its own scans), and its own table in the record.

**Scheduling** (:func:`run_tasks`). Every task's period is a whole number of base ticks
(``scan.period``). Task ``k``'s slot ``n`` is due at tick ``n * ticks_k``, scan time
``t = n * period_k``. The loop wakes at the deadline of the next tick at which a task is due
(``t0 + tick * scan.period``), then runs every task due by then, faster tasks first (then in
declaration order), each one whole scan (read -> blocks -> check -> write -> end of scan ->
record) before the next starts: no task preempts another.

* A task's lateness is the start of its scan minus its deadline (so it includes the faster
  tasks that ran before it in the tick); its execution is its own scan.
* A task whose scan ends after its next deadline overran: it runs next at the first of its own
  slots still ahead, the slots in between skipped and counted (:class:`~hilsplc.scan.overrun.
  OverrunMonitor`, with the task's policy). A task is never dropped because another one ran
  long: it runs, late, at the first tick the loop reaches, and only its own policy decides.
* The run ends after the last tick before the duration (``ceil(duration / scan.period)``
  ticks): each task has scanned every one of its slots that starts before it.

**Signals across tasks.** Every signal has one writer, so one task. A task reading a signal
written by another reads it as it stands at the start of its own scan: since the tasks run to
completion one after the other in one thread, nothing writes the image while a task scans but
the task itself, so the values it reads are one consistent snapshot, the same for each of its
components. :func:`crossings` lists, before the first scan, each signal that crosses tasks with
its writer's task and its readers' (``hilsplc check`` prints it; ``summary.json`` keeps it).
Values crossing from a fast task to a slow one are the fast task's latest (one raw sample of
the fast signal): the blocks of :mod:`hilsplc.blocks.rates` average or filter them in the fast
task first, and hold or ramp commands going the other way.

**Determinism.** On the virtual clock the order of every call depends only on the station, so
a multi-task run is byte-identical for the same seed.
"""
from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hilsplc.contract.component import Status
from hilsplc.errors import FaultError
from hilsplc.scan.loop import one_scan, sample_mask
from hilsplc.scan.overrun import OverrunMonitor
from hilsplc.scan.plan import ScanPlan
from hilsplc.scan.result import primed_read
from hilsplc.scan.timing import CHUNK, RunTiming
from hilsplc.station.assembly import Assembly
from hilsplc.station.image import STATUS_PREFIX
from hilsplc.station.tasks import TaskSpec, default_task


def component_tasks(assembly: Assembly) -> dict[str, str]:
    """``devices.NAME``/``blocks.NAME`` -> the name of the task it runs in."""
    return {f"{s.kind}s.{s.name}": s.task.name for s in assembly.station.devices + assembly.station.blocks
            if s.task is not None}


@dataclass(frozen=True)
class Crossing:
    """A signal written in one task and read in others."""

    signal: str
    writer: str
    writer_task: str
    readers: dict[str, str]
    """Reader (``blocks.NAME``) -> its task, for the readers in another task than the writer's."""

    def plain(self) -> dict[str, Any]:
        return {"signal": self.signal, "writer": self.writer, "task": self.writer_task, "readers": dict(self.readers)}


def crossings(assembly: Assembly) -> list[Crossing]:
    """Every signal whose readers include a component of another task than its writer's."""
    of = component_tasks(assembly)
    out = []
    for sig in assembly.image.signals:
        wt = of.get(sig.writer)
        if wt is None:
            continue
        other = {r: of[r] for r in sig.readers if r in of and of[r] != wt}
        if other:
            out.append(Crossing(sig.name, sig.writer, wt, other))
    return out


def table_columns(assembly: Assembly) -> dict[str, list[int]]:
    """Per task: the image slots of its record table (its components' signals, then those they read
    from other tasks; see :mod:`hilsplc.record.task_tables`)."""
    of = component_tasks(assembly)
    out: dict[str, list[int]] = {t.name: [] for t in assembly.station.tasks}
    for n, sig in enumerate(assembly.image.signals):
        writer = sig.writer  # a status column (writer "scan") goes with its device
        if writer == "scan" and sig.name.startswith(STATUS_PREFIX):
            writer = f"devices.{sig.name[len(STATUS_PREFIX):]}"
        if writer in of:
            out[of[writer]].append(n)
    for n, sig in enumerate(assembly.image.signals):
        for task in sorted({of[r] for r in sig.readers if r in of} - {of.get(sig.writer)}, key=list(out).index):
            out[task].append(n)
    return out


def record_every(station: Any) -> tuple[int, dict[str, int]]:
    """``(scan.csv's every, the other tasks' every)``: ``record.every``, or a task's ``record_every``."""
    if not station.tasks:
        return station.record.every, {}
    main = default_task(station.tasks).name
    every = {t.name: t.record_every or station.record.every for t in station.tasks}
    return every.pop(main), every


def record_layout(assembly: Assembly) -> tuple[list[int] | None, dict[str, list[int]]]:
    """``(scan.csv's columns, the other tasks' tables)`` for :class:`~hilsplc.record.recorder.Recorder`:
    ``(None, {})`` without tasks (``scan.csv`` holds the whole image, as always)."""
    st = assembly.station
    if not st.tasks:
        return None, {}
    cols = table_columns(assembly)
    main = default_task(st.tasks).name
    return cols.pop(main), cols


class TaskRun:
    """One task of a run: its plan, timing, overrun monitor and schedule (see the module docstring)."""

    def __init__(self, spec: TaskSpec, assembly: Assembly, detailed: bool, main: bool):
        of = component_tasks(assembly)
        self.spec, self.name, self.main = spec, spec.name, main
        self.period, self.ticks = spec.period, spec.ticks
        rate = round(1 / spec.period)
        self.rate = rate if abs(rate * spec.period - 1) < 1e-12 else 0
        devices = [d for d in assembly.devices if of.get(f"devices.{d.name}") == spec.name]
        blocks = [b for b in assembly.blocks if of.get(f"blocks.{b.name}") == spec.name]
        self.view = Assembly(assembly.station, devices, blocks, assembly.image, assembly.clock)
        self.timing = RunTiming([d.name for d in devices], [d.name for d in devices if d.has_read],
                                [b.name for b in blocks], [d.name for d in devices if d.has_write],
                                detailed=detailed, ends=[d.name for d in devices if d.has_end_of_scan])
        self.plan: ScanPlan | None = None
        self.monitor: OverrunMonitor | None = None
        self.slot = self.scans = self.i = self.j = self.jb = 0
        self.next_tick = 0
        self.t_last = 0.0
        self.reads: list[Callable[[float], Status]] = []
        self.columns: list[str] = []
        """The signals of its record table, in order (after ``t``)."""
        self.record_every = spec.record_every or assembly.station.record.every
        """Its table records every N-th scan (``record_every``, or ``record.every``)."""
        self.mask = sample_mask(detailed)
        """``scans & mask`` is 0 for a scan that stamps each component (:mod:`hilsplc.scan.timing`)."""

    def bind(self, row: Callable[[float], None] | None) -> ScanPlan:
        self.plan = ScanPlan(self.view, row)
        self.reads = self.plan.in_fns
        return self.plan

    def t_of(self, slot: int) -> float:
        return slot / self.rate if self.rate else round(slot * self.period, 9)

    def scan(self, t: float, late: float, wake: float) -> None:
        """One whole scan of this task at scan time ``t`` (:func:`hilsplc.scan.loop.one_scan`, the executive's
        own scan), its components stamped on a sample of its scans."""
        plan = self.plan
        assert plan is not None
        st_, i = plan.stamps, self.i
        st_.late[i] = late
        st_.wake[i] = wake
        st_.sampled[i] = sampled = not self.scans & self.mask
        self.jb = self.j
        self.j = one_scan(plan, self.reads, t, self.scans, self.j, sampled, task=self.name)
        self.reads = plan.in_fns
        self.i = i + 1
        self.scans += 1
        self.t_last = t

    def fold(self) -> None:
        """Fold the complete scans of the timing buffer into the statistics."""
        assert self.plan is not None
        self.timing.fold(self.plan.stamps, self.i)
        self.i = self.j = 0

    def facts(self, table: str) -> dict[str, Any]:
        """This task's part of ``summary.json``'s ``tasks``."""
        tm = self.timing
        return {"period": self.period, "ticks": self.ticks, "scans": self.scans, "table": table,
                "columns": list(self.columns), "record_every": self.record_every,
                "devices": [d.name for d in self.view.devices], "blocks": [b.name for b in self.view.blocks],
                "overruns": tm.overruns, "skipped_scans": tm.skipped,
                "duration": round(self.t_last + self.period, 9) if self.scans else 0.0, "timing": tm.summary()}

    def brief(self) -> dict[str, Any]:
        """This task's part of a status snapshot."""
        late, exe = self.timing.lateness, self.timing.execution
        return {"period": self.period, "scans": self.scans, "t": self.t_last, "overruns": self.timing.overruns,
                "skipped": self.timing.skipped,
                "lateness_p99_us": round(late.percentile(0.99) / 1e3, 3) if late.count else None,
                "execution_p99_us": round(exe.percentile(0.99) / 1e3, 3) if exe.count else None}


class TaskSet:
    """Every task of a run, faster first; also what :func:`~hilsplc.scan.summary.count_devices` asks of a plan."""

    def __init__(self, assembly: Assembly, detailed: bool):
        st = assembly.station
        main = default_task(st.tasks)
        order = sorted(st.tasks, key=lambda t: (t.period, t.order))
        self.runs = [TaskRun(t, assembly, detailed, t.name == main.name) for t in order]
        self.main = next(r for r in self.runs if r.main)
        self.base = st.scan.period
        self.crossings = crossings(assembly)
        names = assembly.image.names
        for r, (task, cols) in zip(self.runs, sorted(table_columns(assembly).items(),
                                                     key=lambda kv: [x.name for x in self.runs].index(kv[0]))):
            assert r.name == task
            r.columns = [names[c] for c in cols]
        self._task_of_device = {d.name: r for r in self.runs for d in r.view.devices}

    def bind(self, recorder: Any) -> list[ScanPlan]:
        """Each task's plan, with its table's row writer when ``recorder`` records."""
        return [r.bind(None if recorder is None else recorder.bind_row(None if r.main else r.name)) for r in self.runs]

    def stale_total(self, device: str) -> int:
        r = self._task_of_device.get(device)
        return r.plan.stale_total(device) if r is not None and r.plan is not None else 0

    def stale_at(self, device: str, scan: int) -> bool:
        """Whether ``device`` was STALE in the last scan of its task (``scan`` is ignored: each task counts its own)."""
        r = self._task_of_device.get(device)
        return r is not None and r.plan is not None and r.plan.stale_at(device, r.scans - 1)

    def scans_of(self, device: str) -> int:
        r = self._task_of_device.get(device)
        return r.scans if r is not None else 0

    @property
    def priming(self) -> dict[str, Any] | None:
        """``summary.json``'s ``priming``: the most periods any task waited, and every input's reads."""
        done = [r.plan.priming for r in self.runs if r.plan is not None and r.plan.priming is not None]
        if not done:
            return None
        return {"waits": max(p["waits"] for p in done), "reads": {k: v for p in done for k, v in p["reads"].items()}}

    def flush_logs(self) -> None:
        for r in self.runs:
            if r.monitor is not None:
                r.monitor.log.flush()

    def fold(self) -> None:
        for r in self.runs:
            if r.plan is not None:
                r.fold()

    def summary(self) -> dict[str, Any]:
        """``summary.json``'s ``tasks`` (per task) and ``crossings``."""
        return {"base_tick": self.base,
                "tasks": {r.name: r.facts("scan.csv" if r.main else f"scan.{r.name}.csv") for r in self.runs},
                "crossings": [c.plain() for c in self.crossings]}

    def brief(self) -> dict[str, Any]:
        return {r.name: r.brief() for r in self.runs}


def run_tasks(ex: Any, tasks: TaskSet) -> tuple[str, str]:
    """The multi-task scan loop (the module docstring) of the :class:`~hilsplc.scan.executive.Executive` ``ex``
    (its clock, stop request, online changes, recorder, tap and beat); returns (ended, reason) as its
    single-task loop does."""
    assembly = ex.assembly
    stop, state, online = ex.stop, ex.state, ex.online
    clock, base = assembly.clock, tasks.base
    now, sleep_until = clock.now, clock.sleep_until
    plans = tasks.bind(ex.recorder)
    runs = tasks.runs
    main = tasks.main
    n_ticks = sys.maxsize if ex.duration is None else max(1, math.ceil(ex.duration / base - 1e-9))
    eps = 1e-9 * base
    interval = ex.beat_interval()
    t0 = now()
    waited = False
    for plan, r in zip(plans, runs):  # every task's inputs, at t = 0, until OK (as one task's are)
        primed = plan.prime(clock, r.period, stop, ex._beat, interval)
        if primed is None:
            return "stopped", stop.why
        waited = waited or not primed
        r.reads = [primed_read] * len(plan.in_fns)  # the priming's reads are scan 1's
    if waited:  # one task waited: every task's schedule starts now, and its scan 1 reads again
        for r, plan in zip(runs, plans):
            r.reads = plan.in_fns
        t0 = now()
    for r in runs:
        r.monitor = OverrunMonitor(r.spec.overrun, r.period, t0, r.timing, who=f"tasks.{r.name}")
    state.start_ns = time.time_ns() - round((now() - t0) * 1e9)
    if ex.recorder is not None:
        ex.recorder.start(state.start_ns)
    online.attach(*plans)
    online.phase = "scanning"
    pending, tap = online.pending, ex.tap
    beat_wall = time.monotonic() + interval
    tick = ticks_done = 0
    try:
        while not stop.requested and tick < n_ticks:
            deadline = t0 + tick * base
            sleep_until(deadline)
            for r in runs:
                if r.next_tick > tick:
                    continue
                start = now()
                due = t0 + r.next_tick * base
                t = r.t_of(r.slot)
                r.scan(t, start - due, start)
                r.slot += 1
                r.next_tick = nxt = r.slot * r.ticks
                end = now()
                if end > t0 + nxt * base + eps:
                    assert r.monitor is not None
                    r.slot = r.monitor.overrun(end, due, r.slot, r.scans - 1, t)
                    r.next_tick = r.slot * r.ticks
                if r.i == CHUNK:
                    r.fold()
            if tap is not None:  # the image as this tick left it, at the tick's time
                tap(round(tick * base, 9))
            ticks_done += 1
            tick = min(r.next_tick for r in runs)
            if time.monotonic() >= beat_wall:
                beat_wall = time.monotonic() + interval
                state.scans, state.t_last = main.scans, main.t_last
                tasks.fold()
                ex._beat()
            if pending or ticks_done >= online.script_at:  # online changes, at the tick boundary
                online.apply(round(tick * base, 9), ticks_done)
        return ("stopped", stop.why) if stop.requested else ("duration", "")
    except FaultError:
        online.end("faulted")
        raise
    finally:
        tasks.fold()
        state.scans, state.t_last = main.scans, main.t_last

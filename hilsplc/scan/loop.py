"""The single-task scan loop of :class:`hilsplc.scan.executive.Executive` (its contract is in that module).

Every scan stamps its phases (start, after the reads, after the blocks, after the writes and
end-of-scan actions, after the record); a sampled scan (every one with ``scan.timing: detailed``,
else every :data:`~hilsplc.scan.timing.SAMPLE_EVERY`-th) stamps after each component too
(:mod:`hilsplc.scan.timing`). The two bodies below call the same methods in the same order. The
unsampled one adds nothing per block to the bare loop of its calls: a fault learns its component
from the phase it happened in (``ph``) and the loop's own variables (:meth:`ScanPlan.position`),
the sampled one from its stamps' count (``j``); either way the fault names its component.
"""
from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import Any

from hilsplc.contract.component import Status
from hilsplc.errors import FaultError
from hilsplc.scan.overrun import OverrunMonitor
from hilsplc.scan.plan import ScanPlan
from hilsplc.scan.result import primed_read
from hilsplc.scan.stop import StopNow
from hilsplc.scan.timing import CHUNK, SAMPLE_EVERY


def sample_mask(detailed: bool) -> int:
    """``scans & mask`` is 0 for a sampled scan: every scan when ``detailed``, else every SAMPLE_EVERY-th."""
    return 0 if detailed else SAMPLE_EVERY - 1


def one_scan(plan: ScanPlan, reads: list[Callable[[float], Status]], t: float, scans: int, jb: int,
             sampled: bool, tap: Callable[[float], None] | None = None, task: str = "",
             perf: Callable[[], int] = time.perf_counter_ns, total: Callable[..., float] = sum) -> int:
    """One whole scan of ``plan`` at scan time ``t`` (scan number ``scans``, its stamps from ``jb`` in
    ``plan.stamps``): ``reads`` (the inputs' reads: ``plan.in_fns``, or scan 1's primed ones), blocks,
    the non-finite check, writes, end-of-scan actions, the record's row, ``tap``, the status marks
    cleared. ``sampled``: a stamp after each component, else the phases' only (module docstring).
    Returns the index after its last stamp. A fault is raised as a FaultError naming its component
    (``task``, when given, in the message of an exception)."""
    in_fns, blk_fns, out_fns, end_fns = plan.in_fns, plan.blk_fns, plan.out_fns, plan.end_fns
    stamps, image = plan.stamps.stamps, plan._values
    n_in, n_blk = len(in_fns), len(blk_fns)
    b = n_in + n_blk
    ph = -1  # the phase of an unsampled scan (0 reads, 1 blocks, 2 check, 3 writes, 4 ends); -1: sampled
    j = jb
    try:
        stamps[j] = perf()
        j += 1
        if not sampled:  # the phases' stamps only
            ph = 0
            for k, fn in enumerate(reads):
                if st := fn(t):
                    plan.input_status(k, st, scans)
            if n_in:
                stamps[jb + n_in] = perf()
            ph = 1
            for update in blk_fns:
                update(t)
            if n_blk:
                stamps[jb + b] = perf()
            ph = 2
            if (s := total(image)) - s:  # NaN or an infinity somewhere (or a finite overflow)
                plan.check_finite(image)
            ph = 3
            for k, write in enumerate(out_fns):
                if st := write(t):
                    plan.output_status(b + k, st, scans)  # STALE: counted; FAULT: raises
            ph = 4
            for k, act in enumerate(end_fns):  # after every output: e.g. a CANopen SYNC
                if st := act(t):
                    plan.output_status(b + len(out_fns) + k, st, scans)
            j = jb + plan.stamps.width - 1
            if out_fns or end_fns:
                stamps[j - 1] = perf()
            ph = -1
        else:  # sampled: a stamp after each component
            for k, fn in enumerate(reads):
                st = fn(t)
                stamps[j] = perf()
                j += 1
                if st:
                    plan.input_status(k, st, scans)
            for update in blk_fns:
                update(t)
                stamps[j] = perf()
                j += 1
            if (s := total(image)) - s:
                plan.check_finite(image)
            for write in out_fns:
                if st := write(t):
                    plan.output_status(j - jb - 1, st, scans)
                stamps[j] = perf()
                j += 1
            for act in end_fns:
                if st := act(t):
                    plan.output_status(j - jb - 1, st, scans)
                stamps[j] = perf()
                j += 1
        if plan.row is not None:
            plan.row(t)
        if tap is not None:
            tap(t)
        if plan.marked:  # a device's status column was set this scan: back to OK for the next
            plan.clear_marks()
        stamps[j] = perf()
        return j + 1
    except FaultError as exc:  # of a component, or of the writer of a non-finite value it was given
        raise plan.blame(exc, image, j - jb - 1 if ph < 0 else plan.position(ph, locals())) from exc
    except StopNow:
        raise
    except (Exception, KeyboardInterrupt, SystemExit) as exc:  # plugin code: a fault of the component
        phase, who = plan.who(j - jb - 1 if ph < 0 else plan.position(ph, locals()))
        where = f" (task {task})" if task else ""
        raise FaultError(f"{type(exc).__name__} in {phase}{where}: {exc}", component=who) from exc


def scan_loop(ex: Any) -> tuple[str, str]:
    """Scan ``ex``'s assembly until the duration, a stop request or a fault; return (ended, reason).

    The body below runs every scan; everything it calls was resolved in the
    :class:`~hilsplc.scan.plan.ScanPlan`, and the rare branches (a status other than OK, a
    non-finite signal, an overrun, a full timing buffer, a beat) are calls made only
    when they happen.
    """
    plan = ex._scan_plan = ex._plan()
    stop, tm = ex.stop, ex.timing
    clock, period = ex.assembly.clock, ex.assembly.station.scan.period
    now, sleep_until = clock.now, clock.sleep_until
    in_fns = plan.in_fns
    late, wakes, sampled = plan.stamps.late, plan.stamps.wake, plan.stamps.sampled
    mask = sample_mask(tm.detailed)
    n_slots = sys.maxsize if ex.duration is None else max(1, math.ceil(ex.duration / period - 1e-9))
    if ex._last_slot is not None:
        n_slots = min(n_slots, ex._last_slot + 1)
    skips = ex._skips
    online = ex.online
    pending, tap = online.pending, ex.tap
    rate = round(1 / period)  # scan time t = slot / rate is exact in decimal when 1/period is whole
    rate = rate if abs(rate * period - 1) < 1e-12 else 0
    eps = 1e-9 * period
    beat_every = ex._beat_every(period)
    t0 = now()
    slot = scans = i = j = 0
    beat_next, deadline, t = beat_every, t0, 0.0
    try:
        primed = plan.prime(ex.assembly.clock, period, stop, ex._beat, ex.beat_interval())
        if primed is None:
            return "stopped", stop.why
        if primed:  # the priming's reads were scan 1's: it does not read again
            reads: list[Callable[[float], Status]] = [primed_read] * len(in_fns)
        else:       # it waited: the schedule starts now and scan 1 reads again
            reads = in_fns
            deadline = t0 = now()
        monitor = ex._monitor = OverrunMonitor(ex.assembly.station.scan.overrun, period, t0, tm)
        ex.state.start_ns = time.time_ns() - round((now() - t0) * 1e9)  # the first deadline, on the epoch
        if ex.recorder is not None:
            ex.recorder.start(ex.state.start_ns)
        online.attach(plan)
        online.phase = "scanning"
        while not stop.requested and slot < n_slots:
            sleep_until(deadline)
            wake = now()
            late[i] = wake - deadline
            wakes[i] = wake
            t = slot / rate if rate else round(slot * period, 9)
            sampled[i] = not scans & mask
            j = one_scan(plan, reads, t, scans, j, sampled[i], tap)
            reads = in_fns
            scans += 1
            i += 1
            slot += 1
            if skips and slot in skips:  # a schedule's gap (a replay of a run that skipped scans)
                tm.skipped += skips[slot] - slot
                slot = skips[slot]
            if i == CHUNK or slot >= beat_next:
                ex.state.scans, ex.state.t_last = scans, t
                beat_next = ex._tick(i, slot, beat_next, beat_every)
                i = j = 0
            next_deadline = t0 + slot * period
            end = now()
            if end > next_deadline + eps:
                slot = monitor.overrun(end, deadline, slot, scans - 1, t)
                next_deadline = t0 + slot * period
            if pending or scans >= online.script_at:  # online changes, at the scan boundary
                online.apply(slot / rate if rate else round(slot * period, 9), scans)
            deadline = next_deadline
        return ("stopped", stop.why) if stop.requested else ("duration", "")
    except FaultError:  # of a component (one_scan named it), of the overrun policy or of the record
        online.end("faulted")
        raise
    except StopNow:
        raise
    except (Exception, KeyboardInterrupt, SystemExit) as exc:  # around the scans: a fault of the scan loop
        online.end("faulted")
        raise FaultError(f"{type(exc).__name__} in the scan loop: {exc}", component="scan") from exc
    finally:
        tm.fold(plan.stamps, i)  # the complete scans; a scan cut short by a fault is not timed
        ex.state.scans, ex.state.t_last = scans, t

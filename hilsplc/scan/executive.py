"""The scan-cycle executive: read inputs, run blocks, write outputs, every period.

Before the first scan (after ``activate`` and the blocks' ``reset``) the executive **primes
the inputs** (:meth:`hilsplc.scan.plan.ScanPlan.prime`): it reads every input device at ``t = 0`` until its read
is OK, so that scan 1 computes with real inputs, never with the image's initial 0s.

* every input is read once; one whose read is STALE is read again one scan period later (on
  the station's clock), up to its ``stale_limit`` STALE reads (null: no limit); the next STALE
  read faults the run naming the device and quoting its ``stale_reason`` (exit 3, safe outputs),
  and a FAULT (or an exception) faults it as in a scan;
* between two tries the end-of-scan actions run (a CANopen SYNC, so that drives answer with a
  TPDO) but no output is written: the outputs hold what ``activate`` set until scan 1 writes;
* when every read was OK at once (always so for the simulated devices), those reads **are**
  scan 1's reads: scan 1 does not read again, its time (and so its lateness and overrun) counts
  from before the priming, and a simulated run is exactly what it was without the priming;
* after a wait, the scan schedule starts when the priming ends and scan 1 reads every input
  again (its STALE reads then count towards ``stale_limit`` as in any scan);
* a stop requested meanwhile ends the run before scan 1, safely ("stopped", 0 scans); so does one
  requested during the start-up: it is checked before each device's ``configure()`` and each
  ``activate()``, so no device is configured or activated after a stop was requested (a drive is
  never enabled for a run that was already asked to stop);
* ``summary.json``'s ``priming`` records the periods waited and each input's reads (None when the
  run never got there).

So a device's ``read`` must tolerate being called again at the same ``t`` after a STALE read
(and, after a wait, after an OK one): it reports the newest data it has, and a STALE read still
writes the newest value it has into the image.

One scan at slot ``k`` (scan time ``t = k * period``, deadline ``t0 + t``):

1. wait for the deadline (the clock: real time or virtual);
2. **read**: every device with a ``read`` puts its inputs into the process image;
3. **blocks**: every block's ``update(t)``, in station order;
4. **check**: no signal of the image is NaN or infinite (one ``sum`` of the image; the
   rare branch names the signal and the component that wrote it), so no non-finite value
   ever reaches an output;
5. **write**: every device with a ``write`` sends its outputs, then every device with an
   ``end_of_scan`` acts (in station order: a CANopen SYNC after the drives' targets);
6. **record**: one CSV row of the image.

Policy lives here, not in devices:

* a device returning ``Status.FAULT`` (or raising) faults the run; ``Status.STALE`` (from
  ``read``, ``write`` or ``end_of_scan``) more than the device's ``stale_limit`` scans in a row
  faults it too; returning anything but a ``Status`` (``None``, a ``bool``) faults it at the first
  scan (:mod:`hilsplc.scan.plan`);
* an exception inside a block faults the run; so does ``SystemExit`` or ``KeyboardInterrupt``
  raised by plugin code (it is a fault of that component, never a stop);
* **overruns**: a scan that ends after the next deadline is an overrun. The next scan
  runs at the next phase-aligned slot still ahead (missed slots are skipped and
  counted, outputs are never caught up). The run faults after
  ``overrun.max_consecutive`` overruns in a row, or when one scan takes longer than
  ``overrun.max_scan_periods`` periods (both ignored for the first ``grace_scans``).
* a device whose ``configure`` finds its port, adapter or bus channel held by another process
  (:class:`hilsplc.ports.PortBusyError`: a second run on a running rig) ends the run as
  ``"refused"`` before anything is activated, exit status 2 (``EXIT_INVALID``: nothing was started,
  it is no fault); the devices configured before it are made safe and closed as on any exit;
* every exit path (duration reached, stop requested by a signal, fault, exception)
  ends with :func:`hilsplc.scan.lifecycle.shutdown`: ``safe()`` on every configured device,
  then ``deactivate()`` on those that activated, then ``close()`` on all, each step in
  reverse station order and with the device's deadline; a device whose ``safe()``
  failed or timed out makes the run a fault (exit status 3). Then the final summary is
  written, with the safe state of every device and the signals that arrived meanwhile.

About once a second (and at the start and the end) the executive gives a status snapshot
(:func:`hilsplc.scan.summary.snapshot`) to its **observers**, beats the systemd watchdog and asks
the record whether it is still healthy; all of that is off the per-scan path. The per-scan
path calls only pre-resolved bound methods; it does no logging, no pluggy call and no
formatting beyond the CSV row. It stamps the phases every scan and each component on a sample of
the scans (:mod:`hilsplc.scan.timing`; the loop itself is :mod:`hilsplc.scan.loop`).
"""
from __future__ import annotations

import gc
import logging
import math
import sys
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from datetime import UTC, datetime
from typing import Any

from hilsplc.contract.component import Device
from hilsplc.errors import FaultError, HilsError, RecordError
from hilsplc.ports import PortBusyError
from hilsplc.record.recorder import Recorder
from hilsplc.scan.health import WarningWatch, beat_slots
from hilsplc.scan.lifecycle import ShutdownReport, deadlines, guarded, shutdown
from hilsplc.scan.loop import scan_loop
from hilsplc.scan.online import Online
from hilsplc.scan.overrun import OverrunMonitor
from hilsplc.scan.plan import ScanPlan
from hilsplc.scan.result import EXIT_FAULT, EXIT_INVALID, EXIT_OK, RunResult
from hilsplc.scan.scheduler import SchedulerState, apply_realtime, describe_realtime
from hilsplc.scan.stop import StopNow, StopRequest
from hilsplc.scan.summary import RunState, count_devices, describe_end, online_facts, run_summary, snapshot
from hilsplc.scan.tasks import TaskSet, run_tasks
from hilsplc.scan.timing import RunTiming
from hilsplc.station.assembly import Assembly
from hilsplc.systemd.notify import Notifier

__all__ = ["EXIT_FAULT", "EXIT_INVALID", "EXIT_OK", "Executive", "Observer", "RunResult", "StopNow", "StopRequest"]

log = logging.getLogger("hilsplc")

BEAT_INTERVAL = 1.0
"""Seconds between two status snapshots (and record health checks) of a run."""

Observer = Callable[[Mapping[str, Any]], None]
"""Called with a status snapshot; must return quickly and not raise (one that raises is dropped)."""


class Executive:
    """Runs a built :class:`~hilsplc.station.assembly.Assembly` until the duration, a stop request or a fault.

    ``observers`` receive a status snapshot (:func:`hilsplc.scan.summary.snapshot`: state, station
    time, scans, overruns, lateness and execution p99, per-device OK/STALE/FAULT counts,
    warnings, the fault) at the start, about once a second of wall time, and at the end.
    ``schedule`` (increasing slot numbers from 0) scans only those slots, the gaps counted as skipped
    scans, and ends after the last one: a replay of a run that skipped scans (:mod:`hilsplc.analysis.replay`).
    """

    def __init__(self, assembly: Assembly, *, recorder: Recorder | None = None, duration: float | None = None,
                 stop: StopRequest | None = None, summary_base: dict[str, Any] | None = None,
                 notifier: Notifier | None = None, observers: Sequence[Observer] = (),
                 schedule: Sequence[int] | None = None, online: Online | None = None):
        if duration is not None and not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be a positive finite number of seconds, got {duration}")
        if schedule is not None and (not schedule or schedule[0] != 0
                                     or any(b <= a for a, b in zip(schedule, schedule[1:]))):
            raise ValueError("schedule must be increasing slot numbers starting at 0")
        if schedule is not None and assembly.station.tasks:
            raise ValueError("a schedule is for a station without tasks (a multi-task replay scans every tick)")
        self._skips: dict[int, int] = {} if schedule is None else {
            a + 1: b for a, b in zip(schedule, schedule[1:]) if b != a + 1}
        """After slot k-1, the next slot to scan when it is not k (``schedule``'s gaps; empty without one)."""
        self._last_slot = None if schedule is None else schedule[-1]
        self.assembly = assembly
        self.recorder = recorder
        self.duration = duration
        self.stop = stop or StopRequest()
        self.summary_base = dict(summary_base or {})
        detailed = assembly.station.scan.timing == "detailed"
        self.tasks = TaskSet(assembly, detailed) if assembly.station.tasks else None
        """The tasks of a station with ``tasks:`` (:mod:`hilsplc.scan.tasks`), else None (one scan)."""
        self.timing = self.tasks.main.timing if self.tasks is not None else RunTiming(
            [d.name for d in assembly.devices], [d.name for d in assembly.devices if d.has_read],
            [b.name for b in assembly.blocks], [d.name for d in assembly.devices if d.has_write],
            detailed=detailed, ends=[d.name for d in assembly.devices if d.has_end_of_scan])
        self.notifier = notifier
        """systemd notification (READY, WATCHDOG from the scan loop, STATUS, STOPPING), or None."""
        self.observers = list(observers)
        self.state = RunState(started="", wall0=0.0, duration=duration)
        self.warnings = self.state.warnings
        self._configured: list[Device] = []
        self._scan_plan: ScanPlan | TaskSet | None = None
        self._monitor: OverrunMonitor | None = None
        self.device_warnings = WarningWatch(assembly.devices, {
            s.name: s.max_warnings for s in assembly.station.devices if s.max_warnings is not None})
        if self.tasks is not None:
            self.device_warnings.scans_of = self.tasks.scans_of
        self._next_beat_wall = 0.0
        self.online = online if online is not None else Online(assembly)
        """The run's online changes (tunes and forces, :mod:`hilsplc.scan.online`), applied at scan boundaries."""
        if recorder is not None:
            self.online.listeners.append(recorder.change)
        self.live_url: str | None = None  # status.json's live: the live server's URL, when one serves the run
        self.control_path: str | None = None  # status.json's control: the control socket's path, when served
        self.on_open: list[Callable[[], None]] = []
        """Called once the run directory exists (after the record opened), before any device is configured;
        one that raises is a warning of the run, not a fault."""
        self.tap: Callable[[float], None] | None = None
        """Called after every scan's record with its ``t`` (a live server's snapshot tap), or None."""

    # ---- lifecycle -------------------------------------------------------------------------
    def run(self) -> RunResult:
        """Configure, activate, scan, and always stop safely. Never raises for a fault."""
        state = self.state
        state.started = datetime.now(UTC).isoformat(timespec="milliseconds")
        state.wall0 = time.monotonic()
        opened = False
        gc_was_frozen = False
        sched: SchedulerState | None = None
        try:
            try:
                if self.recorder is not None:
                    self.recorder.open(self._summary(running=True))
                opened = True
                for hook in self.on_open:  # e.g. the control socket, in the run directory now made
                    try:
                        hook()
                    except Exception as exc:  # the run goes on without it, and says so
                        self.warnings.append(f"{getattr(hook, '__qualname__', hook)}: {type(exc).__name__}: {exc}")
                        log.warning("%s", self.warnings[-1])
                self._publish()
                for dev in self.assembly.devices:
                    self._not_stopped("configure")
                    self._configured.append(dev)
                    guarded(dev.configure, f"devices.{dev.name}", "configure")
                for dev in self.assembly.devices:
                    self._not_stopped("activate")  # a stop before (or during) activate: no device is activated after it
                    guarded(dev.activate, f"devices.{dev.name}", "activate")
                for blk in self.assembly.blocks:
                    guarded(blk.reset, f"blocks.{blk.name}", "reset")
                if not self.assembly.clock.virtual:
                    sched = SchedulerState()
                    self.warnings += apply_realtime(self.assembly.station.scan.realtime)
                    for w in self.warnings:
                        log.warning("%s", w)
                    log.info("real time: %s", describe_realtime(self.assembly.station.scan.realtime))
                if not self.assembly.clock.virtual:  # a collection now, not mid-run; a virtual run has no deadlines
                    gc.collect()
                gc.freeze()
                gc_was_frozen = True
                if self.notifier is not None:
                    self.notifier.ready(f"scanning {self.assembly.station.name} every "
                                        f"{self.assembly.station.scan.period:g} s")
                state.ended, state.reason = self._scan_loop() if self.tasks is None else self._task_loop()
            except PortBusyError as exc:  # another process owns the hardware: refused, not a fault (exit 2)
                state.ended, state.reason = "refused", str(exc)
            except FaultError as exc:
                self._fault(exc.reason, exc.component, str(exc))
            except RecordError as exc:
                self._fault(str(exc), "record", str(exc))
            except HilsError as exc:
                self._fault(str(exc), getattr(exc, "device", None), str(exc))
            except StopNow:  # a second stop signal: stop now, still safely
                state.ended, state.reason = "stopped", self.stop.why or "interrupted"
            except Exception as exc:  # a bug or an unexpected error: still stop safely
                self._fault(f"unexpected {type(exc).__name__}: {exc}", None, None)
                assert state.fault is not None
                state.fault["traceback"] = traceback.format_exc()
        except StopNow:  # a second signal that landed while the first outcome was being recorded
            if state.ended is None:
                state.ended, state.reason = "stopped", self.stop.why or "interrupted"
        finally:
            self.stop.shutting_down = True  # a signal from now on cannot cut the shutdown short
            if state.ended is None:  # only a BaseException we do not know can leave it unset
                self._fault("interrupted by an unexpected exception", None, None)
            self.online.end("faulted" if state.ended == "fault" else "ending")  # no change reaches the safe path
            report = self._shut_down(state.ended or "fault", state.reason)
            self.online.phase = "ended"
            if gc_was_frozen:
                gc.unfreeze()
            if sched is not None:
                sched.restore()
        return self._finish(report, opened)

    def _not_stopped(self, step: str) -> None:
        """Raise StopNow when a stop was requested: the start-up goes no further (the shutdown follows)."""
        if self.stop.requested:
            log.info("stop (%s) requested during the start-up: no %s from now on", self.stop.why, step)
            raise StopNow(self.stop.why)

    def _fault(self, reason: str, component: str | None, text: str | None) -> None:
        state = self.state
        state.ended, state.reason = "fault", text or reason
        state.fault = {"reason": reason, "component": component}

    def _shut_down(self, ended: str, reason: str) -> ShutdownReport:
        """Tell systemd, then safe outputs, deactivate, close (see :mod:`hilsplc.scan.lifecycle`)."""
        if self.notifier is not None:
            self.notifier.stopping(f"{ended}: {reason}" if reason else ended)
            self.notifier.close()
        report = shutdown(self._configured, self.assembly.devices, deadlines(self.assembly))
        for msg in report.problems:
            self.warnings.append(msg)
            log.error("%s", msg)
        return report

    def _finish(self, report: ShutdownReport, opened: bool) -> RunResult:
        """Settle the outcome with the shutdown's, write the summary, tell the observers."""
        state, assembly = self.state, self.assembly
        if report.unsafe:
            why = f"safe outputs NOT confirmed on {', '.join(report.unsafe)}"
            if state.ended != "fault":
                self._fault(why, f"devices.{report.unsafe[0]}", why)
            else:
                state.reason = f"{state.reason}; {why}"
        if state.fault is not None and state.fault.get("component") is not None and "image" not in state.fault:
            # the process image as the faulting scan left it (its row was not recorded)
            state.fault["image"] = dict(zip(assembly.image.names, assembly.image.values))
        state.exit_code = {"fault": EXIT_FAULT, "refused": EXIT_INVALID}.get(state.ended or "", EXIT_OK)
        self._count_devices()
        if self._monitor is not None:
            self._monitor.log.flush()  # the overrun warnings the rate limit held back
        if self.tasks is not None:
            self.tasks.flush_logs()
        try:
            self.device_warnings.check(state.t_last, state.scans)  # log what is new (no fault now: it ended)
        except FaultError:
            pass
        self.device_warnings.log.flush()
        summary = self._summary(running=False, extra={
            "safe_state": report.steps, "signals_during_shutdown": list(self.stop.during_shutdown),
            "device_warnings": self.device_warnings.summary(),
            "priming": self._scan_plan.priming if self._scan_plan is not None else None,
            "changes": list(self.online.changes), "forced": dict(self.online.forced),
            **(self.tasks.summary() if self.tasks is not None else {})})
        if self.recorder is not None and opened:
            problems = self.recorder.close(summary)  # logs each problem itself; never raises for OSError
            if problems and state.ended != "fault":  # the record failed at its end: the run is no success
                self._fault(problems[0], "record", problems[0])
                state.exit_code = EXIT_FAULT
                summary.update({"ended": "fault", "reason": state.reason, "fault": state.fault,
                                "exit_code": EXIT_FAULT})
        self._publish()
        log.info("%s; %d scans; execution p99 %s us, lateness p99 %s us", describe_end(state.ended, state.reason),
                 state.scans,
                 summary["timing"]["execution"].get("p99"), summary["timing"]["lateness"].get("p99"))
        assert state.ended is not None
        return RunResult(state.ended, state.reason, state.scans, state.exit_code, state.fault, summary,
                         started=opened, record=self.recorder.dir if self.recorder is not None and opened else None)

    # ---- the scan loop ---------------------------------------------------------------------
    def _scan_loop(self) -> tuple[str, str]:
        """The scan loop of a station without ``tasks:`` (:func:`hilsplc.scan.loop.scan_loop`)."""
        return scan_loop(self)

    def _task_loop(self) -> tuple[str, str]:
        """The scan loop of a station with ``tasks:`` (:func:`hilsplc.scan.tasks.run_tasks`)."""
        assert self.tasks is not None
        self._scan_plan = self.tasks
        return run_tasks(self, self.tasks)

    def beat_interval(self) -> float:
        """Seconds between two beats: :data:`BEAT_INTERVAL`, or less when the systemd watchdog needs it."""
        if self.notifier is not None and self.notifier.watchdog_interval:
            return min(BEAT_INTERVAL, self.notifier.watchdog_interval)
        return BEAT_INTERVAL

    def _plan(self) -> ScanPlan:
        return ScanPlan(self.assembly, self.recorder.bind_row() if self.recorder is not None else None)

    def _beat_every(self, period: float) -> int:
        """Slots between two beats on the real-time clock (virtual runs beat on wall time)."""
        slots, warning = beat_slots(period, BEAT_INTERVAL, self.notifier, self.assembly.clock.virtual)
        if warning:
            self.warnings.append(warning)
            log.warning("%s", warning)
        return slots

    def _tick(self, rows: int, slot: int, beat_next: int, beat_every: int) -> int:
        """Fold the timing buffer; beat when it is time. Returns the slot of the next beat."""
        assert isinstance(self._scan_plan, ScanPlan)  # the single-task loop's (run_tasks folds its own)
        self.timing.fold(self._scan_plan.stamps, rows)
        wall = time.monotonic()
        if slot < beat_next and wall < self._next_beat_wall:
            return beat_next
        self._next_beat_wall = wall + BEAT_INTERVAL
        self._beat()
        return slot + beat_every if beat_every != sys.maxsize else sys.maxsize

    def _beat(self) -> None:
        """WATCHDOG=1 and STATUS for systemd, the record's health, a snapshot to the observers."""
        state, tm, notifier = self.state, self.timing, self.notifier
        if notifier is not None:
            status = (f"STATUS=t={state.t_last:.1f} s, {state.scans} scans, {tm.overruns} overruns, "
                      f"exec max {tm.execution.max / 1e3:.0f} us")
            notifier.send(f"WATCHDOG=1\n{status}" if notifier.watchdog_interval else status)
        health = getattr(self.recorder, "health", None)
        if health is not None and (problem := health()) is not None:
            raise FaultError(problem, component="record")
        self.device_warnings.check(state.t_last, state.scans)
        self._count_devices()
        self._publish()

    def _count_devices(self) -> None:
        count_devices(self.assembly, self.state, self._scan_plan)

    def _publish(self) -> None:
        if not self.observers:
            return
        snap = snapshot(self.assembly, self.state, self.timing)
        if self.tasks is not None:
            snap["tasks"] = self.tasks.brief()
        snap.update(online_facts(self.assembly, self.online, live=self.live_url, control=self.control_path))
        for obs in list(self.observers):
            try:
                obs(snap)
            except Exception as exc:  # an observer must never stop the run
                log.error("status observer %r failed and is dropped: %s: %s", obs, type(exc).__name__, exc)
                self.observers.remove(obs)

    # ---- summary -----------------------------------------------------------------------------
    def _summary(self, *, running: bool, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
        return run_summary(self.assembly, self.state, self.timing, self.summary_base, running=running, extra=extra)

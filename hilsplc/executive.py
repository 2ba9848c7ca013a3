"""The scan-cycle executive: read inputs, run blocks, write outputs, every period.

One scan at slot ``k`` (scan time ``t = k * period``, deadline ``t0 + t``):

1. wait for the deadline (the clock: real time or virtual);
2. **read**: every device with a ``read`` puts its inputs into the process image;
3. **blocks**: every block's ``update(t)``, in station order;
4. **write**: every device with a ``write`` sends its outputs;
5. **record**: one CSV row of the image.

Policy lives here, not in devices:

* a device returning ``Status.FAULT`` (or raising) faults the run; ``Status.STALE``
  more than the device's ``stale_limit`` scans in a row faults it too;
* an exception inside a block faults the run;
* **overruns**: a scan that ends after the next deadline is an overrun. The next scan
  runs at the next phase-aligned slot still ahead (missed slots are skipped and
  counted, outputs are never caught up). The run faults after
  ``overrun.max_consecutive`` overruns in a row, or when one scan takes longer than
  ``overrun.max_scan_periods`` periods (both ignored for the first ``grace_scans``).
* every exit path (duration reached, stop requested by a signal, fault, exception)
  ends with :func:`hilsplc.lifecycle.shutdown`: ``safe()`` on every configured device,
  then ``deactivate()`` on those that activated, then ``close()`` on all, each step in
  reverse station order; then the final summary is written.

The per-scan path calls only pre-resolved bound methods; it does no logging, no
pluggy call and no formatting beyond the CSV row.
"""
from __future__ import annotations

import gc
import logging
import math
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

from . import __version__
from .assembly import Assembly
from .component import Device
from .errors import FaultError, HilsError
from .lifecycle import shutdown
from .notify import Notifier
from .overrun import OverrunMonitor
from .plan import ScanPlan
from .record import Recorder
from .scheduler import SchedulerState, apply_realtime, describe_realtime
from .timing import CHUNK, RunTiming

log = logging.getLogger("hilsplc")

EXIT_OK = 0
EXIT_INVALID = 2
EXIT_FAULT = 3


class StopRequest:
    """Set from a signal handler (or another thread) to end the run after the current scan.

    A second request raises KeyboardInterrupt in the thread that handles the signal, so a
    run stuck outside the scan loop (a device that hangs in ``configure``) can still be
    interrupted; the executive then still writes safe outputs and closes every device.
    """

    def __init__(self) -> None:
        self.requested = False
        self.why = ""
        self.shutting_down = False
        """Set by the executive before the safe outputs: further requests are only recorded."""

    def request(self, why: str) -> None:
        if self.requested and not self.shutting_down:
            self.why = f"{self.why}, then {why}: interrupted"
            raise KeyboardInterrupt(self.why)
        if not self.requested:
            self.why = why
        self.requested = True


@dataclass
class RunResult:
    """How a run ended."""

    ended: str                 # "duration" | "stopped" | "fault"
    reason: str
    scans: int
    exit_code: int
    fault: dict[str, Any] | None
    summary: dict[str, Any] = field(default_factory=dict)


class Executive:
    """Runs a built :class:`~hilsplc.assembly.Assembly` until the duration, a stop request or a fault."""

    def __init__(self, assembly: Assembly, *, recorder: Recorder | None = None, duration: float | None = None,
                 stop: StopRequest | None = None, summary_base: dict[str, Any] | None = None,
                 notifier: Notifier | None = None):
        if duration is not None and not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be a positive finite number of seconds, got {duration}")
        self.assembly = assembly
        self.recorder = recorder
        self.duration = duration
        self.stop = stop or StopRequest()
        self.summary_base = dict(summary_base or {})
        self.timing = RunTiming([d.name for d in assembly.devices], [d.name for d in assembly.devices if d.has_read],
                                [b.name for b in assembly.blocks], [d.name for d in assembly.devices if d.has_write],
                                detailed=assembly.station.scan.timing == "detailed")
        self.warnings: list[str] = []
        self._configured: list[Device] = []
        self.notifier = notifier
        """systemd notification (READY, WATCHDOG from the scan loop, STATUS, STOPPING), or None."""

    # ---- lifecycle -------------------------------------------------------------------------
    def run(self) -> RunResult:
        """Configure, activate, scan, and always stop safely. Never raises for a fault."""
        assembly = self.assembly
        started = datetime.now(UTC).isoformat(timespec="milliseconds")
        wall0 = time.monotonic()
        scans = 0
        fault: dict[str, Any] | None = None
        ended, reason = "duration", ""
        gc_was_frozen = False
        sched: SchedulerState | None = None
        try:
            if self.recorder is not None:
                self.recorder.open(self._summary(started, None, 0, 0.0, running=True))
            for dev in assembly.devices:
                self._configured.append(dev)
                self._guard(dev.configure, f"devices.{dev.name}", "configure")
            for dev in assembly.devices:
                self._guard(dev.activate, f"devices.{dev.name}", "activate")
            for blk in assembly.blocks:
                self._guard(blk.reset, f"blocks.{blk.name}", "reset")
            if not assembly.clock.virtual:
                sched = SchedulerState()
                self.warnings += apply_realtime(assembly.station.scan.realtime)
                for w in self.warnings:
                    log.warning("%s", w)
                log.info("real time: %s", describe_realtime(assembly.station.scan.realtime))
            gc.collect()
            gc.freeze()
            gc_was_frozen = True
            if self.notifier is not None:
                self.notifier.ready(f"scanning {assembly.station.name} every {assembly.station.scan.period:g} s")
            scans, ended, reason = self._scan_loop()
        except FaultError as exc:
            ended, reason = "fault", str(exc)
            fault = {"reason": exc.reason, "component": exc.component}
            scans = self._scans_done
        except HilsError as exc:
            ended, reason = "fault", str(exc)
            fault = {"reason": str(exc), "component": getattr(exc, "device", None)}
            scans = self._scans_done
        except KeyboardInterrupt:  # a second SIGINT/SIGTERM: stop now, still safely
            ended, reason = "stopped", self.stop.why or "interrupted"
            scans = self._scans_done
        except Exception as exc:  # a bug or an unexpected error: still stop safely
            ended, reason = "fault", f"unexpected {type(exc).__name__}: {exc}"
            fault = {"reason": reason, "component": None, "traceback": traceback.format_exc()}
            scans = self._scans_done
        finally:
            self.stop.shutting_down = True  # a signal from now on cannot cut the shutdown short
            if self.notifier is not None:
                self.notifier.stopping(f"{ended}: {reason}" if reason else ended)
                self.notifier.close()
            self._shutdown()
            if gc_was_frozen:
                gc.unfreeze()
            if sched is not None:
                sched.restore()
        if fault is not None and fault.get("component") is not None:
            # the process image as the faulting scan left it (its row was not recorded)
            fault["image"] = dict(zip(assembly.image.names, assembly.image.values))
        exit_code = EXIT_FAULT if ended == "fault" else EXIT_OK
        summary = self._summary(started, (ended, reason, fault, exit_code), scans,
                                time.monotonic() - wall0, running=False)
        if self.recorder is not None:
            try:
                self.recorder.close(summary)
            except OSError as exc:
                log.error("cannot write the run summary: %s", exc)
        log.info("ended by %s after %d scans; execution p99 %s us, lateness p99 %s us", ended, scans,
                 summary["timing"]["execution"].get("p99"), summary["timing"]["lateness"].get("p99"))
        return RunResult(ended, reason, scans, exit_code, fault, summary)

    _scans_done = 0
    _t_last = 0.0

    def _guard(self, fn: Callable[[], None], who: str, step: str) -> None:
        t0 = time.perf_counter()
        try:
            fn()
            log.info("%s: %s done in %.1f ms", who, step, (time.perf_counter() - t0) * 1e3)
        except FaultError:
            raise
        except HilsError as exc:
            raise FaultError(f"{step} failed: {exc}", component=who) from exc
        except Exception as exc:
            raise FaultError(f"{step} failed: {type(exc).__name__}: {exc}", component=who) from exc

    def _shutdown(self) -> None:
        """Safe outputs, deactivate, close: every device, whatever fails (see :mod:`hilsplc.lifecycle`)."""
        for msg in shutdown(self._configured, self.assembly.devices):
            self.warnings.append(msg)
            log.error("%s", msg)

    # ---- the scan loop ---------------------------------------------------------------------
    def _scan_loop(self) -> tuple[int, str, str]:
        """Scan until the duration, a stop request or a fault; return (scans, ended, reason).

        The body below runs every scan; everything it calls was resolved in the
        :class:`~hilsplc.plan.ScanPlan`, and the rare branches (a status other than OK, an
        overrun, a full timing buffer, a watchdog beat) are calls made only when they happen.
        """
        plan, stop, tm = self._plan(), self.stop, self.timing
        clock, period = self.assembly.clock, self.assembly.station.scan.period
        now, sleep_until, perf = clock.now, clock.sleep_until, time.perf_counter_ns
        in_fns, blk_fns, out_fns, row = plan.in_fns, plan.blk_fns, plan.out_fns, plan.row
        stamps, late, wakes = plan.stamps.stamps, plan.stamps.late, plan.stamps.wake
        n_slots = sys.maxsize if self.duration is None else max(1, math.ceil(self.duration / period - 1e-9))
        rate = round(1 / period)  # scan time t = slot / rate is exact in decimal when 1/period is whole
        rate = rate if abs(rate * period - 1) < 1e-12 else 0
        eps = 1e-9 * period
        wd_every, wd_next = self._watchdog_every(period)
        t0 = now()
        monitor = OverrunMonitor(self.assembly.station.scan.overrun, period, t0, tm)
        slot = scans = i = j = jb = 0
        deadline, t = t0, 0.0
        try:
            while not stop.requested and slot < n_slots:
                sleep_until(deadline)
                wake = now()
                late[i] = wake - deadline
                wakes[i] = wake
                t = slot / rate if rate else round(slot * period, 9)
                jb = j
                stamps[j] = perf()
                j += 1
                for k, fn in enumerate(in_fns):
                    st = fn(t)
                    stamps[j] = perf()
                    j += 1
                    if st:
                        plan.input_status(k, st, scans)
                for update in blk_fns:
                    update(t)
                    stamps[j] = perf()
                    j += 1
                for write in out_fns:
                    if st := write(t):
                        plan.output_status(j - jb - 1, st)  # raises: a write that is not OK faults the run
                    stamps[j] = perf()
                    j += 1
                if row is not None:
                    row(t)
                stamps[j] = perf()
                j += 1
                scans += 1
                i += 1
                if i == CHUNK:
                    tm.fold(plan.stamps, i)
                    i = j = 0
                slot += 1
                next_deadline = t0 + slot * period
                end = now()
                if end > next_deadline + eps:
                    slot = monitor.overrun(end, deadline, slot, scans - 1, t)
                    next_deadline = t0 + slot * period
                deadline = next_deadline
                if slot >= wd_next:
                    wd_next = slot + wd_every
                    self._beat(scans, t)
            return scans, ("stopped" if stop.requested else "duration"), stop.why if stop.requested else ""
        except FaultError:
            raise
        except Exception as exc:
            phase, who = plan.who(j - jb - 1)
            raise FaultError(f"{type(exc).__name__} in {phase}: {exc}", component=who) from exc
        finally:
            tm.fold(plan.stamps, i)  # the complete scans; a scan cut short by a fault is not timed
            self._scans_done, self._t_last = scans, t

    def _plan(self) -> ScanPlan:
        return ScanPlan(self.assembly, self.recorder.bind_row() if self.recorder is not None else None)

    def _watchdog_every(self, period: float) -> tuple[int, int]:
        """(slots between WATCHDOG=1/STATUS messages, first such slot); never when no notifier."""
        notifier = self.notifier
        if notifier is None:
            return 0, sys.maxsize
        interval = notifier.watchdog_interval or 10.0
        if notifier.watchdog_interval and period > notifier.watchdog_interval:
            msg = (f"the scan period {period:g} s is longer than half of WatchdogSec "
                   f"({notifier.watchdog_interval:g} s): systemd may kill a healthy run")
            self.warnings.append(msg)
            log.warning("%s", msg)
        every = max(1, int(interval / period))
        return every, every

    def _beat(self, scans: int, t: float) -> None:
        """WATCHDOG=1 (when systemd asked for it) and a STATUS line; off the common path."""
        tm, notifier = self.timing, self.notifier
        assert notifier is not None
        status = f"STATUS=t={t:.1f} s, {scans} scans, {tm.overruns} overruns, exec max {tm.execution.max / 1e3:.0f} us"
        notifier.send(f"WATCHDOG=1\n{status}" if notifier.watchdog_interval else status)

    # ---- summary -----------------------------------------------------------------------------
    def _summary(self, started: str, end: tuple[str, str, dict | None, int] | None, scans: int, wall: float,
                 running: bool) -> dict[str, Any]:
        st = self.assembly.station
        out: dict[str, Any] = dict(self.summary_base)
        out.update({
            "station": st.name,
            "station_file": st.source,
            "station_hash": st.digest,
            "overrides": list(st.overrides),
            "resolved_station": st.resolved,
            "started": started,
            "clock": "virtual" if self.assembly.clock.virtual else "realtime",
            "period": st.scan.period,
            "requested_duration": self.duration,
            "versions": self._versions(),
            "signals": [{"name": s.name, "unit": s.unit, "writer": s.writer, "readers": list(s.readers)}
                        for s in self.assembly.image.signals],
        })
        if running:
            out.update({"ended": None, "scans": 0})
            return out
        assert end is not None
        ended, reason, fault, code = end
        device_info: dict[str, Any] = {}
        for d in self.assembly.devices:
            try:
                device_info[d.name] = dict(d.info())
            except Exception as exc:
                device_info[d.name] = {"error": str(exc)}
        out.update({
            "ended": ended,
            "reason": reason,
            "fault": fault,
            "exit_code": code,
            "scans": scans,
            "skipped_scans": self.timing.skipped,
            "duration": round(self._t_last + st.scan.period, 9) if scans else 0.0,
            "wall_time": round(wall, 6),
            "timing": self.timing.summary(),
            "warnings": list(self.warnings),
            "devices": device_info,
        })
        return out

    def _versions(self) -> dict[str, str]:
        versions = {"hilsplc": __version__}
        for spec in self.assembly.station.devices + self.assembly.station.blocks:
            p = spec.type.plugin
            versions[p.distribution] = p.version
        return versions

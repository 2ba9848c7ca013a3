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
  calls ``safe()`` on every device, then ``deactivate()`` and ``close()``, and
  writes the final summary.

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
from datetime import datetime, timezone
from typing import Any

from . import __version__
from .component import Device, Status
from .errors import FaultError, HilsError
from .assembly import Assembly
from .lifecycle import shutdown
from .notify import Notifier
from .record import Recorder
from .scheduler import SchedulerState, apply_realtime
from .timing import RunTiming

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
        self.timing = RunTiming([d.name for d in assembly.devices], [b.name for b in assembly.blocks])
        self.warnings: list[str] = []
        self._configured: list[Device] = []
        self.notifier = notifier
        """systemd notification (READY, WATCHDOG from the scan loop, STATUS, STOPPING), or None."""

    # ---- lifecycle -------------------------------------------------------------------------
    def run(self) -> RunResult:
        """Configure, activate, scan, and always stop safely. Never raises for a fault."""
        assembly = self.assembly
        started = datetime.now(timezone.utc).isoformat(timespec="milliseconds")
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
        return RunResult(ended, reason, scans, exit_code, fault, summary)

    _scans_done = 0
    _t_last = 0.0

    def _guard(self, fn: Callable[[], None], who: str, step: str) -> None:
        try:
            fn()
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
        assembly = self.assembly
        clock = assembly.clock
        scan = assembly.station.scan
        period = scan.period
        pol = scan.overrun
        tm = self.timing
        stop = self.stop
        n_slots = None if self.duration is None else max(1, math.ceil(self.duration / period - 1e-9))

        in_devs = [d for d in assembly.devices if d.has_read]
        out_devs = [d for d in assembly.devices if d.has_write]
        in_fns = [d.read for d in in_devs]
        out_fns = [d.write for d in out_devs]
        blk_fns = [b.update for b in assembly.blocks]
        in_names = [d.name for d in in_devs]
        out_names = [d.name for d in out_devs]
        blk_names = [b.name for b in assembly.blocks]
        in_stats = [tm.device_read[n].add for n in in_names]
        out_stats = [tm.device_write[n].add for n in out_names]
        blk_stats = [tm.block[n].add for n in blk_names]
        spec_by_name = {s.name: s for s in assembly.station.devices}
        in_limit = [sys.maxsize if spec_by_name[n].stale_limit is None else spec_by_name[n].stale_limit
                    for n in in_names]
        in_stale = [0] * len(in_devs)
        n_in, n_out, n_blk = len(in_fns), len(out_fns), len(blk_fns)
        row = self.recorder.bind_row() if self.recorder is not None else None
        add_late, add_period, add_exec = tm.lateness.add, tm.period.add, tm.execution.add
        add_read, add_blocks, add_write, add_record = tm.read.add, tm.blocks.add, tm.write.add, tm.record.add
        perf = time.perf_counter_ns  # integer nanoseconds: the histograms bucket them with int ops
        now = clock.now
        sleep_until = clock.sleep_until
        max_consec = pol.max_consecutive
        max_exec = pol.max_scan_periods * period
        grace = pol.grace_scans
        eps = 1e-9 * period

        notifier = self.notifier
        wd_every = 0  # slots between WATCHDOG=1 (and STATUS) messages; 0: none
        if notifier is not None:
            interval = notifier.watchdog_interval or 10.0
            wd_every = max(1, int(interval / period))
            if notifier.watchdog_interval and period > notifier.watchdog_interval:
                msg = (f"the scan period {period:g} s is longer than half of WatchdogSec "
                       f"({notifier.watchdog_interval:g} s): systemd may kill a healthy run")
                self.warnings.append(msg)
                log.warning("%s", msg)
        wd_next = wd_every

        slot = 0
        scans = 0
        consecutive = 0
        prev_wake = None
        phase, k = "read", 0
        t0 = now()
        try:
            while True:
                if stop.requested:
                    return scans, "stopped", stop.why
                if n_slots is not None and slot >= n_slots:
                    return scans, "duration", ""
                deadline = t0 + slot * period
                sleep_until(deadline)
                wake = now()
                add_late(int((wake - deadline) * 1e9))
                if prev_wake is not None:
                    add_period(int((wake - prev_wake) * 1e9))
                prev_wake = wake
                t = round(slot * period, 9)
                p_start = p0 = perf()
                phase = "read"
                for k in range(n_in):
                    st = in_fns[k](t)
                    p1 = perf()
                    in_stats[k](p1 - p0)
                    p0 = p1
                    if st:
                        if st == Status.STALE:
                            in_stale[k] += 1
                            if in_stale[k] > in_limit[k]:
                                raise FaultError(f"no fresh data for {in_stale[k]} consecutive scans "
                                                 f"(stale_limit {in_limit[k]})", component=f"devices.{in_names[k]}")
                        else:
                            raise FaultError(in_devs[k].fault_reason or f"read returned status {st!r}",
                                             component=f"devices.{in_names[k]}")
                    else:
                        in_stale[k] = 0
                p_read = p0
                add_read(p_read - p_start)
                phase = "blocks"
                for k in range(n_blk):
                    blk_fns[k](t)
                    p1 = perf()
                    blk_stats[k](p1 - p0)
                    p0 = p1
                p_blk = p0
                add_blocks(p_blk - p_read)
                phase = "write"
                for k in range(n_out):
                    st = out_fns[k](t)
                    p1 = perf()
                    out_stats[k](p1 - p0)
                    p0 = p1
                    if st:
                        raise FaultError(out_devs[k].fault_reason or f"write returned status {st!r}",
                                         component=f"devices.{out_names[k]}")
                p_write = p0
                add_write(p_write - p_blk)
                phase = "record"
                if row is not None:
                    row(t)
                    p0 = perf()
                    add_record(p0 - p_write)
                add_exec(p0 - p_start)
                scans += 1
                self._scans_done = scans
                self._t_last = t
                # overrun policy: compare the end of the scan with the next deadline, on the station clock
                end = now()
                next_slot = slot + 1
                if end > t0 + next_slot * period + eps:
                    tm.overruns += 1
                    consecutive += 1
                    if consecutive > tm.longest_consecutive:
                        tm.longest_consecutive = consecutive
                    first_free = math.ceil((end - t0) / period - 1e-9)
                    if first_free > next_slot:
                        tm.skipped += first_free - next_slot
                        next_slot = first_free
                    if scans > grace:
                        if end - deadline > max_exec:
                            raise FaultError(f"scan at t={t} s took {(end - deadline) / period:.1f} periods "
                                             f"(limit {pol.max_scan_periods:g})", component="scan")
                        if consecutive >= max_consec:
                            raise FaultError(f"{consecutive} consecutive overruns (limit {max_consec})",
                                             component="scan")
                else:
                    consecutive = 0
                if scans == grace:
                    consecutive = 0  # overruns during the grace scans do not count towards the limit
                slot = next_slot
                if wd_every and slot >= wd_next:
                    wd_next = slot + wd_every
                    self._beat(notifier, scans, t)
        except FaultError:
            raise
        except Exception as exc:
            who = {"read": lambda: f"devices.{in_names[k]}", "blocks": lambda: f"blocks.{blk_names[k]}",
                   "write": lambda: f"devices.{out_names[k]}", "record": lambda: "record"}[phase]()
            raise FaultError(f"{type(exc).__name__} in {phase}: {exc}", component=who) from exc

    def _beat(self, notifier: Notifier, scans: int, t: float) -> None:
        """WATCHDOG=1 (when systemd asked for it) and a STATUS line; off the common path."""
        tm = self.timing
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

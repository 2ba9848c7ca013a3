"""The overrun policy of the scan loop, as one small object called only when a scan overruns.

A scan *overruns* when it ends after the next deadline. The next scan then runs at the next
phase-aligned slot still ahead: missed slots are skipped and counted, outputs are never
caught up (as ros2_control and PLC runtimes do). The run faults (the CODESYS "watchdog
sensitivity" rule) after ``max_consecutive`` overruns in a row, or when one scan takes longer
than ``max_scan_periods`` periods. Overruns in the first ``grace_scans`` scans are counted
but never fault, and do not count towards ``max_consecutive``; the longest run of
consecutive overruns is reported as it happened, grace scans included.

The scan loop calls :meth:`OverrunMonitor.overrun` only when the end of a scan is past the
next deadline; a scan that does not overrun costs nothing here.
"""
from __future__ import annotations

import logging
import math

from hilsplc.contract.logs import RateLimitedLog
from hilsplc.errors import FaultError
from hilsplc.scan.timing import RunTiming
from hilsplc.station.spec import OverrunPolicy

LOG_INTERVAL = 10.0
"""Seconds of wall time between two overrun warnings in the log (the others are counted)."""


class OverrunMonitor:
    """Applies an :class:`~hilsplc.station.spec.OverrunPolicy`; counts into a :class:`RunTiming`."""

    def __init__(self, policy: OverrunPolicy, period: float, t0: float, timing: RunTiming, who: str = "scan"):
        self.policy = policy
        self.who = who
        """The component its faults name: ``scan``, or ``tasks.NAME`` in a multi-task run."""
        self._prefix = "" if who == "scan" else f"{who}: "
        self.period = period
        self.t0 = t0
        self.timing = timing
        self.consecutive = 0
        self._last_scan = -2  # index of the last scan that overran
        self.log = RateLimitedLog(logging.getLogger("hilsplc.scan"), LOG_INTERVAL)

    def overrun(self, end: float, deadline: float, next_slot: int, scan: int, t: float) -> int:
        """Scan number ``scan`` (0-based, at scan time ``t``, due at ``deadline``) ended at ``end``,
        after the deadline of ``next_slot``: count it, fault if the policy says so, and return
        the slot the next scan runs at (``next_slot`` or later)."""
        tm, pol = self.timing, self.policy
        tm.overruns += 1
        self.consecutive = self.consecutive + 1 if self._last_scan == scan - 1 else 1
        self._last_scan = scan
        if self.consecutive > tm.longest_consecutive:
            tm.longest_consecutive = self.consecutive
        first_free = math.ceil((end - self.t0) / self.period - 1e-9)
        if first_free > next_slot:
            tm.skipped += first_free - next_slot
            next_slot = first_free
        self.log.warning("overrun", "%sscan at t=%g s overran: it ended %.1f ms after the next deadline "
                         "(%d overruns, %d skipped scans so far)", self._prefix, t,
                         (end - deadline - self.period) * 1e3, tm.overruns, tm.skipped)
        if scan >= pol.grace_scans:
            if end - deadline > pol.max_scan_periods * self.period:
                raise FaultError(f"scan at t={t} s took {(end - deadline) / self.period:.1f} periods "
                                 f"(limit {pol.max_scan_periods:g})", component=self.who)
            counted = min(self.consecutive, scan + 1 - pol.grace_scans)
            if counted >= pol.max_consecutive:
                raise FaultError(f"{counted} consecutive overruns (limit {pol.max_consecutive})", component=self.who)
        return next_slot

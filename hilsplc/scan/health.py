"""Device warnings watched from the beat: counted, logged (rate-limited), and faulted on a limit.

Devices report warnings with :meth:`hilsplc.Device.warn` (a corrupt frame, a retry, a bus
error) from their per-scan calls; that only counts them. About once a second the executive
calls :meth:`WarningWatch.check`, which logs each device's new warnings (at most one line per
device every :data:`LOG_INTERVAL` seconds, with the number suppressed) and faults the run
when a device's ``max_warnings`` limit is exceeded: more than ``per_scan`` warnings per scan
over the last ``window`` seconds of station time.
"""
from __future__ import annotations

import collections
import logging
import sys
from collections.abc import Sequence
from typing import Any

from hilsplc.contract.component import Device
from hilsplc.contract.logs import RateLimitedLog
from hilsplc.errors import FaultError
from hilsplc.station.instances import WarningLimit

LOG_INTERVAL = 10.0
"""Seconds of wall time between two warning lines of one device in the log."""


class WarningWatch:
    """The warnings of a station's devices (see the module docstring)."""

    def __init__(self, devices: Sequence[Device], limits: dict[str, WarningLimit]):
        self.devices = list(devices)
        self.limits = limits
        self.log = RateLimitedLog(logging.getLogger("hilsplc.devices"), LOG_INTERVAL)
        self._seen = {d.name: 0 for d in self.devices}
        self._history: dict[str, collections.deque[tuple[float, int, int]]] = {
            name: collections.deque() for name in limits}
        self.scans_of: Any = None
        """A multi-task run's ``scans_of(device)``: each device's scans in its own task (None: ``check``'s)."""

    def check(self, t: float, scans: int) -> None:
        """Log new warnings; raise FaultError for a device over its limit (``t``: station time)."""
        for dev in self.devices:
            n = dev.warning_count
            new = n - self._seen[dev.name]
            if new:
                self._seen[dev.name] = n
                kinds = ", ".join(f"{k} {c}" for k, c in sorted(dev.warning_counts.items()))
                last = "; ".join(f"{k}: {v}" for k, v in sorted(getattr(dev, "last_warning", {}).items()))
                self.log.warning(dev.name, "device %r: %d new warnings, %d in all (%s)%s", dev.name, new, n, kinds,
                                 f"; last: {last}" if last else "")
            limit = self.limits.get(dev.name)
            if limit is None:
                continue
            hist = self._history[dev.name]
            if self.scans_of is not None:  # per scan of the device's own task
                scans = self.scans_of(dev.name)
            hist.append((t, scans, n))
            while len(hist) > 1 and t - hist[1][0] >= limit.window:
                hist.popleft()
            t0, scans0, n0 = hist[0]
            if scans > scans0 and (n - n0) / (scans - scans0) > limit.per_scan:
                raise FaultError(f"{n - n0} warnings in {scans - scans0} scans over the last {t - t0:g} s "
                                 f"(max_warnings: {limit.per_scan:g} per scan over {limit.window:g} s)",
                                 component=f"devices.{dev.name}")

    def summary(self) -> dict[str, dict[str, int]]:
        """Per device with warnings: the count of each kind."""
        return {d.name: dict(d.warning_counts) for d in self.devices if d.warning_count}


def beat_slots(period: float, interval: float, notifier: Any, virtual: bool) -> tuple[int, str | None]:
    """Scan slots between two beats (status, watchdog, record health) of a real-time run: every
    ``interval`` seconds, or half of systemd's WatchdogSec when shorter (sys.maxsize for a virtual run,
    which beats on wall time); and a warning when the period is longer than half of WatchdogSec."""
    warning = None
    if notifier is not None and notifier.watchdog_interval:
        interval = min(interval, notifier.watchdog_interval)
        if period > notifier.watchdog_interval:
            warning = (f"the scan period {period:g} s is longer than half of WatchdogSec "
                       f"({notifier.watchdog_interval:g} s): systemd may kill a healthy run")
    if virtual:
        return sys.maxsize, warning
    return max(1, int(interval / period)), warning

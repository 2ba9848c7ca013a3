"""The clocks and the real-time options."""
from __future__ import annotations

import os

import pytest

from hilsplc.contract.clock import RealtimeClock, VirtualClock
from hilsplc.scan.scheduler import apply_realtime
from hilsplc.station.spec import RealtimeOptions


def test_virtual_clock_jumps_and_advances():
    c = VirtualClock()
    c.sleep_until(1.5)
    assert c.now() == 1.5
    c.sleep_until(1.0)  # never goes back
    assert c.now() == 1.5
    c.advance(0.25)
    assert c.now() == 1.75
    with pytest.raises(ValueError):
        c.advance(-1)


def test_realtime_clock_wakes_at_or_after_the_deadline():
    for spin in (0.0, 0.0005):
        c = RealtimeClock(spin=spin)
        for _ in range(20):
            deadline = c.now() + 0.002
            c.sleep_until(deadline)
            assert c.now() >= deadline


def test_realtime_options_warn_when_not_allowed(monkeypatch):
    def refuse(*a):
        raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(os, "sched_setaffinity", refuse)
    warnings = apply_realtime(RealtimeOptions(fifo_priority=50, cpus=(1,), timer_slack=False))
    assert any("cannot switch to SCHED_FIFO priority 50" in w and "LimitRTPRIO" in w for w in warnings)
    assert any("cannot set CPU affinity to [1]" in w for w in warnings)

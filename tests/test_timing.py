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
    for c in (RealtimeClock(spin=0.0), RealtimeClock(spin=0.0005), RealtimeClock(spin=None, period=0.002)):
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


def test_the_learned_margin_covers_the_oversleeps_it_saw_within_its_bound(monkeypatch):
    """The margin is the 99.5 % quantile of the last oversleeps plus the guard, at most min(0.3 period, 2 ms);
    it starts at the bound. The oversleeps are made up here (time.sleep patched): no timing is asserted."""
    import itertools

    from hilsplc.contract import clock as clock_mod

    t = [0.0]

    def monotonic():  # each look at the clock takes 1 us (so that the spin ends)
        t[0] += 1e-6
        return t[0]

    monkeypatch.setattr(clock_mod, "_monotonic", monotonic)
    oversleeps = itertools.cycle([10e-6] * 99 + [400e-6])  # one sleep in a hundred 0.4 ms late

    def sleep(dt):
        t[0] += dt + next(oversleeps)

    monkeypatch.setattr(clock_mod, "_sleep", sleep)
    c = RealtimeClock(spin=None, period=0.01)
    assert c.learned and c.spin == c.bound == 2e-3 and c.floor == pytest.approx(1e-4)  # 2 ms: 0.3 * 10 ms is more
    for k in range(1, 400):
        c.sleep_until(k * 0.01)
        assert t[0] >= k * 0.01
    # 2 or 3 of the last 256 were 0.4 ms late: the margin covers the largest of them
    assert c.spin == pytest.approx(400e-6 + clock_mod.MARGIN_GUARD, abs=5e-6)
    assert c.facts()["learned"] and c.facts()["max_us"] == pytest.approx(420.0, abs=5)
    assert RealtimeClock(spin=None, period=0.001).bound == pytest.approx(0.3e-3)  # 30 % of 1 ms
    assert RealtimeClock(spin=None, period=0.1).floor == pytest.approx(1e-3)  # 1 % of 100 ms
    fixed = RealtimeClock(spin=0.25e-3)
    assert not fixed.learned and fixed.spin == 0.25e-3 and fixed.facts()["margin_us"] == 250.0
    with pytest.raises(ValueError):
        RealtimeClock(spin=None)  # learning needs the period

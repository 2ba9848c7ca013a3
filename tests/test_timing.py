"""Timing statistics and the real-time options."""
from __future__ import annotations

import os
import random

import numpy as np
import pytest

from hilsplc.clock import RealtimeClock, VirtualClock
from hilsplc.executive import apply_realtime
from hilsplc.station import RealtimeOptions
from hilsplc.timing import Stat


def test_percentiles_within_one_bucket():
    rng = random.Random(3)
    xs = [rng.lognormvariate(-9, 1.2) for _ in range(20000)]  # ~100 us, long tail
    st = Stat()
    for x in xs:
        st.add(x)
    for q in (0.5, 0.99):
        exact = float(np.quantile(xs, q))
        got = st.percentile(q)
        assert exact <= got <= exact * 1.0625 + 1e-12, (q, exact, got)
    assert st.max == max(xs) and st.count == len(xs)
    assert st.total == pytest.approx(sum(xs))
    assert st.summary()["max"] == round(max(xs) * 1e6, 3)


def test_zero_empty_and_extremes():
    st = Stat()
    assert st.summary() == {"count": 0}
    for _ in range(10):
        st.add(0.0)
    assert st.percentile(0.99) == 0.0
    st.add(-1e-6)   # a clock that steps back: counted as 0
    st.add(5000.0)  # beyond the histogram: the overflow bucket reads as the max
    assert st.count == 12 and st.percentile(1.0) == 5000.0
    for x in (3e-11, 1.0, 4095.9):  # the edges of the histogram's range
        one = Stat()
        one.add(x)
        assert x <= one.percentile(0.5) <= x * 1.0625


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

"""Timing statistics and the real-time options."""
from __future__ import annotations

import os
import random

import numpy as np
import pytest

from hilsplc.clock import RealtimeClock, VirtualClock
from hilsplc.scheduler import apply_realtime
from hilsplc.station import RealtimeOptions
from hilsplc.timing import Stat


def test_percentiles_within_one_bucket():
    rng = random.Random(3)
    xs = [int(rng.lognormvariate(9, 1.2)) for _ in range(20000)]  # ~10 us in ns, long tail
    st = Stat()
    for x in xs:
        st.add(x)
    for q in (0.5, 0.99):
        exact = float(np.quantile(xs, q, method="inverted_cdf"))
        got = st.percentile(q)
        assert exact <= got <= exact * 1.0625 + 1, (q, exact, got)
    assert st.max == max(xs) and st.count == len(xs) and st.total == sum(xs)
    assert st.summary()["max"] == round(max(xs) / 1e3, 3)  # microseconds


def test_zero_small_negative_and_huge():
    st = Stat()
    assert st.summary() == {"count": 0}
    for _ in range(10):
        st.add(0)
    assert st.percentile(0.99) == 0.0
    st.add(-5)          # a clock that steps back: counted as 0
    st.add(7)           # below 16 ns each nanosecond has its own bucket
    st.add(3600 * 10**9)  # an hour
    assert st.count == 13
    assert st.percentile(12 / 13) == 7.0
    assert st.percentile(1.0) == 3600 * 10**9
    for x in (16, 17, 31, 32, 1000, 10**12):
        one = Stat()
        one.add(x)
        assert x <= one.percentile(0.5) <= x * 1.0625, x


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

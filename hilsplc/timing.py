"""Timing statistics of a run, cheap enough for the scan path.

:class:`Stat` takes integer nanoseconds (``time.perf_counter_ns`` differences) and keeps
the sum and the max exactly, and a histogram with 16 buckets per power of two (3.1 % to
6.25 % wide) from which p50 and p99 are read: the reported percentile is the upper edge
of its bucket, capped at the max, so it overstates by at most one bucket width (6.25 %);
below 16 ns every nanosecond has its own bucket. ``add()`` is integer arithmetic only (a
``bit_length``, a shift and a list increment, ~0.3 us), and memory is fixed whatever the
run's length. Negative values (a clock that stepped back) count as 0.
"""
from __future__ import annotations

import math
from typing import Any

_SUB = 16                 # buckets per octave (4 bits below the leading one)
_NB = 64 * _SUB + _SUB    # enough for any 64-bit nanosecond count


class Stat:
    """Running statistics of one timed quantity, in integer nanoseconds."""

    __slots__ = ("total", "max", "hist")

    def __init__(self) -> None:
        self.total = 0
        self.max = -1
        self.hist = [0] * _NB

    def add(self, ns: int) -> None:
        self.total += ns
        if ns > self.max:
            self.max = ns
        b = ns.bit_length()
        if b > 4:
            self.hist[(b << 4) | ((ns >> (b - 5)) & 15)] += 1
        else:
            self.hist[ns if ns > 0 else 0] += 1

    @property
    def count(self) -> int:
        return sum(self.hist)

    def percentile(self, q: float) -> float:
        """The q-quantile (0 < q <= 1) [ns], as the upper edge of its bucket, capped at max."""
        count = self.count
        if not count:
            return math.nan
        rank = q * count
        seen = 0
        for i, n in enumerate(self.hist):
            seen += n
            if n and seen >= rank:
                if i < _SUB:
                    return float(i)
                b, sub = divmod(i, _SUB)
                return float(min((_SUB + 1 + sub) << (b - 5), self.max))
        return float(self.max)

    def summary(self, scale: float = 1e-3) -> dict[str, Any]:
        """count, mean, p50, p99, max, in units of ``1/scale`` ns (default microseconds)."""
        count = self.count
        if not count:
            return {"count": 0}
        r = lambda v: round(v * scale, 3)  # noqa: E731
        return {"count": count, "mean": r(self.total / count), "p50": r(self.percentile(0.5)),
                "p99": r(self.percentile(0.99)), "max": r(max(self.max, 0))}


class RunTiming:
    """Every timing statistic of one run; the executive fills it."""

    def __init__(self, device_names: list[str], block_names: list[str]):
        self.lateness = Stat()      # wake time - deadline
        self.period = Stat()        # wake-to-wake time of consecutive executed scans
        self.execution = Stat()     # whole scan: read + blocks + write + record
        self.read = Stat()
        self.blocks = Stat()
        self.write = Stat()
        self.record = Stat()
        self.device_read = {n: Stat() for n in device_names}
        self.device_write = {n: Stat() for n in device_names}
        self.block = {n: Stat() for n in block_names}
        self.overruns = 0
        self.skipped = 0
        self.longest_consecutive = 0

    def summary(self) -> dict[str, Any]:
        """JSON-ready statistics in microseconds."""
        return {
            "unit": "us",
            "lateness": self.lateness.summary(),
            "period": self.period.summary(),
            "execution": self.execution.summary(),
            "phases": {"read": self.read.summary(), "blocks": self.blocks.summary(),
                       "write": self.write.summary(), "record": self.record.summary()},
            "devices": {n: {"read": self.device_read[n].summary(), "write": self.device_write[n].summary()}
                        for n in self.device_read},
            "blocks": {n: s.summary() for n, s in self.block.items()},
            "overruns": self.overruns,
            "skipped_scans": self.skipped,
            "longest_consecutive_overruns": self.longest_consecutive,
        }

"""Timing statistics of a run, cheap enough for the scan path.

:class:`Stat` keeps the sum and the max exactly, and a histogram with 16
buckets per power of two (3.1 % to 6.25 % wide) from which p50 and p99 are read:
the reported percentile is the upper edge of its bucket, capped at the max, so it
overstates by at most one bucket width (6.25 %). ``add()`` costs a ``math.frexp`` and
a list increment, and memory is fixed whatever the run's length (the count is the
histogram's sum).
Values are seconds; zero, negative and sub-picosecond values read as 0.
"""
from __future__ import annotations

import math
from typing import Any

_SUB = 16            # buckets per octave
_EMIN = -34          # values below 2**-35 s (~29 ps) read as 0
_EMAX = 12           # values of 2**12 s (~68 min) and more land in the overflow bucket
_NB = (_EMAX - _EMIN + 1) * _SUB + 1   # bucket 0 (zero), then 16 per octave
_OFFSET = 1 - _EMIN * _SUB - _SUB      # index = e * 16 + int(m * 32) + _OFFSET for x = m * 2**e
_LOW = math.ldexp(1.0, _EMIN - 1)
_HIGH = math.ldexp(1.0, _EMAX)


class Stat:
    """Running statistics of one timed quantity [s]: sum, max and a log histogram."""

    __slots__ = ("total", "max", "hist")

    def __init__(self) -> None:
        self.total = 0.0
        self.max = -math.inf
        self.hist = [0] * (_NB + 1)  # the last one: overflow

    def add(self, x: float, _frexp: Any = math.frexp) -> None:
        self.total += x
        if x > self.max:
            self.max = x
        if _LOW < x < _HIGH:
            m, e = _frexp(x)
            self.hist[e * 16 + int(m * 32) + _OFFSET] += 1
        elif x >= _HIGH:
            self.hist[_NB] += 1
        else:
            self.hist[0] += 1

    @property
    def count(self) -> int:
        return sum(self.hist)

    def percentile(self, q: float) -> float:
        """The q-quantile (0 < q <= 1), as the upper edge of its bucket, capped at max."""
        count = self.count
        if not count:
            return math.nan
        rank = q * count
        seen = 0
        for i, n in enumerate(self.hist):
            seen += n
            if n and seen >= rank:
                if i == 0:
                    return 0.0 if self.max > 0 else self.max
                if i == _NB:
                    return self.max
                e, k = divmod(i - 1, _SUB)
                upper = math.ldexp(0.5 + (k + 1) / (2 * _SUB), e + _EMIN)
                return min(upper, self.max)
        return self.max

    def summary(self, scale: float = 1e6) -> dict[str, Any]:
        """count, mean, p50, p99, max, in units of ``1/scale`` s (default microseconds)."""
        count = self.count
        if not count:
            return {"count": 0}
        r = lambda v: round(v * scale, 3)  # noqa: E731
        return {"count": count, "mean": r(self.total / count), "p50": r(self.percentile(0.5)),
                "p99": r(self.percentile(0.99)), "max": r(self.max)}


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

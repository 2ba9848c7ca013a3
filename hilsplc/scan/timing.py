"""Timing statistics of a run, gathered off the scan path.

The scan loop only stores raw time stamps (see :class:`ScanStamps`); every ``CHUNK`` scans,
and at the end of the run, :meth:`RunTiming.fold` turns them into statistics with numpy.
Per scan that costs one ``perf_counter_ns()`` call and one array store per component.

:class:`Stat` keeps, in integer nanoseconds, the exact count, sum, min and max and, when
``histogram`` is on, an HDR-style histogram: every value below 128 ns has its own bucket,
and each power of two above is split into 128 buckets (at most 0.78 % wide). A percentile
is read as the middle of its bucket, clamped to [min, max], so it is within 0.4 % of an
exact order statistic of the values (the ``inverted_cdf`` quantile). Memory is fixed
whatever the run's length. Negative values (a clock that stepped back) count as 0.

Histograms are kept for the phases (lateness, period, execution, read, blocks, write,
record) always, and per device and per block only when the station asks
(``scan.timing: detailed``); otherwise those keep count, sum and max.

**Sampling.** The phases are stamped every scan. A component's own time needs a stamp after
each component (a ``perf_counter_ns()`` call, about 50 ns): by default (``scan.timing:
summary``) only every :data:`SAMPLE_EVERY`-th scan takes them (scan numbers 0, 16, 32, ...), so
the per-device and per-block figures are over those sampled scans (their ``count`` says how
many); ``scan.timing: detailed`` stamps every component in every scan. :class:`ScanStamps`
marks each row it holds as sampled or not; :meth:`RunTiming.fold` folds the phases of every
row and the components of the sampled ones.
"""
from __future__ import annotations

import math
from array import array
from collections.abc import Sequence
from typing import Any

import numpy as np

SUB_BITS = 7
"""log2 of the buckets per power of two (128: at most 1/128 = 0.78 % wide)."""
_SUB = 1 << SUB_BITS
NBUCKETS = (64 - SUB_BITS) * _SUB
"""Enough buckets for any non-negative 63-bit nanosecond count."""

CHUNK = 512
"""Scans between two folds of the raw stamps into the statistics."""
SAMPLE_EVERY = 16
"""With ``scan.timing: summary`` (the default), every this many scans stamp each component (a power of 2)."""


def bucket_of(ns: np.ndarray) -> np.ndarray:
    """The histogram bucket of each value of ``ns`` (int64, >= 0, < 2**53)."""
    bits = np.frexp(ns.astype(np.float64))[1].astype(np.int64)  # == bit_length for exact values
    shift = np.maximum(bits - (SUB_BITS + 1), 0)
    top = np.right_shift(ns, shift)  # the leading SUB_BITS + 1 bits: in [128, 255] above 127
    return np.where(ns < _SUB, ns, shift * _SUB + top)


def bucket_middle(index: int) -> float:
    """The middle of bucket ``index`` [ns] (the value itself below 128 ns)."""
    if index < _SUB:
        return float(index)
    q, r = divmod(index, _SUB)
    shift, top = q - 1, r + _SUB  # the bucket holds the integers [top << shift, (top + 1) << shift)
    return (top << shift) + ((1 << shift) - 1) / 2


class Stat:
    """Exact count, sum, min and max of a timed quantity [ns], and optionally its histogram."""

    __slots__ = ("count", "total", "min", "max", "hist")

    def __init__(self, histogram: bool = True) -> None:
        self.count = 0
        self.total = 0
        self.min = -1
        self.max = -1
        self.hist: np.ndarray | None = np.zeros(NBUCKETS, np.int64) if histogram else None

    def add_many(self, ns: np.ndarray) -> None:
        """Add an int64 array of values [ns] (negative values count as 0)."""
        if not ns.size:
            return
        ns = np.maximum(ns, 0)
        lo, hi = int(ns.min()), int(ns.max())
        self.min = lo if self.count == 0 else min(self.min, lo)
        self.max = max(self.max, hi)
        self.count += int(ns.size)
        self.total += int(ns.sum())
        if self.hist is not None:
            self.hist += np.bincount(bucket_of(ns), minlength=NBUCKETS)

    def add(self, ns: int) -> None:
        """Add one value (off the scan path: tests, benches)."""
        self.add_many(np.array([ns], np.int64))

    def percentile(self, q: float) -> float:
        """The q-quantile (0 < q <= 1) [ns]: the middle of its bucket, clamped to [min, max]."""
        if not self.count:
            return math.nan
        if self.hist is None:
            raise ValueError("this statistic keeps no histogram (scan.timing: detailed keeps one)")
        cum = np.cumsum(self.hist)
        index = int(np.searchsorted(cum, max(q * self.count, 1), side="left"))
        return float(min(max(bucket_middle(index), self.min), self.max))

    def summary(self, scale: float = 1e-3) -> dict[str, Any]:
        """count, mean, min, max (and p50, p99 with a histogram), in units of ``1/scale`` ns (default us)."""
        if not self.count:
            return {"count": 0}
        r = lambda v: round(v * scale, 3)  # noqa: E731  a one-line local shorthand
        out: dict[str, Any] = {"count": self.count, "mean": r(self.total / self.count)}
        if self.hist is not None:
            out["p50"] = r(self.percentile(0.5))
            out["p99"] = r(self.percentile(0.99))
        out["min"] = r(self.min)
        out["max"] = r(self.max)
        return out


class ScanStamps:
    """The raw per-scan record that the scan loop fills: ``CHUNK`` rows, written in place.

    Row ``i`` holds ``stamps[i * width : (i + 1) * width]``: ``perf_counter_ns()`` at the start
    of the scan and after each input device, block, output device, end-of-scan action and the
    record; and
    ``wake[i] - deadline[i]`` / ``wake[i]`` on the station clock [s]. A row whose
    ``sampled[i]`` is 0 holds only the phase columns (start, after the reads, after the
    blocks, after the writes and end-of-scan actions, after the record); the others are stale.
    """

    def __init__(self, n_in: int, n_blk: int, n_out: int, n_end: int = 0) -> None:
        self.width = 1 + n_in + n_blk + n_out + n_end + 1
        self.stamps = array("q", bytes(8 * self.width * CHUNK))
        self.late = array("d", bytes(8 * CHUNK))
        self.wake = array("d", bytes(8 * CHUNK))
        self.sampled = array("b", bytes(CHUNK))


class RunTiming:
    """Every timing statistic of one run; :meth:`fold` fills it from :class:`ScanStamps`."""

    def __init__(self, devices: Sequence[str], inputs: Sequence[str], blocks: Sequence[str],
                 outputs: Sequence[str], *, detailed: bool = False, ends: Sequence[str] = ()) -> None:
        self.devices = list(devices)
        self.inputs, self.block_names, self.outputs = list(inputs), list(blocks), list(outputs)
        self.detailed = detailed
        self.lateness = Stat()      # wake time - deadline
        self.period = Stat()        # wake-to-wake time of consecutive executed scans
        self.execution = Stat()     # whole scan: read + blocks + write + record
        self.read = Stat()
        self.blocks = Stat()
        self.write = Stat()
        self.record = Stat()
        self.device_read = {n: Stat(detailed) for n in self.inputs}
        self.device_write = {n: Stat(detailed) for n in self.outputs}
        self.ends = list(ends)
        self.device_end = {n: Stat(detailed) for n in self.ends}
        self.block = {n: Stat(detailed) for n in self.block_names}
        self.overruns = 0
        self.skipped = 0
        self.longest_consecutive = 0
        self._prev_wake: float | None = None

    def fold(self, buf: ScanStamps, rows: int) -> None:
        """Add the first ``rows`` complete scans of ``buf`` to the statistics."""
        if rows <= 0:
            return
        st = np.frombuffer(buf.stamps, np.int64, rows * buf.width).reshape(rows, buf.width)
        n_in, n_blk = len(self.inputs), len(self.block_names)
        a, b, c = n_in, n_in + n_blk, buf.width - 2  # stamp columns: end of read, blocks, write
        self.read.add_many(st[:, a] - st[:, 0])
        self.blocks.add_many(st[:, b] - st[:, a])
        self.write.add_many(st[:, c] - st[:, b])
        self.record.add_many(st[:, -1] - st[:, c])
        self.execution.add_many(st[:, -1] - st[:, 0])
        sampled = np.frombuffer(buf.sampled, np.int8, rows).astype(bool)
        d = np.diff(st[sampled], axis=1)  # the components' own times: the sampled rows
        for k, name in enumerate(self.inputs):
            self.device_read[name].add_many(d[:, k])
        for k, name in enumerate(self.block_names):
            self.block[name].add_many(d[:, a + k])
        for k, name in enumerate(self.outputs):
            self.device_write[name].add_many(d[:, b + k])
        for k, name in enumerate(self.ends):  # end-of-scan actions: part of the write phase
            self.device_end[name].add_many(d[:, b + len(self.outputs) + k])
        self.lateness.add_many(np.rint(np.frombuffer(buf.late, np.float64, rows) * 1e9).astype(np.int64))
        wake = np.frombuffer(buf.wake, np.float64, rows)
        if self._prev_wake is not None:
            wake = np.concatenate(([self._prev_wake], wake))
        self.period.add_many(np.rint(np.diff(wake) * 1e9).astype(np.int64))
        self._prev_wake = float(wake[-1])

    def summary(self) -> dict[str, Any]:
        """JSON-ready statistics in microseconds."""
        empty = {"count": 0}
        return {
            "unit": "us",
            "detailed": self.detailed,
            "lateness": self.lateness.summary(),
            "period": self.period.summary(),
            "execution": self.execution.summary(),
            "phases": {"read": self.read.summary(), "blocks": self.blocks.summary(),
                       "write": self.write.summary(), "record": self.record.summary()},
            "devices": {n: {"read": self.device_read[n].summary() if n in self.device_read else empty,
                            "write": self.device_write[n].summary() if n in self.device_write else empty,
                            **({"end_of_scan": self.device_end[n].summary()} if n in self.device_end else {})}
                        for n in self.devices},
            "blocks": {n: s.summary() for n, s in self.block.items()},
            "overruns": self.overruns,
            "skipped_scans": self.skipped,
            "longest_consecutive_overruns": self.longest_consecutive,
        }

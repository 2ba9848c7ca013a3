"""A ring of rows in shared memory between the scan thread and a writer process (CSV and MCAP records).

The scan thread's side costs one ``struct.pack_into`` a row: ``t``, the scan's number when the table is
decimated, then the row's values, as native float64, into the next slot; then the header's ``head``.
The writer process maps the same memfd (passed to it by number, :meth:`Ring.spec`). Its **drainer
thread** (:class:`Drainer`) copies the committed rows out of the ring into the process's own memory
every millisecond and advances ``tail`` (the slots are free again); its main thread formats and
writes them from there, and counts them in ``written`` (and ``end``, the file offset after its last
complete row, for a CSV table).

So the ring is small, 1 MiB (at least 256 rows: 2 MB at 1,000 signals), and can stay in the scan
thread's cache, where a ring of 64 MiB sends every row to memory last touched a lap earlier
(``bench/scale.py --ring-bytes``: at 1,000 signals the 64 MiB ring cost 0 to 10 us a scan more
than the 1 MiB one, from one moment of this shared machine to the next). The writer's slack is
its backlog, up to ``BACKLOG_BYTES``, not the ring: a disk that stalls the writes for seconds
stalls only the main thread (a blocking write releases the interpreter lock; the drainer goes on).

The memfd is a header of int64 words (``head``: rows committed, ``tail``: rows taken by the writer,
``end``, ``close``: the recorder asks the writer to finish, ``failed``, ``errno``, ``written``), a
message area (why the writer failed), then ``capacity`` rows. Its pages are made at open
(``MAP_POPULATE``): a first touch is a page fault of 2-10 us on a VM.

A scan thread that finds the ring full (the writer's backlog is full too, or the writer is stopped or
dead) raises :class:`~hilsplc.errors.RecordError` (nothing is overwritten); the reason comes from
``why_behind()`` (the writer's own failure if it has one).
"""
from __future__ import annotations

import mmap
import os
import struct
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from hilsplc.errors import RecordError

HEAD, TAIL, END, CLOSE, FAILED, ERRNO, WRITTEN = range(7)
HEADER_WORDS = 8
MESSAGE = 512
"""Bytes of the failure message area after the header words."""
DATA = HEADER_WORDS * 8 + MESSAGE
RING_BYTES = 1 << 20
"""What a ring takes (its capacity is what fits, between 256 and 65,536 rows)."""
BACKLOG_BYTES = 256 << 20
"""The most of a ring's rows that its writer process holds, taken and not yet written."""
DRAIN_IDLE = 0.001
"""Seconds the drainer sleeps when no ring had a row for it."""
MAP_FLAGS = mmap.MAP_SHARED | getattr(mmap, "MAP_POPULATE", 0)


def capacity_for(width: int) -> int:
    return max(256, min(65_536, RING_BYTES // (8 * width)))


def picker(columns: Sequence[int]) -> Callable[[list[float]], Sequence[float]]:
    """A function returning ``values[c] for c in columns`` as one sequence (one C call)."""
    from operator import itemgetter
    if len(columns) == 1:
        c = columns[0]
        return lambda values: (values[c],)
    return itemgetter(*columns)


class Ring:
    """The scan thread's side of one ring: ``width`` float64 a row. Raises RecordError when it cannot be made."""

    def __init__(self, width: int, *, end: int = 0, what: str = "the record's writer"):
        self.width = width
        self.capacity = capacity_for(width)
        size = DATA + 8 * width * self.capacity
        self.fd = os.memfd_create("hilsplc-ring", 0)
        try:
            os.ftruncate(self.fd, size)
            self.mm = mmap.mmap(self.fd, size, flags=MAP_FLAGS)
        except OSError as exc:  # a file size limit (RLIMIT_FSIZE) or no memory: say so
            os.close(self.fd)
            raise RecordError(f"{what}'s ring of {size} bytes ({self.capacity} rows) cannot be made: "
                              f"{exc.strerror or exc}") from None
        self.header = memoryview(self.mm)[:HEADER_WORDS * 8].cast("q")
        self.header[END] = end

    def behind(self, who: str) -> str:
        """Why the ring is full, when the writer process has not said."""
        return (f"the {who} writer process fell behind by {self.capacity} rows: its ring and its backlog (up to "
                f"{BACKLOG_BYTES >> 20} MiB) are full (the disk or the machine is too slow, or the process is stopped)")

    def spec(self) -> dict[str, int]:
        """What the writer process needs to map it (the memfd must be passed to it)."""
        return {"memfd": self.fd, "width": self.width, "capacity": self.capacity}

    def failure(self) -> str | None:
        """The writer's own reason when it marked the ring failed, else None."""
        if not self.header[FAILED]:
            return None
        return self.mm[HEADER_WORDS * 8:DATA].rstrip(b"\0").decode("utf-8", "replace")

    def bind_row(self, values: list[float], why_behind: Callable[[], str], *, columns: Sequence[int] | None = None,
                 every: int = 1) -> Callable[[float], None]:
        """The scan thread's ``row(t)``: one pack of ``t`` (and every N-th scan's number) and the values."""
        header, mm, cap = self.header, self.mm, self.capacity
        pack = struct.Struct(f"{self.width}d").pack_into
        stride = 8 * self.width
        whole = columns is None
        pick: Callable[[list[float]], Sequence[float]] = (lambda v: v) if whole else picker(columns or ())
        n = tail = calls = 0  # rows pushed, the writer's tail as last read, calls (scans) so far

        def behind() -> None:
            raise RecordError(why_behind())

        def row(t: float) -> None:  # every scan's row, the whole image
            nonlocal n, tail
            if n - tail >= cap:
                tail = header[TAIL]
                if n - tail >= cap:
                    behind()
            pack(mm, DATA + (n % cap) * stride, t, *values)
            n += 1
            header[HEAD] = n

        def some_row(t: float) -> None:  # every scan's row, some columns
            nonlocal n, tail
            if n - tail >= cap:
                tail = header[TAIL]
                if n - tail >= cap:
                    behind()
            pack(mm, DATA + (n % cap) * stride, t, *pick(values))
            n += 1
            header[HEAD] = n

        def every_row(t: float) -> None:  # every N-th scan's row, with its number
            nonlocal n, tail, calls
            c = calls
            calls = c + 1
            if c % every:
                return
            if n - tail >= cap:
                tail = header[TAIL]
                if n - tail >= cap:
                    behind()
            pack(mm, DATA + (n % cap) * stride, t, c, *pick(values))
            n += 1
            header[HEAD] = n

        return every_row if every > 1 else row if whole else some_row

    def close(self) -> None:
        self.header.release()
        self.mm.close()
        os.close(self.fd)


class RingReader:
    """The writer process's side of a ring made by :class:`Ring` (``spec`` from :meth:`Ring.spec`).

    :meth:`drain` (the drainer thread's) moves committed rows into a backlog; :meth:`rows` and
    :meth:`done` (the main thread's) take rows from the backlog and count them written.
    """

    def __init__(self, spec: dict[str, Any], backlog_bytes: int | None = None):
        self.width, self.capacity = int(spec["width"]), int(spec["capacity"])
        self.mm = mmap.mmap(int(spec["memfd"]), DATA + 8 * self.width * self.capacity, flags=MAP_FLAGS)
        self.header = memoryview(self.mm)[:HEADER_WORDS * 8].cast("q")
        self._row = struct.Struct(f"{self.width}d")
        self._backlog: deque[bytes] = deque()
        self._held = 0  # bytes in the backlog
        self._limit = BACKLOG_BYTES if backlog_bytes is None else backlog_bytes
        self._lock = threading.Lock()

    def drain(self) -> int:
        """Copy the committed rows (as many as the backlog may hold) out of the ring; free their slots.
        Returns the rows moved. Nothing moves from a failed ring."""
        header = self.header
        if header[FAILED]:
            return 0
        tail = int(header[TAIL])
        stride = 8 * self.width
        n = min(int(header[HEAD]) - tail, max(0, (self._limit - self._held) // stride))
        if n <= 0:
            return 0
        first = tail % self.capacity
        k = min(n, self.capacity - first)  # up to the ring's end, then from its start
        data = self.mm[DATA + first * stride:DATA + (first + k) * stride]
        if k < n:
            data += self.mm[DATA:DATA + (n - k) * stride]
        with self._lock:
            self._backlog.append(data)
            self._held += len(data)
        header[TAIL] = tail + n
        return n

    def pending(self) -> int:
        """Rows committed and not yet written (in the backlog or still in the ring)."""
        return int(self.header[HEAD] - self.header[WRITTEN])

    def rows(self, most: int) -> tuple[int, Iterator[tuple[float, ...]]]:
        """Whole blocks of the backlog, about ``most`` rows or fewer (at least one block when there is
        one): their count and the rows."""
        out: list[bytes] = []
        n = 0
        stride = 8 * self.width
        with self._lock:
            while self._backlog and (not out or n + len(self._backlog[0]) // stride <= most):
                block = self._backlog.popleft()
                self._held -= len(block)
                out.append(block)
                n += len(block) // stride
        it = self._row.iter_unpack
        return n, (row for block in out for row in it(block))

    def done(self, n: int) -> None:
        """``n`` more rows are written (to the file: ``written`` counts them)."""
        self.header[WRITTEN] = self.header[WRITTEN] + n

    def fail(self, message: str, errno_: int = 0) -> None:
        """Mark the ring failed, with the reason the scan thread's side reports."""
        msg = message.encode("utf-8", "replace")[:MESSAGE - 1]
        self.mm[HEADER_WORDS * 8:HEADER_WORDS * 8 + len(msg)] = msg
        self.header[ERRNO] = errno_
        self.header[FAILED] = 1


class Drainer:
    """The writer process's thread that drains its rings every ``DRAIN_IDLE`` s (a daemon thread: it
    ends with the process). The process's switch interval is set to 1 ms, so that the main thread's
    formatting holds the interpreter lock from it no longer than that at a time."""

    def __init__(self, rings: Sequence[RingReader]):
        import sys
        sys.setswitchinterval(0.001)
        self.rings = list(rings)
        self._thread = threading.Thread(target=self._loop, name="hilsplc-drain", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        rings = self.rings
        while True:
            if not sum(r.drain() for r in rings):
                time.sleep(DRAIN_IDLE)

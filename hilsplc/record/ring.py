"""A ring of rows in shared memory between the scan thread and a writer process (CSV and MCAP records).

The scan thread's side costs one ``struct.pack_into`` a row: ``t``, the scan's number when the table is
decimated, then the row's values, as native float64, into the next slot; then the header's ``head``.
The writer process maps the same memfd (passed to it by number, :meth:`Ring.spec`), reads the rows
from ``tail`` up to ``head``, and advances ``tail`` (and ``end``, the file offset after its last
complete row, for a CSV table) once they are written.

The memfd is a header of int64 words (``head``: rows committed, ``tail``: rows written, ``end``,
``close``: the recorder asks the writer to finish, ``failed``, ``errno``), a message area (why the
writer failed), then ``capacity`` rows. Its pages are made at open (``MAP_POPULATE``): a first touch
is a page fault of 2-10 us on a VM, about two a row at 1,000 signals, for the whole first lap.

A scan thread that finds the writer a whole ring behind raises :class:`~hilsplc.errors.RecordError`
(nothing is overwritten); the reason comes from ``why_behind()`` (the writer's own failure if it has
one).
"""
from __future__ import annotations

import mmap
import os
import struct
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from hilsplc.errors import RecordError

HEAD, TAIL, END, CLOSE, FAILED, ERRNO = range(6)
HEADER_WORDS = 8
MESSAGE = 512
"""Bytes of the failure message area after the header words."""
DATA = HEADER_WORDS * 8 + MESSAGE
RING_BYTES = 64 << 20
"""The most a ring takes (its capacity is what fits, between 1,024 and 65,536 rows)."""
MAP_FLAGS = mmap.MAP_SHARED | getattr(mmap, "MAP_POPULATE", 0)


def capacity_for(width: int) -> int:
    return max(1024, min(65_536, RING_BYTES // (8 * width)))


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
    """The writer process's side of a ring made by :class:`Ring` (``spec`` from :meth:`Ring.spec`)."""

    def __init__(self, spec: dict[str, Any]):
        self.width, self.capacity = int(spec["width"]), int(spec["capacity"])
        self.mm = mmap.mmap(int(spec["memfd"]), DATA + 8 * self.width * self.capacity, flags=MAP_FLAGS)
        self.header = memoryview(self.mm)[:HEADER_WORDS * 8].cast("q")
        self._unpack = struct.Struct(f"{self.width}d").unpack_from

    def pending(self) -> int:
        """Rows committed and not yet written."""
        return int(self.header[HEAD] - self.header[TAIL])

    def rows(self, most: int) -> tuple[int, Iterator[tuple[float, ...]]]:
        """Up to ``most`` rows from ``tail``: their count and the rows (valid until :meth:`done`)."""
        tail = int(self.header[TAIL])
        n = min(int(self.header[HEAD]) - tail, most)
        unpack, mm, cap, stride = self._unpack, self.mm, self.capacity, 8 * self.width
        return n, (unpack(mm, DATA + (k % cap) * stride) for k in range(tail, tail + n))

    def done(self, n: int) -> None:
        """``n`` more rows are written: the scan thread may reuse their slots."""
        self.header[TAIL] = self.header[TAIL] + n

    def fail(self, message: str, errno_: int = 0) -> None:
        """Mark the ring failed, with the reason the scan thread's side reports."""
        msg = message.encode("utf-8", "replace")[:MESSAGE - 1]
        self.mm[HEADER_WORDS * 8:HEADER_WORDS * 8 + len(msg)] = msg
        self.header[ERRNO] = errno_
        self.header[FAILED] = 1

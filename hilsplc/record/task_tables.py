"""The record's tables of a multi-task run: one CSV file per task other than the default one.

A station with ``tasks:`` (:mod:`hilsplc.station.tasks`) records one table per task: the
default task's is ``scan.csv`` (so every tool that reads a run reads the HILS loop as before),
each other task's is ``scan.TASK.csv``. A table's columns are ``t[s]`` (the task's scan time),
then the signals the task's components write, then the signals they read from other tasks (the
values the task's scan saw), in image order within each group. Rows are written as
``scan.csv``'s are (:mod:`hilsplc.record.recorder`): one ``pwrite`` per row, ``repr`` floats, a
row that cannot be written whole cut back to the last complete one, and the file cut back to it
again at close.
"""
from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NoReturn

from hilsplc.errors import RecordError
from hilsplc.record.files import file_id, why, write_all
from hilsplc.record.ring import picker


def table_name(task: str) -> str:
    """The file of task ``task``'s table (not the default task's, which is ``scan.csv``)."""
    return f"scan.{task}.csv"


SCAN_COLUMN = "scan[1]"
"""The column after ``t`` of a decimated table (``record.every`` > 1): the scan's number, from 0."""


def csv_row(fd: int, values: list[float], columns: Sequence[int] | None, every: int,
            end: Callable[[], int], wrote: Callable[[int], None],
            failed: Callable[[bytes, int, int, OSError | None], None]) -> Callable[[float], None]:
    """The per-scan ``row(t)`` of a CSV table on ``fd``: ``t``, then the ``columns`` of ``values`` (all of them when
    None), one ``pwrite`` at ``end()``, then ``wrote(new end)``; a short or failed write goes to ``failed(data,
    written, offset, exc)`` (which writes the rest or raises). With ``every`` > 1, only every ``every``-th call
    writes, with the call's number (the scan's, from 0) after ``t``."""
    pwrite, join, fr = os.pwrite, ",".join, float.__repr__  # a value that is not a float fails, never malformed
    pick = None if columns is None else picker(columns)
    k = 0

    def row(t: float) -> None:
        nonlocal k
        n = k
        k = n + 1
        if n % every:
            return
        cells = join(map(fr, values if pick is None else pick(values)))
        data = (f"{t!r},{n},{cells}\n" if every > 1 else f"{t!r},{cells}\n").encode()
        off = end()
        try:
            written = pwrite(fd, data, off)
        except OSError as exc:
            failed(data, 0, off, exc)
            raise AssertionError("unreachable: failed() raises") from None
        if written != len(data):
            failed(data, written, off, None)
        wrote(off + len(data))

    return row


class CsvTable:
    """One CSV file of the run directory whose rows are ``t`` and some columns of the image."""

    def __init__(self, dirfd: int, run_dir: Path, name: str, header: Sequence[str], columns: Sequence[int],
                 values: list[float], fail: Callable[[str], None], every: int = 1):
        self.dirfd, self.name, self.path = dirfd, name, run_dir / name
        self.header = header
        self.columns = list(columns)
        self.values = values
        self._fail = fail
        self.every = every
        """Record every N-th scan (with the scan's number after ``t`` when N > 1)."""
        self.fd = -1
        self.end = 0
        self.id: tuple[int, int] | None = None

    def create(self) -> None:
        """Create the file (it must not exist) with its header line; raises OSError."""
        data = (",".join(["t[s]", *([SCAN_COLUMN] if self.every > 1 else []), *self.header]) + "\n").encode("ascii")
        fd = os.open(self.name, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644, dir_fd=self.dirfd)
        try:
            write_all(fd, data, 0)
        except BaseException:
            os.close(fd)
            raise
        self.fd, self.end, self.id = fd, len(data), file_id(os.fstat(fd))

    def bind_row(self) -> Callable[[float], None]:
        """The per-scan ``row(t)`` of this table."""
        return csv_row(self.fd, self.values, self.columns, self.every, lambda: self.end,
                       self._wrote, self._short)

    def _wrote(self, end: int) -> None:
        self.end = end

    def _short(self, data: bytes, written: int, off: int, exc: OSError | None) -> None:
        if exc is not None:
            self._row_failed(exc)
        try:
            write_all(self.fd, data[written:], off + written)
        except OSError as exc2:
            self._row_failed(exc2)

    def _row_failed(self, exc: OSError) -> NoReturn:
        reason = f"{self.path}: {why(exc)}"
        try:
            os.ftruncate(self.fd, self.end)
        except OSError as cut:
            reason += f" (and it could not be cut back to its last complete row: {why(cut)})"
        self._fail(reason)
        raise RecordError(reason) from None

    def fsync(self) -> None:
        if self.fd >= 0:
            os.fsync(self.fd)

    def check(self) -> str | None:
        """None while the file is the one created, in the run directory; else what became of it."""
        if self.fd < 0 or self.id is None:
            return None
        if os.fstat(self.fd).st_nlink == 0:
            return f"{self.path} was deleted"
        try:
            if file_id(os.stat(self.name, dir_fd=self.dirfd)) != self.id:
                return f"{self.path} was replaced by another file"
        except FileNotFoundError:
            return f"{self.path} was moved away"
        return None

    def finish(self, durable: bool) -> list[str]:
        """Cut the file back to its last complete row, fsync (when ``durable``) and close it; the problems."""
        fd, self.fd = self.fd, -1
        if fd < 0:
            return []
        try:
            if os.fstat(fd).st_size != self.end:
                os.ftruncate(fd, self.end)
            if durable:
                os.fsync(fd)
        except OSError as exc:
            return [f"{self.path}: {why(exc)}"]
        finally:
            os.close(fd)
        return []

    def abort(self) -> None:
        """Close and remove the file (a failed open of the record)."""
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1
        try:
            os.unlink(self.name, dir_fd=self.dirfd)
        except OSError:
            pass


__all__ = ["SCAN_COLUMN", "CsvTable", "csv_row", "picker", "table_name"]

"""Run records: one directory per run, and what becomes of it when the disk or the directory fails.

``scan.csv``
    one row per executed scan: ``t[s]`` then every signal of the process image (header
    ``name[unit]``), floats written with ``repr`` (shortest exact form). Each row is one ``pwrite``,
    so a killed process loses no completed scan (``csv_writer="process"``: the rows are formatted and
    written by :mod:`hilsplc.record.csv_process`); ``fsync`` runs every ``fsync_interval`` seconds in a
    background thread. A row that cannot be written whole (a full disk) is cut back to the last
    complete one at once, and the file again at close: ``scan.csv`` never ends in a partial row.
``summary.json``
    written when the run starts (``"ended": null``, blank-padded to ``SUMMARY_RESERVE`` bytes) and
    replaced atomically when it ends (temporary file, fsync, rename, fsync of the directory; the
    temporary file is removed when any step fails). On a full disk (ENOSPC, EDQUOT) the final summary
    is written over the first one in place instead. It holds the station, its hash, start time,
    versions, duration, scan counts, timing statistics, how the run ended and any fault.
``station.yaml``
    a byte-for-byte copy of the station file (``--set`` overrides are in the summary).
``scan.mcap``
    with ``format`` ``"mcap"`` or ``"both"`` (``record.format``): the same rows in MCAP, written
    by :class:`hilsplc.record.mcap_file.McapSink` off the scan path (see that module); ``"mcap"``
    writes no ``scan.csv``.

Every file is reached through a descriptor kept open on the run directory, so a
directory renamed away mid-run still gets its rows and its final summary, in its new
place; a deleted one cannot, and :meth:`Recorder.health` and :meth:`Recorder.close` say so.
"""
from __future__ import annotations

import errno
import logging
import os
import threading
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, NoReturn

from hilsplc.errors import RecordError
from hilsplc.record.csv_process import CsvWriterProcess, TableSpec
from hilsplc.record.files import encode_summary as _encode
from hilsplc.record.files import file_id as _id
from hilsplc.record.files import make_dirs as _make_dirs
from hilsplc.record.files import why as _why
from hilsplc.record.files import write_all as _write_all
from hilsplc.record.mcap_file import MCAP_FILE, THREAD_JOIN, McapSink, mcap_tables, stop_thread
from hilsplc.record.task_tables import SCAN_COLUMN, CsvTable, csv_row, table_name
from hilsplc.station.image import ProcessImage
from hilsplc.station.spec import RECORD_FORMATS

log = logging.getLogger("hilsplc")

SCAN_CSV = "scan.csv"
SUMMARY = "summary.json"
SUMMARY_TMP = "summary.json.tmp"
STATION_COPY = "station.yaml"
SUMMARY_RESERVE = 64 * 1024
"""Bytes the first summary.json takes (blank-padded): the final summary can overwrite it on a full disk."""


class Recorder:
    """Writes one run directory (see the module docstring). The interface the executive uses:

    ``open(summary)``
        creates the directory (and missing parents), writes ``station.yaml``, the first
        summary and the header of ``scan.csv``, and starts the fsync thread. On any
        failure (an unwritable ``--out``, a file where the directory should be, a full
        disk, a directory that is not empty) it raises :class:`~hilsplc.errors.RecordError`
        saying which path and why, after removing every file and directory it created.
    ``bind_row()`` -> ``row(t)``
        the per-scan call: appends the process image as one CSV line (and, with ``format``
        ``mcap`` or ``both``, queues it for ``scan.mcap``: no formatting on the scan path). When the line cannot
        be written whole it cuts ``scan.csv`` back to its last complete row and raises
        ``RecordError("<dir>/scan.csv: No space left on device")`` (never a bare OSError);
        :meth:`health` then returns that reason too.
    ``health()`` -> ``str | None``
        None while the record is fine, else why not: the run directory or ``scan.csv``
        was deleted, moved away or replaced, or a write or the fsync thread failed. The
        first reason is kept and returned from then on. It costs two ``fstat`` and two
        ``stat`` calls (a few microseconds): for a rare branch of the scan loop, about
        once per second; the run should then fault with component ``record``.
    ``close(summary)`` -> ``list[str]``
        stops the fsync thread, cuts ``scan.csv`` back to its last complete row, fsyncs
        and closes it, and writes the final summary wherever the directory now is. Never
        raises for an OSError: it returns the problems (also kept in ``problems``, and
        logged one line each), e.g. ``"run directory /x/y was deleted"`` and
        ``"summary.json not written: ..."``. When there are problems the summary it
        writes lists them in ``record_problems``, and a run that had not faulted is
        written as a fault of component ``record`` (exit code 3): a summary never claims
        a clean run whose record was damaged. An empty list means every scan and the
        summary are on disk. Idempotent: a second call writes nothing.
    """

    def __init__(self, out_dir: Path, image: ProcessImage, *, station_text: str, fsync_interval: float = 1.0,
                 format: str = "csv", durable: bool = True, columns: Sequence[int] | None = None,
                 tables: Mapping[str, Sequence[int]] | None = None, every: int = 1,
                 task_every: Mapping[str, int] | None = None, csv_writer: str = "scan"):
        if format not in RECORD_FORMATS:
            raise ValueError(f"record format must be one of {', '.join(RECORD_FORMATS)}, got {format!r}")
        self.dir = Path(out_dir)
        self.format = format
        self.mcap: McapSink | None = None
        self.start_ns: int | None = None
        """The MCAP writer while the record is open with format ``mcap`` or ``both``, else None."""
        self.image = image
        self.station_text = station_text
        self.fsync_interval = fsync_interval
        self.durable = durable
        """False: no fsync at all, not even of the summary and at close (batch runs of a simulation,
        which a sweep reruns or resumes: a host crash may lose them, a killed process does not)."""
        self.columns = None if columns is None else list(columns)
        """The image slots ``scan.csv`` holds (None: all): a multi-task run's default task's table."""
        self.every = every
        """``scan.csv`` records every N-th scan (``record.every``; with the scan's number after ``t`` when N > 1)."""
        self._task_every = dict(task_every or {})
        self.csv_writer = csv_writer  # scan: rows formatted on the scan thread; process: hilsplc.record.csv_process
        self._proc: CsvWriterProcess | None = None
        self.task_tables: dict[str, CsvTable] = {}
        self._table_columns = dict(tables or {})
        """The other tasks' tables (:mod:`hilsplc.record.task_tables`), made by :meth:`open`."""
        self.problems: list[str] = []
        """What went wrong with the record (filled by :meth:`close`); empty when nothing did."""
        self._dirfd = -1
        self._fd = -1                     # scan.csv
        self._ids: tuple[tuple[int, int], tuple[int, int] | None] | None = None  # (dev, ino) of the dir, scan.csv
        self._end = 0                     # byte offset after the last complete row of scan.csv
        self._reason: str | None = None   # the first reason the record is no longer fine (see health())
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._opened = False  # the directory is ours: close() may write the final summary

    @property
    def csv_path(self) -> Path:
        return self.dir / SCAN_CSV

    # ---- open ------------------------------------------------------------------------------
    def open(self, summary: dict[str, Any]) -> None:
        """Create the directory, write the station copy, the first summary and the header; see the class."""
        made_dirs: list[Path] = []
        made_files: list[str] = []
        try:
            made_dirs = _make_dirs(self.dir)
            self._dirfd = os.open(self.dir, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
            if os.listdir(self._dirfd):
                raise RecordError(f"run directory {self.dir} exists and is not empty (choose another --out)")
            made_files.append(STATION_COPY)
            self._create(STATION_COPY, self.station_text.encode("utf-8"))
            made_files.append(SUMMARY)
            self.write_summary(summary, reserve=SUMMARY_RESERVE)
            if self.format != "mcap":
                made_files.append(SCAN_CSV)
                names = self.image.header()
                names = names if self.columns is None else [names[c] for c in self.columns]
                header = (",".join(["t[s]"] + ([SCAN_COLUMN] if self.every > 1 else []) + names) + "\n").encode("ascii")
                self._fd = self._create(SCAN_CSV, header, keep_open=True)
                self._end = len(header)
                for task, cols in self._table_columns.items():
                    table = CsvTable(self._dirfd, self.dir, table_name(task), [self.image.header()[c] for c in cols],
                                     cols, self.image.values, self._fail, self._task_every.get(task, 1))
                    made_files.append(table.name)
                    table.create()
                    self.task_tables[task] = table
            if self.format != "csv":
                made_files.append(MCAP_FILE)
                flush = min(self.fsync_interval or 1.0, 1.0)  # whole chunks at least once a second
                self.mcap = McapSink(self._dirfd, self.dir, self.image, flush_interval=flush,
                                      fsync=self.fsync_interval > 0, on_fail=self._fail, tables=mcap_tables(
                                          self.columns, self.every, self._table_columns, self._task_every))
                self.mcap.open()
            if self.csv_writer == "process" and self._fd >= 0:  # the scan thread only copies the values
                self._proc = CsvWriterProcess(
                    [TableSpec(self._fd, self.columns, self.every, self._end),
                     *(TableSpec(tb.fd, tb.columns, tb.every, tb.end) for tb in self.task_tables.values())],
                    self.image.values, str(self.csv_path))
            self._ids = (_id(os.fstat(self._dirfd)), _id(os.fstat(self._fd)) if self._fd >= 0 else None)
        except (OSError, RecordError) as exc:
            left = self._undo(made_files, made_dirs)
            if isinstance(exc, RecordError):
                raise
            name = made_files[-1] if made_files else exc.filename and os.fsdecode(exc.filename)
            what = f"{name}: " if name and Path(name) != self.dir else ""
            raise RecordError(f"cannot write run directory {self.dir}: {what}{_why(exc)}{left}") from None
        self._opened = True
        if self.fsync_interval > 0 and self._fd >= 0:
            self._thread = threading.Thread(target=self._fsync_loop, name="hilsplc-fsync", daemon=True)
            self._thread.start()

    def _create(self, name: str, data: bytes, *, keep_open: bool = False) -> int:
        """Create ``name`` (it must not exist) in the run directory with ``data``; its fd if ``keep_open``."""
        fd = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644, dir_fd=self._dirfd)
        try:
            _write_all(fd, data, 0)
        except BaseException:
            os.close(fd)
            raise
        if keep_open:
            return fd
        os.close(fd)
        return -1

    def _undo(self, files: list[str], dirs: list[Path]) -> str:
        """Remove what a failed open() created; return "" or a note of what could not be removed."""
        left: list[str] = []
        if self.mcap is not None:
            self.mcap.abort()
            self.mcap = None
        if self._proc is not None:
            self._proc.abort()
            self._proc = None
        for table in self.task_tables.values():
            table.abort()
        self.task_tables.clear()
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
        if self._dirfd >= 0:
            for name in files + [SUMMARY_TMP]:
                try:
                    os.unlink(name, dir_fd=self._dirfd)
                except FileNotFoundError:
                    pass
                except OSError as exc:
                    left.append(f"{self.dir / name} ({_why(exc)})")
            os.close(self._dirfd)
            self._dirfd = -1
        for d in reversed(dirs):
            try:
                d.rmdir()
            except OSError as exc:
                left.append(f"{d} ({_why(exc)})")
        return f"; could not remove {', '.join(left)}" if left else ""

    def start(self, start_ns: int) -> None:
        """The UNIX time [ns] of the first scan's deadline (before the first row): the MCAP record's log
        times count from it."""
        self.start_ns = start_ns
        if self.mcap is not None:
            self.mcap.start(start_ns)

    def change(self, entry: Any) -> None:
        """An online change (:mod:`hilsplc.scan.online`), on the scan thread: queued for the MCAP record's
        ``changes`` topic (the summary's ``changes`` holds every change in any format)."""
        if self.mcap is not None:
            self.mcap.change(entry)

    # ---- the scan path ---------------------------------------------------------------------
    def bind_row(self, task: str | None = None) -> Callable[[float], None]:
        """Return the per-scan function ``row(t)``: the image as one CSV line, and/or one MCAP row queued;
        with ``task``, that task's table's (:mod:`hilsplc.record.task_tables`)."""
        assert self._dirfd >= 0, "open() first"
        k = 0 if task is None else 1 + list(self._table_columns).index(task)  # the writers' tables: scan.csv's first
        rows = [] if self._fd < 0 else [self._csv_row() if task is None else self._proc.row(k) if self._proc
                                        is not None else self.task_tables[task].bind_row()]
        if self.mcap is not None:
            rows.append(self.mcap.bind_row(k))
        if len(rows) == 1:
            return rows[0]
        csv_row, mcap_row = rows

        def row(t: float) -> None:
            csv_row(t)
            mcap_row(t)

        return row

    def _csv_row(self) -> Callable[[float], None]:
        if self._proc is not None:
            return self._proc.row(0)
        fd = self._fd
        pwrite = os.pwrite
        values = self.image.values
        join = ",".join
        fr = float.__repr__  # a value that is not a float is an error here, never a malformed row
        if self.every > 1 or self.columns is not None:  # decimated (with the scan's number), or some columns
            return csv_row(fd, values, self.columns, self.every,
                           lambda: self._end, self._wrote, self._short)

        def row(t: float) -> None:
            data = f"{t!r},{join(map(fr, values))}\n".encode()
            end = self._end
            try:
                n = pwrite(fd, data, end)
            except OSError as exc:
                self._row_failed(exc)
            if n != len(data):
                self._rest_of_row(data, n, end)
            self._end = end + len(data)

        return row

    def _wrote(self, end: int) -> None:
        self._end = end

    def _short(self, data: bytes, written: int, off: int, exc: OSError | None) -> None:
        if exc is not None:
            self._row_failed(exc)
        self._rest_of_row(data, written, off)

    def _rest_of_row(self, data: bytes, n: int, end: int) -> None:
        """A short write (the disk filling up): write the rest, or cut the row off and fail."""
        try:
            _write_all(self._fd, data[n:], end + n)
        except OSError as exc:
            self._row_failed(exc)

    def _row_failed(self, exc: OSError) -> NoReturn:
        why = f"{self.csv_path}: {_why(exc)}"
        try:
            os.ftruncate(self._fd, self._end)
        except OSError as cut:
            why += f" (and it could not be cut back to its last complete row: {_why(cut)})"
        self._fail(why)
        raise RecordError(why) from None

    def _fail(self, reason: str) -> None:
        if self._reason is None:
            self._reason = reason

    def _fsync_loop(self) -> None:
        while not self._stop.wait(self.fsync_interval):
            try:
                os.fsync(self._fd)
                for table in self.task_tables.values():
                    table.fsync()
            except OSError as exc:
                self._fail(f"{self.csv_path}: fsync failed: {_why(exc)}")
                return

    # ---- health ----------------------------------------------------------------------------
    def health(self) -> str | None:
        """None while the record is fine, else the reason it is not (kept); see the class docstring."""
        if self._reason is None and self._ids is not None and self._dirfd >= 0:
            try:
                why = self._check(*self._ids)
            except OSError as exc:
                why = f"run directory {self.dir} cannot be checked: {_why(exc)}"
            if why is not None:
                self._fail(why)
        return self._reason

    def _check(self, dir_id: tuple[int, int], csv_id: tuple[int, int] | None) -> str | None:
        if os.fstat(self._dirfd).st_nlink == 0:
            return f"run directory {self.dir} was deleted"
        if csv_id is not None and os.fstat(self._fd).st_nlink == 0:
            return f"{self.csv_path} was deleted"
        try:
            if _id(os.stat(self.dir)) != dir_id:
                return f"run directory {self.dir} was replaced by another{self._now_at()}"
        except FileNotFoundError:
            return f"run directory {self.dir} was moved away{self._now_at()}"
        if self.mcap is not None and (why := self.mcap.check()) is not None:
            return why
        for table in self.task_tables.values():
            if (why := table.check()) is not None:
                return why
        if self._proc is not None and (why := self._proc.check()) is not None:
            return why
        if csv_id is None:
            return None
        try:
            if _id(os.stat(SCAN_CSV, dir_fd=self._dirfd)) != csv_id:
                return f"{self.csv_path} was replaced by another file"
        except FileNotFoundError:
            return f"{self.csv_path} was moved away"
        return None

    def _where_now(self) -> str | None:
        """Where the run directory is now, when the OS can tell (Linux's /proc), else None."""
        try:
            return os.readlink(f"/proc/self/fd/{self._dirfd}")
        except OSError:
            return None

    def _now_at(self) -> str:
        where = self._where_now()
        return f" (now at {where})" if where else ""

    # ---- summary and close -------------------------------------------------------------------
    def write_summary(self, summary: dict[str, Any], *, reserve: int = 0) -> None:
        """Write summary.json atomically (temporary file, fsync, rename, fsync of the directory).

        ``reserve``: pad the file with blanks (valid JSON) to at least this many bytes, so that
        the space stays allocated for a final summary written in place on a full disk.
        Raises OSError; the temporary file is removed whenever a step fails."""
        data = _encode(summary)
        if len(data) < reserve:
            data += b" " * (reserve - len(data) - 1) + b"\n"
        dirfd = self._dirfd
        try:
            fd = os.open(SUMMARY_TMP, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644, dir_fd=dirfd)
            try:
                _write_all(fd, data, 0)
                if self.durable:
                    os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(SUMMARY_TMP, SUMMARY, src_dir_fd=dirfd, dst_dir_fd=dirfd)
        except BaseException:
            try:
                os.unlink(SUMMARY_TMP, dir_fd=dirfd)
            except OSError:
                pass
            raise
        if self.durable:
            os.fsync(dirfd)

    def _overwrite_summary(self, summary: dict[str, Any]) -> bool:
        """On a full disk: write the summary over the space the first one reserved (not atomic, but
        it needs no new blocks). False when it does not fit or cannot be written."""
        data = _encode(summary)
        try:
            fd = os.open(SUMMARY, os.O_WRONLY | os.O_CLOEXEC, dir_fd=self._dirfd)
        except OSError:
            return False
        try:
            size = os.fstat(fd).st_size
            if len(data) > size:
                return False
            _write_all(fd, data[:-1] + b" " * (size - len(data)) + b"\n", 0)
            os.fsync(fd)
            return True
        except OSError:
            return False
        finally:
            os.close(fd)

    def close(self, summary: dict[str, Any] | None = None) -> list[str]:
        """Finish the record and write the final summary; return the problems. See the class docstring."""
        if not stop_thread(self._stop, self._thread):
            self._fail(f"{self.csv_path}: the fsync thread did not return within {THREAD_JOIN:g} s")
        self._thread = None
        found: list[str] = []
        if self._dirfd >= 0 and self._opened:
            reason = self.health()
            if self._proc is not None:  # the writer writes what is left; the files end where it says
                (self._end, *ends), writer_problems = self._proc.close()
                for table, end in zip(self.task_tables.values(), ends):
                    table.end = end
                found, self._proc = [p for p in writer_problems if p != reason], None
            if self._fd >= 0:
                found += self._finish_csv()
            for table in self.task_tables.values():
                found += table.finish(self.durable)
            if self.mcap is not None:
                found += [p for p in self.mcap.close(summary) if p not in found and p != reason]
                self.mcap = None
            if reason is not None and reason not in found:
                found.insert(0, reason)
        if summary is not None and self._opened:
            found += self._final_summary(summary, self.problems + found)
        self._opened = False
        if self._dirfd >= 0:
            os.close(self._dirfd)
            self._dirfd = -1
        for problem in found:
            log.error("record: %s", problem)
        self.problems += found
        return list(self.problems)

    def _finish_csv(self) -> list[str]:
        """Cut scan.csv back to its last complete row, fsync and close it; the problems."""
        fd, self._fd = self._fd, -1
        problems: list[str] = []
        try:
            if os.fstat(fd).st_size != self._end:
                os.ftruncate(fd, self._end)
            if self.durable:
                os.fsync(fd)
        except OSError as exc:
            problems.append(f"{self.csv_path}: {_why(exc)}")
        finally:
            os.close(fd)
        return problems

    def _final_summary(self, summary: dict[str, Any], problems: list[str]) -> list[str]:
        """Write the final summary (a fault of ``record`` when there are problems); the new problems."""
        if problems:
            summary = {**summary, "record_problems": list(problems)}
            if summary.get("ended") != "fault":
                reason = f"the record is incomplete: {problems[0]}"
                summary.update(ended="fault", reason=f"record: {reason}", exit_code=3,
                               fault={"reason": reason, "component": "record"})
        try:
            self.write_summary(summary)
        except OSError as exc:
            if self._deleted():
                return [f"{SUMMARY} not written: the run directory {self.dir} was deleted"]
            if exc.errno in (errno.ENOSPC, errno.EDQUOT) and self._overwrite_summary(summary):
                log.warning("record: %s written in place, over the space reserved at the start: %s",
                            SUMMARY, _why(exc))
                return []
            return [f"{SUMMARY}: {_why(exc)}"]
        where = self._where_now()
        if where is not None and Path(where) != self.dir.resolve():
            return [f"{SUMMARY} written in the run directory's new place, {where}"]
        return []

    def _deleted(self) -> bool:
        try:
            return os.fstat(self._dirfd).st_nlink == 0
        except OSError:
            return True

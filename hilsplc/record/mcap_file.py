"""The MCAP record: ``scan.mcap``, beside or instead of ``scan.csv``, for Foxglove and PlotJuggler.

``record.format: mcap`` (or ``both``) makes the :class:`~hilsplc.record.recorder.Recorder` drive a
:class:`McapSink`, written with the ``mcap`` package (the optional extra ``hilsplc[mcap]``;
a station asking for it without the package is refused at load, see :func:`mcap_missing`):

* one channel per table of the record (:class:`McapTable`), its topic the table's name: ``scan``
  (the scan time ``t`` and every signal of the process image, as in ``scan.csv``; with tasks, the
  default task's signals) and, for each other task, ``scan.TASK`` (as ``scan.TASK.csv``). A
  decimated table (``record.every``, ``record_every``) has the field ``scan``, the scan's number,
  after ``t``;
* the channel's schema is a JSON Schema (encoding ``jsonschema``) listing every field with
  its unit (the keyword ``unit`` and the description ``"F_hat [N], written by devices.force"``);
* one message per recorded scan (encoding ``json``): ``{"t": 0.1, "F_hat": 12.5, ...}``, floats
  written exactly (``repr``, as in ``scan.csv``); ``log_time`` and ``publish_time`` are absolute:
  the scan's deadline on the UNIX epoch in nanoseconds, ``start_ns + round(t * 1e9)``, where
  ``start_ns`` is the wall time of the first scan's deadline (so a record lines up with a camera or
  a ROS bag in Foxglove; on the virtual clock, the run's start plus its station time);
  ``sequence`` is the row number;
* the online changes (:mod:`hilsplc.scan.online`: tunes, forces) as messages of the topic
  ``changes`` (JSON: ``t``, ``scan``, ``op``, ``key``, ``old``, ``new``, ``source``), at the log time
  of the scan from which each holds;
* at close, the final summary as the attachment ``summary.json`` (``application/json``) and the
  metadata record ``hilsplc.run`` (station, start, ``start_ns``, how it ended, scans), then mcap's
  summary section and footer. The chunks are flushed at least once a second while the run lasts.

**Off the scan path, and out of the process.** Encoding a row as JSON and as an MCAP record
costs ~20 us of Python: done in a thread of the run's process it would hold the interpreter
lock in bursts and make the scan thread late (a CPU-busy thread moved the lateness p50 from
~50 us to ~3 ms, measured on these machines). So the scan path only packs ``t`` and the values
into a **ring of rows in shared memory** (:mod:`hilsplc.record.ring`, one ``struct.pack_into``,
as the CSV writer process's), and a **writer process** (``python -m hilsplc.record.mcap_file``, with
the run's ``sys.path``; in its own session, ignoring SIGINT, SIGTERM and SIGHUP) reads the rows from
the ring and writes the MCAP file the recorder created and passed to it, as one complete chunk every
``flush_interval`` seconds (at most 1 s: the recorder's ``fsync_interval`` when shorter; fsynced
when ``fsync``). The few other records (the start time, the online changes, the summary) go
through a pipe; the writer ends when the pipe does. No thread of the run takes part.

A killed run (SIGKILL of the run's process): its end of the pipe closes, the writer process writes
every row the scan thread had committed to the ring, then finishes the file (summary section and
footer, without the run summary): ``scan.mcap`` lacks none of the rows. A run killed **together
with** its writer process (a SIGKILL of the unit's cgroup) leaves ``scan.mcap`` without its footer,
holding every row up to the last flush (about a second before the kill) in whole chunks:
``hilsplc recover RUN_DIR`` (:mod:`hilsplc.record.recover`) makes it a complete MCAP again, and
``hilsplc status`` says when a run needs it. A writer process that fails or dies is reported by
:meth:`McapSink.check` (the recorder's health: the run faults with component ``record`` at its next
beat; a ring left full by a dead writer faults the scan's row at once) and by :meth:`McapSink.close`.
"""
from __future__ import annotations

import json
import math
import os
import select
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hilsplc.contract.child import module_argv
from hilsplc.record.ring import HEAD, WRITTEN, Drainer, Ring, RingReader
from hilsplc.station.image import ProcessImage

MCAP_FILE = "scan.mcap"
TOPIC = "scan"
"""The topic (and record group) of the scan rows."""
SCHEMA_NAME = "hilsplc.scan"
CHANGES_TOPIC = "changes"
"""The topic of the online changes (tunes, forces)."""
CHANGE_SCHEMA_NAME = "hilsplc.change"
CHANGE_SCHEMA = {"title": CHANGE_SCHEMA_NAME, "type": "object", "properties": {
    "t": {"type": "number", "unit": "s", "description": "scan time from which the change holds"},
    "scan": {"type": "integer", "description": "scans done before it"},
    "op": {"type": "string", "enum": ["set", "force", "unforce"]},
    "key": {"type": "string"}, "old": {}, "new": {}, "source": {"type": "string"}}}


THREAD_JOIN = 5.0
"""Seconds close() waits for a record's background thread."""


def stop_thread(stop: threading.Event, thread: threading.Thread | None) -> bool:
    """Set ``stop`` and wait up to THREAD_JOIN seconds for ``thread``; False when it still runs."""
    stop.set()
    if thread is None:
        return True
    thread.join(timeout=THREAD_JOIN)
    return not thread.is_alive()


@dataclass(frozen=True)
class McapTable:
    """One channel of scan rows: its topic, the image slots it holds (None: all), its decimation."""

    topic: str = TOPIC
    columns: Sequence[int] | None = None
    every: int = 1
    """Every N-th scan only, with the scan's number (field ``scan``) after ``t``."""


def mcap_tables(columns: Sequence[int] | None, every: int, tasks: Mapping[str, Sequence[int]],
                task_every: Mapping[str, int]) -> list[McapTable]:
    """The record's tables as channels: ``scan`` (``scan.csv``'s), then ``scan.TASK`` for each other task."""
    return [McapTable(TOPIC, columns, every),
            *(McapTable(f"{TOPIC}.{task}", cols, task_every.get(task, 1)) for task, cols in tasks.items())]


def json_schema(image: ProcessImage, table: McapTable = McapTable()) -> dict[str, Any]:
    """The JSON Schema of one message of ``table``'s channel: ``t`` (``scan``) and its signals, with units."""
    props: dict[str, Any] = {"t": {"type": "number", "unit": "s", "description": "t [s], the scan time"}}
    if table.every > 1:
        props["scan"] = {"type": "integer", "description": f"the scan's number from 0 (every {table.every}th)"}
    signals = image.signals if table.columns is None else [image.signals[c] for c in table.columns]
    for s in signals:
        props[s.name] = {"type": "number", "unit": s.unit, "description": f"{s.name} [{s.unit}], written by {s.writer}"}
    title = SCHEMA_NAME if table.topic == TOPIC else f"hilsplc.{table.topic}"
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title, "type": "object",
            "properties": props, "required": list(props)}


CLOSE_TIMEOUT = 60.0
"""Seconds close() waits for the writer process to write what it was sent and finish the file."""
IDLE = 0.005
"""Seconds the writer process waits on its pipe when the ring has no row for it."""
_SUMMARY, _START, _CHANGE = b"S", b"T", b"C"  # the records of the pipe: the run summary, the start time
# (UNIX ns of t = 0) and an online change, each a tag, a length and its bytes
_LENGTH = struct.Struct("<Q")


class McapSink:
    """Writes ``scan.mcap`` in the run directory open as ``dirfd`` (see the module docstring).

    ``open()`` creates the file (it must not exist), the ring and the writer process (raises OSError
    or RecordError); ``start(start_ns)`` gives the log times' origin (before the first row);
    ``bind_row()`` returns the per-scan ``row(t)``; ``check()`` says what went wrong so far (None:
    nothing); ``close(summary)`` returns the problems (never raises for an OSError); ``abort()`` stops
    everything without finishing the file (a failed ``Recorder.open``).
    """

    def __init__(self, dirfd: int, run_dir: Path, image: ProcessImage, *, flush_interval: float, fsync: bool,
                 on_fail: Callable[[str], None], tables: Sequence[McapTable] = (McapTable(),)):
        self.dirfd = dirfd
        self.tables = list(tables)
        self.path = run_dir / MCAP_FILE
        self.image = image
        self.flush_interval = flush_interval
        self.fsync = fsync
        self.on_fail = on_fail
        self.proc: subprocess.Popen[bytes] | None = None
        self.rings: list[Ring] = []
        """One ring of rows per table, made by open()."""
        self._fd = -1
        self._failed: str | None = None
        self._out = bytearray()
        """Bytes for the pipe not yet taken by it (it is non-blocking while the run lasts)."""

    def open(self) -> None:
        """Create ``scan.mcap``, the ring and the writer process. Raises OSError or RecordError."""
        from hilsplc import __version__

        self._fd = os.open(MCAP_FILE, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644, dir_fd=self.dirfd)
        for tb in self.tables:
            self.rings.append(Ring(1 + (tb.every > 1) + (len(self.image.names) if tb.columns is None
                                                          else len(tb.columns)), what="the MCAP writer"))
        names = self.image.names
        header = {"fd": self._fd, "library": f"hilsplc {__version__}", "flush_interval": self.flush_interval,
                  "fsync": self.fsync, "tables": [
                      {"ring": r.spec(), "topic": tb.topic, "schema": json_schema(self.image, tb),
                       "names": ["t", *(["scan"] if tb.every > 1 else []),
                                 *(names if tb.columns is None else [names[c] for c in tb.columns])]}
                      for r, tb in zip(self.rings, self.tables)]}
        self.proc = subprocess.Popen(module_argv("hilsplc.record.mcap_file"), stdin=subprocess.PIPE,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                     pass_fds=(self._fd, *(r.fd for r in self.rings)), start_new_session=True)
        self._queue(json.dumps(header).encode() + b"\n")

    def start(self, start_ns: int) -> None:
        """The UNIX time [ns] of the first scan's deadline: the log times count from it (the writer process
        holds the rows until it has it; without one, until the run closes, then from 0)."""
        self._queue(_START + _LENGTH.pack(_LENGTH.size) + _LENGTH.pack(start_ns))

    def change(self, entry: Mapping[str, Any]) -> None:
        """An online change for the ``changes`` topic (on the scan thread: one non-blocking pipe write)."""
        blob = json.dumps(entry, default=str).encode()
        self._queue(_CHANGE + _LENGTH.pack(len(blob)) + blob)

    def bind_row(self, k: int = 0) -> Callable[[float], None]:
        """The per-scan ``row(t)`` of table ``k``: ``t`` and its values packed into its ring (one ``pack_into``)."""
        assert self.rings, "open() first"
        ring, tb = self.rings[k], self.tables[k]
        return ring.bind_row(self.image.values, lambda: self.check() or f"{self.path}: {ring.behind('MCAP')}",
                             columns=tb.columns, every=tb.every)

    def _queue(self, data: bytes) -> None:
        self._out += data
        self._flush()

    def _flush(self, *, block: bool = False) -> None:
        """Give the pipe what it takes now (everything, with ``block``). A closed pipe is a failure."""
        stdin = self.proc.stdin if self.proc is not None else None
        if not self._out or self._failed is not None or stdin is None or stdin.closed:
            return
        fd = stdin.fileno()
        os.set_blocking(fd, block)
        try:
            while self._out:
                del self._out[:os.write(fd, self._out)]
        except BlockingIOError:
            pass  # the rest at the next change, check or close
        except OSError:
            self._fail(self._ended() or f"{self.path}: the MCAP writer process stopped reading")

    def _fail(self, reason: str) -> None:
        if self._failed is None:
            self._failed = reason
            self.on_fail(reason)

    def _ended(self, wait: float = 1.0) -> str | None:
        """Why the writer process ended (its exit status and last error line), or None if it runs."""
        proc = self.proc
        if proc is None:
            return None
        try:
            code = proc.wait(wait) if wait else proc.poll()
        except subprocess.TimeoutExpired:
            return None
        if code is None:
            return None
        err = proc.stderr.read().decode(errors="replace").strip().splitlines() if proc.stderr else []
        how = f"killed by signal {-code}" if code < 0 else f"exit status {code}"
        return f"{self.path}: the MCAP writer process ended ({how}){': ' + err[-1] if err else ''}"

    def check(self) -> str | None:
        """None while the MCAP record is fine, else why not: the writer process failed or ended, or
        ``scan.mcap`` was deleted, moved away or replaced (writes to a deleted file succeed silently)."""
        if self._failed is not None:
            return self._failed
        if self._fd < 0:
            return None
        self._flush()
        if (why := self._ended(wait=0)) is not None:
            self._fail(why)
            return why
        try:
            st = os.fstat(self._fd)
        except OSError as exc:
            return f"{self.path}: {exc.strerror or exc}"
        if st.st_nlink == 0:
            return f"{self.path} was deleted"
        try:
            now = os.stat(MCAP_FILE, dir_fd=self.dirfd)
        except FileNotFoundError:
            return f"{self.path} was moved away"
        if (now.st_dev, now.st_ino) != (st.st_dev, st.st_ino):
            return f"{self.path} was replaced by another file"
        return None

    def close(self, summary: dict[str, Any] | None) -> list[str]:
        """Send the summary, close the pipe, wait for the writer process to write every row and finish the
        file (up to CLOSE_TIMEOUT s). Returns the problems (empty when every row is in the file)."""
        proc = self.proc
        if proc is None:
            return []
        if summary is not None:
            blob = json.dumps(summary, default=str).encode()
            self._out += _SUMMARY + _LENGTH.pack(len(blob)) + blob
        self._flush(block=True)
        if proc.stdin is not None:
            try:
                proc.stdin.close()
            except OSError:
                pass
        if self._failed is None:
            try:
                if proc.wait(CLOSE_TIMEOUT) != 0:
                    self._fail(self._ended() or f"{self.path}: the MCAP writer process failed")
            except subprocess.TimeoutExpired:
                self._fail(f"{self.path}: the MCAP writer process did not finish within {CLOSE_TIMEOUT:g} s")
        problems = [self._failed] if self._failed else []
        for ring, tb in zip(self.rings, self.tables):
            if (head := ring.header[HEAD]) != (written := ring.header[WRITTEN]):
                problems.append(f"{self.path}: {written} of the {head} rows of topic {tb.topic} were written")
        self.abort()
        return problems

    def abort(self) -> None:
        """Kill the writer process if it still runs, free the ring, close the file; idempotent."""
        proc, self.proc = self.proc, None
        if proc is not None:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
            for f in (proc.stdin, proc.stderr):
                if f is not None:
                    try:
                        f.close()
                    except OSError:
                        pass
        for ring in self.rings:
            ring.close()
        self.rings = []
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


class _Pipe:
    """The writer process's end of the pipe: the records that arrived, without blocking for longer than asked."""

    def __init__(self, fd: int):
        self.fd, self.buf, self.eof = fd, bytearray(), False

    def take(self, timeout: float) -> list[tuple[bytes, bytes]]:
        """Wait up to ``timeout`` s for bytes, read what is there; the whole records (tag, payload) so far."""
        if not self.eof and select.select([self.fd], [], [], timeout)[0]:
            data = os.read(self.fd, 1 << 16)
            self.eof = not data
            self.buf += data
        out, buf, k = [], self.buf, 0
        while len(buf) - k >= 1 + _LENGTH.size:
            (n,) = _LENGTH.unpack_from(buf, k + 1)
            if len(buf) - k < 1 + _LENGTH.size + n:
                break
            out.append((bytes(buf[k:k + 1]), bytes(buf[k + 1 + _LENGTH.size:k + 1 + _LENGTH.size + n])))
            k += 1 + _LENGTH.size + n
        del buf[:k]
        return out


def write_mcap(fd: int) -> None:
    """The writer process: read the header line from the pipe ``fd``, then the rows from the ring and the
    records of the pipe until the pipe ends and the ring is drained; write them to the file descriptor
    the header names; finish the file."""
    from mcap.writer import CompressionType, Writer

    pipe = _Pipe(fd)
    while b"\n" not in pipe.buf:
        if pipe.eof:
            raise ValueError("the recorder closed the pipe before the header")
        pipe.take(1.0)
    line, _, rest = bytes(pipe.buf).partition(b"\n")
    pipe.buf[:] = rest
    hdr = json.loads(line)
    tables = []
    for tb in hdr["tables"]:
        names = tb["names"]
        cells = [f'"{n}":%d' if n == "scan" else f'"{n}":%r' for n in names]  # identifiers: no escaping
        tables.append((RingReader(tb["ring"]), names, "{" + ",".join(cells) + "}", tb))
    Drainer([r for r, _, _, _ in tables])
    with os.fdopen(hdr["fd"], "wb") as f:
        writer = Writer(f, compression=CompressionType.NONE)
        writer.start(profile="", library=hdr["library"])
        channels = [writer.register_channel(tb["topic"], "json", writer.register_schema(
            tb["schema"]["title"], "jsonschema", json.dumps(tb["schema"]).encode())) for _, _, _, tb in tables]
        seqs = [0] * len(tables)
        changes_channel = -1
        add, change_seq, start_ns = writer.add_message, 0, None
        interval, last = float(hdr["flush_interval"]), time.monotonic()
        while True:
            ready = start_ns is not None and any(r.pending() for r, _, _, _ in tables)
            for tag, blob in pipe.take(0 if ready else IDLE):
                if tag == _START:
                    (start_ns,) = _LENGTH.unpack(blob)
                elif tag == _CHANGE:
                    if changes_channel < 0:
                        changes_channel = writer.register_channel(CHANGES_TOPIC, "json", writer.register_schema(
                            CHANGE_SCHEMA_NAME, "jsonschema", json.dumps(CHANGE_SCHEMA).encode()))
                    ns = (start_ns or 0) + round(float(json.loads(blob).get("t") or 0.0) * 1e9)
                    add(changes_channel, log_time=ns, data=blob, publish_time=ns, sequence=change_seq)
                    change_seq += 1
                elif tag == _SUMMARY:
                    summary = json.loads(blob)
                    ns = (start_ns or 0) + round(float(summary.get("duration") or 0.0) * 1e9)
                    writer.add_attachment(create_time=ns, log_time=ns, name="summary.json",
                                          media_type="application/json", data=json.dumps(summary).encode())
                    meta = {k: str(summary.get(k)) for k in ("station", "started", "ended", "reason", "scans")}
                    meta["start_ns"] = str(start_ns or 0)
                    writer.add_metadata("hilsplc.run", meta)
                else:
                    raise ValueError(f"unknown record {tag!r} from the recorder")
            if start_ns is None and pipe.eof:
                start_ns = 0  # rows of a recorder used without a start time
            if start_ns is not None:
                for i, (ring, names, template, _) in enumerate(tables):
                    n, rows = ring.rows(4096)
                    channel, seq = channels[i], seqs[i]
                    for row in rows:
                        if (s := sum(row)) - s:  # NaN or infinity (the executive records none): null in JSON
                            text = json.dumps({k: (int(v) if k == "scan" else v) if math.isfinite(v) else None
                                               for k, v in zip(names, row)})
                        else:
                            text = template % row
                        ns = start_ns + round(row[0] * 1e9)
                        add(channel, log_time=ns, data=text.encode(), publish_time=ns, sequence=seq)
                        seq += 1
                    seqs[i] = seq
                    ring.done(n)
            if pipe.eof and not any(r.pending() for r, _, _, _ in tables):  # the run closed the pipe (or died)
                break
            if time.monotonic() - last >= interval:
                writer.flush()
                if hdr["fsync"]:
                    os.fsync(f.fileno())
                last = time.monotonic()
        writer.finish()
        f.flush()
        os.fsync(f.fileno())


if __name__ == "__main__":
    for _sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(_sig, signal.SIG_IGN)  # the recorder ends this process by closing its input
    try:
        write_mcap(sys.stdin.fileno())
    except Exception as _exc:
        print(f"{type(_exc).__name__}: {_exc}", file=sys.stderr)
        sys.exit(1)

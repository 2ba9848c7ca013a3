"""The MCAP record: ``scan.mcap``, beside or instead of ``scan.csv``, for Foxglove and PlotJuggler.

``record.format: mcap`` (or ``both``) makes the :class:`~hilsplc.record.recorder.Recorder` drive a
:class:`McapSink`, written with the ``mcap`` package (the optional extra ``hilsplc[mcap]``;
a station asking for it without the package is refused at load, see :func:`mcap_missing`):

* one channel per record group, its topic the group's name: today the record has one group,
  ``scan`` (the scan time ``t`` and every signal of the process image, as in ``scan.csv``);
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
~50 us to ~3 ms, measured on these machines). So the scan path only appends ``t`` and the
values, packed as native doubles, to a flat ``bytearray`` (one pack, one append); a feeder
thread takes the whole rows queued every ``FEED_INTERVAL`` seconds (one copy of their bytes, then
a pipe write that releases the lock) and
sends them to a **writer process** (``python -m hilsplc.record.mcap_file``, in its own session, ignoring
SIGINT, SIGTERM and SIGHUP: it ends when its input does), which writes the MCAP file the
recorder created and passed to it, as one complete chunk every ``flush_interval`` seconds (at
most 1 s: the recorder's ``fsync_interval`` when shorter; fsynced when ``fsync``). A killed run:
the writer process reads what it was sent, then finishes the file (summary section and footer,
without the run summary): ``scan.mcap`` lacks the rows of the last ``FEED_INTERVAL`` at most;
``scan.csv`` lacks none (choose ``both`` when the record must lose nothing). A run killed
**together with** its writer process (a SIGKILL of the unit's cgroup) leaves ``scan.mcap``
without its footer, holding every row up to the last flush (about a second before the kill) in
whole chunks: ``hilsplc recover RUN_DIR`` (:mod:`hilsplc.record.recover`) makes it a complete
MCAP again, and ``hilsplc status`` says when a run needs it. A writer process that fails or
dies is reported through ``on_fail`` (the recorder's
health: the run faults with component ``record``) and by :meth:`McapSink.close`.
"""
from __future__ import annotations

import errno
import json
import math
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, BinaryIO

from hilsplc.contract.child import module_argv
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


def json_schema(image: ProcessImage) -> dict[str, Any]:
    """The JSON Schema of one message of the ``scan`` channel: ``t`` and every signal, with units."""
    props: dict[str, Any] = {"t": {"type": "number", "unit": "s", "description": "t [s], the scan time"}}
    for s in image.signals:
        props[s.name] = {"type": "number", "unit": s.unit, "description": f"{s.name} [{s.unit}], written by {s.writer}"}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": SCHEMA_NAME, "type": "object",
            "properties": props, "required": list(props)}


FEED_INTERVAL = 0.05
"""Seconds between two batches of rows sent to the writer process."""
CLOSE_TIMEOUT = 60.0
"""Seconds close() waits for the writer process to write what it was sent and finish the file."""
_BATCH, _SUMMARY, _START, _CHANGE = b"R", b"S", b"T", b"C"  # the records of the pipe: a batch of rows,
# the run summary, the start time (UNIX ns of t = 0) and an online change
_COUNT, _LENGTH = struct.Struct("<I"), struct.Struct("<Q")


class McapSink:
    """Writes ``scan.mcap`` in the run directory open as ``dirfd`` (see the module docstring).

    ``open()`` creates the file (it must not exist), starts the writer process and the feeder
    thread (raises OSError); ``bind_row()`` returns the per-scan ``row(t)``; ``check()`` says what
    went wrong so far (None: nothing); ``close(summary)`` returns the problems (never raises for an
    OSError); ``abort()`` stops everything without finishing the file (a failed ``Recorder.open``).
    """

    def __init__(self, dirfd: int, run_dir: Path, image: ProcessImage, *, flush_interval: float, fsync: bool,
                 on_fail: Callable[[str], None]):
        self.dirfd = dirfd
        self.path = run_dir / MCAP_FILE
        self.image = image
        self.flush_interval = flush_interval
        self.fsync = fsync
        self.on_fail = on_fail
        self.rows = bytearray()
        """The queued rows, native doubles (``t`` then every value), whole rows only."""
        """The rows queued for the writer process, flat: ``t`` then the values, row after row."""
        self._width = 1 + len(image.names)
        self.sent = 0
        """Rows sent to the writer process so far."""
        self.proc: subprocess.Popen[bytes] | None = None
        self._fd = -1
        self._lock = threading.Lock()  # one feed at a time: the thread's or close()'s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._failed: str | None = None
        self.start_ns: int | None = None
        """UNIX time [ns] of the first scan's deadline (set by the recorder before the first row)."""
        self._start_sent = False
        self.changes: deque[bytes] = deque()
        """Online changes queued for the writer process (JSON; appended on the scan thread)."""

    def change(self, entry: Mapping[str, Any]) -> None:
        """Queue an online change for the ``changes`` topic (a deque append: the feeder sends it)."""
        self.changes.append(json.dumps(entry, default=str).encode())

    def open(self) -> None:
        """Create ``scan.mcap``, start the writer process and the feeder thread. Raises OSError."""
        from hilsplc import __version__

        self._fd = os.open(MCAP_FILE, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644, dir_fd=self.dirfd)
        header = {"fd": self._fd, "names": ["t", *self.image.names], "schema": json_schema(self.image),
                  "library": f"hilsplc {__version__}", "flush_interval": self.flush_interval, "fsync": self.fsync}
        self.proc = subprocess.Popen(module_argv("hilsplc.record.mcap_file"), stdin=subprocess.PIPE,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, pass_fds=(self._fd,),
                                     start_new_session=True)
        self._send(json.dumps(header).encode() + b"\n")
        self._thread = threading.Thread(target=self._loop, name="hilsplc-mcap", daemon=True)
        self._thread.start()

    def bind_row(self) -> Callable[[float], None]:
        """The per-scan ``row(t)``: ``t`` and the values packed and appended to the queue (one pack, one
        append: a whole row at once, no object per value); the feeder thread takes whole rows only."""
        rows, pack, values = self.rows, struct.Struct(f"{self._width}d").pack, self.image.values

        def row(t: float) -> None:
            rows.extend(pack(t, *values))

        return row

    def _send(self, data: bytes) -> None:
        stdin = self.proc.stdin if self.proc is not None else None
        if stdin is None or stdin.closed:
            raise BrokenPipeError(errno.EPIPE, "the pipe to the MCAP writer process is closed")
        fd = stdin.fileno()
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]

    def feed(self) -> None:
        """Send every queued row to the writer process as one batch. Raises OSError."""
        with self._lock:
            if not self._start_sent and self.start_ns is not None:
                self._send(_START + _LENGTH.pack(self.start_ns))
                self._start_sent = True
            rows, width = self.rows, 8 * self._width
            n = len(rows) // width  # whole rows (the scan thread appends a row at once)
            if n and not self._start_sent:  # rows before a start time (a recorder used without one)
                self._send(_START + _LENGTH.pack(0))
                self._start_sent = True
            if n:
                data = bytes(rows[:n * width])  # native doubles: the writer process runs on this machine
                del rows[:n * width]
                self._send(_BATCH + _COUNT.pack(n) + data)
                self.sent += n
            while self.changes:
                blob = self.changes.popleft()
                self._send(_CHANGE + _LENGTH.pack(len(blob)) + blob)

    def _loop(self) -> None:
        rows = self.rows
        while not self._stop.wait(FEED_INTERVAL):
            if self._failed is not None:  # the writer is gone: drop the rows queued until the run faults
                del rows[:len(rows) // (8 * self._width) * 8 * self._width]
                continue
            try:
                self.feed()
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
        if self._thread is not None and (why := self._ended(wait=0)) is not None:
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
        """Send the rows left and the summary, wait for the writer process to finish the file (up to
        CLOSE_TIMEOUT s). Returns the problems (empty when every row is in the file)."""
        if not stop_thread(self._stop, self._thread):
            self._fail(f"{self.path}: the MCAP feeder thread did not return within {THREAD_JOIN:g} s")
        self._thread = None
        proc = self.proc
        if proc is None:
            return []
        try:
            if self._failed is None:
                self.feed()
                if summary is not None:
                    blob = json.dumps(summary, default=str).encode()
                    self._send(_SUMMARY + _LENGTH.pack(len(blob)) + blob)
        except OSError:
            self._fail(self._ended() or f"{self.path}: the MCAP writer process stopped reading")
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
        self.abort()
        if problems and self.sent:
            queued = len(self.rows) // (8 * self._width)
            problems.append(f"{self.path}: may lack rows of the {self.sent + queued} recorded")
        return problems

    def abort(self) -> None:
        """Stop the feeder thread, kill the writer process if it still runs, close the file; idempotent."""
        self._stop.set()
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
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def write_mcap(inp: BinaryIO) -> None:
    """The writer process: read the header line, then batches of rows and the summary from ``inp``
    until its end; write them to the file descriptor the header names; finish the file."""
    from mcap.writer import CompressionType, Writer

    hdr = json.loads(inp.readline())
    names = hdr["names"]
    row_struct = struct.Struct(f"={len(names)}d")  # native order, as the scan thread packed them
    template = "{" + ",".join(f'"{n}":%r' for n in names) + "}"  # names are identifiers: no escaping
    with os.fdopen(hdr["fd"], "wb") as f:
        writer = Writer(f, compression=CompressionType.NONE)
        writer.start(profile="", library=hdr["library"])
        schema = writer.register_schema(SCHEMA_NAME, "jsonschema", json.dumps(hdr["schema"]).encode())
        channel = writer.register_channel(TOPIC, "json", schema)
        changes_channel = -1
        add, seq, change_seq, start_ns = writer.add_message, 0, 0, 0
        interval, last = float(hdr["flush_interval"]), time.monotonic()
        while tag := inp.read(1):
            if tag == _BATCH:
                (n,) = _COUNT.unpack(inp.read(_COUNT.size))
                data = inp.read(n * row_struct.size)
                for row in row_struct.iter_unpack(data[:len(data) - len(data) % row_struct.size]):
                    if (s := sum(row)) - s:  # NaN or infinity (the executive records none): null in JSON
                        text = json.dumps({k: v if math.isfinite(v) else None for k, v in zip(names, row)})
                    else:
                        text = template % row
                    ns = start_ns + round(row[0] * 1e9)
                    add(channel, log_time=ns, data=text.encode(), publish_time=ns, sequence=seq)
                    seq += 1
                if time.monotonic() - last >= interval:
                    writer.flush()
                    if hdr["fsync"]:
                        os.fsync(f.fileno())
                    last = time.monotonic()
            elif tag == _START:
                (start_ns,) = _LENGTH.unpack(inp.read(_LENGTH.size))
            elif tag == _CHANGE:
                (n,) = _LENGTH.unpack(inp.read(_LENGTH.size))
                blob = inp.read(n)
                if changes_channel < 0:
                    changes_channel = writer.register_channel(CHANGES_TOPIC, "json", writer.register_schema(
                        CHANGE_SCHEMA_NAME, "jsonschema", json.dumps(CHANGE_SCHEMA).encode()))
                ns = start_ns + round(float(json.loads(blob).get("t") or 0.0) * 1e9)
                add(changes_channel, log_time=ns, data=blob, publish_time=ns, sequence=change_seq)
                change_seq += 1
            elif tag == _SUMMARY:
                (n,) = _LENGTH.unpack(inp.read(_LENGTH.size))
                summary = json.loads(inp.read(n))
                ns = start_ns + round(float(summary.get("duration") or 0.0) * 1e9)
                writer.add_attachment(create_time=ns, log_time=ns, name="summary.json", media_type="application/json",
                                      data=json.dumps(summary).encode())
                meta = {k: str(summary.get(k)) for k in ("station", "started", "ended", "reason", "scans")}
                meta["start_ns"] = str(start_ns)
                writer.add_metadata("hilsplc.run", meta)
            else:
                raise ValueError(f"unknown record {tag!r} from the recorder")
        writer.finish()
        f.flush()
        os.fsync(f.fileno())


if __name__ == "__main__":
    for _sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(_sig, signal.SIG_IGN)  # the recorder ends this process by closing its input
    try:
        write_mcap(sys.stdin.buffer)
    except Exception as _exc:
        print(f"{type(_exc).__name__}: {_exc}", file=sys.stderr)
        sys.exit(1)

"""The MCAP record: ``scan.mcap``, beside or instead of ``scan.csv``, for Foxglove and PlotJuggler.

``record.format: mcap`` (or ``both``) makes the :class:`~hilsplc.record.Recorder` drive a
:class:`McapSink`, written with the ``mcap`` package (the optional extra ``hilsplc[mcap]``;
a station asking for it without the package is refused at load, see :func:`mcap_missing`):

* one channel per record group, its topic the group's name: today the record has one group,
  ``scan`` (the scan time ``t`` and every signal of the process image, as in ``scan.csv``);
* the channel's schema is a JSON Schema (encoding ``jsonschema``) listing every field with
  its unit (the keyword ``unit`` and the description ``"F_hat [N], written by devices.force"``);
* one message per recorded scan (encoding ``json``): ``{"t": 0.1, "F_hat": 12.5, ...}``, floats
  written exactly (``repr``, as in ``scan.csv``); ``log_time`` and ``publish_time`` are the scan's
  station time in nanoseconds, ``round(t * 1e9)``: 0 at the run's first scan, increasing with it;
  ``sequence`` is the row number;
* at close, the final summary as the attachment ``summary.json`` (``application/json``) and the
  metadata record ``hilsplc.run`` (station, start, how it ended, scans), then mcap's summary
  section and footer (``Writer.finish``).

The scan path only appends one tuple (``t`` and the values) to a deque: a writer thread drains
it every ``flush_interval`` seconds, encodes the messages, writes them as one chunk
(``Writer.flush``) and fsyncs the file when ``fsync`` is set; :meth:`McapSink.close` drains what
is left. A killed process loses the rows since the last drain from ``scan.mcap`` (whose index is
then missing: mcap's stream reader still reads the chunks written), never from ``scan.csv``:
choose ``both`` when the record must lose nothing. A failure of the writer thread is reported
through ``on_fail`` (the recorder's health, so the run faults with component ``record``).
"""
from __future__ import annotations

import importlib
import json
import math
import os
import threading
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from .image import ProcessImage

RECORD_FORMATS = ("csv", "mcap", "both")
"""The values of ``record.format``."""
MCAP_FILE = "scan.mcap"
TOPIC = "scan"
"""The topic (and record group) of the scan rows."""
SCHEMA_NAME = "hilsplc.scan"


def mcap_missing() -> str | None:
    """None when the ``mcap`` package can be imported, else the message that says how to install it."""
    try:
        importlib.import_module("mcap.writer")
    except ImportError:
        return "needs the mcap package, which is not installed: pip install 'hilsplc[mcap]'"
    return None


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


class McapSink:
    """Writes ``scan.mcap`` in the run directory open as ``dirfd`` (see the module docstring).

    ``open()`` creates the file (it must not exist) and starts the writer thread; ``bind_row()``
    returns the per-scan ``row(t)``; ``close(summary)`` returns the problems (never raises for an
    OSError). ``abort()`` closes the file without finishing it (a failed ``Recorder.open``).
    """

    def __init__(self, dirfd: int, run_dir: Path, image: ProcessImage, *, flush_interval: float, fsync: bool,
                 on_fail: Callable[[str], None]):
        self.dirfd = dirfd
        self.path = run_dir / MCAP_FILE
        self.image = image
        self.flush_interval = flush_interval
        self.fsync = fsync
        self.on_fail = on_fail
        self.rows: deque[tuple[float, ...]] = deque()
        self.written = 0
        """Messages in the file so far (flushed to the OS)."""
        self._file: IO[bytes] | None = None
        self._writer: Any = None  # mcap.writer.Writer (imported in open: mcap is optional)
        self._channel = 0
        self._lock = threading.Lock()  # one drain at a time: the thread's or close()'s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._failed: str | None = None
        names = ("t",) + self.image.names
        self._template = "{" + ",".join(f'"{n}":%r' for n in names) + "}"  # names are identifiers: no escaping

    def open(self) -> None:
        """Create ``scan.mcap``, write its header, schema and channel, start the writer thread. Raises OSError."""
        from mcap.writer import CompressionType, Writer

        from . import __version__

        fd = os.open(MCAP_FILE, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644, dir_fd=self.dirfd)
        self._file = os.fdopen(fd, "wb")
        self._writer = Writer(self._file, compression=CompressionType.NONE)
        self._writer.start(profile="", library=f"hilsplc {__version__}")
        schema = self._writer.register_schema(SCHEMA_NAME, "jsonschema",
                                              json.dumps(json_schema(self.image)).encode())
        self._channel = self._writer.register_channel(TOPIC, "json", schema)
        self._writer.flush()
        self._thread = threading.Thread(target=self._loop, name="hilsplc-mcap", daemon=True)
        self._thread.start()

    def bind_row(self) -> Callable[[float], None]:
        """The per-scan ``row(t)``: one tuple appended to the queue the writer thread drains."""
        put = self.rows.append
        values = self.image.values

        def row(t: float) -> None:
            put((t, *values))

        return row

    def _loop(self) -> None:
        rows = self.rows
        while not self._stop.wait(self.flush_interval):
            if self._failed is not None:  # the file is lost: drop the rows queued until the run faults
                for _ in range(len(rows)):
                    rows.popleft()
                continue
            try:
                self.drain()
            except OSError as exc:
                self._fail(f"{self.path}: {exc.strerror or exc}")

    def check(self) -> str | None:
        """None while ``scan.mcap`` is where it was made, else what happened to it (deleted, moved
        away, replaced, or its descriptor unusable): on Linux writes to a deleted file succeed silently."""
        f = self._file
        if f is None:
            return None
        try:
            st = os.fstat(f.fileno())
        except (OSError, ValueError) as exc:  # ValueError: the file object is closed
            return f"{self.path}: {getattr(exc, 'strerror', None) or exc}"
        if st.st_nlink == 0:
            return f"{self.path} was deleted"
        try:
            now = os.stat(MCAP_FILE, dir_fd=self.dirfd)
        except FileNotFoundError:
            return f"{self.path} was moved away"
        if (now.st_dev, now.st_ino) != (st.st_dev, st.st_ino):
            return f"{self.path} was replaced by another file"
        return None

    def _fail(self, reason: str) -> None:
        if self._failed is None:
            self._failed = reason
            self.on_fail(reason)

    def drain(self) -> None:
        """Write every queued row as one chunk (and fsync when asked). Raises OSError."""
        with self._lock:
            rows, writer, add, channel = self.rows, self._writer, self._writer.add_message, self._channel
            template, n = self._template, self.written
            if not rows:
                return
            while rows:
                row = rows.popleft()
                if (s := sum(row)) - s:  # NaN or infinity (the executive records none): null in JSON
                    data = json.dumps(dict(zip(("t",) + self.image.names,
                                               [v if math.isfinite(v) else None for v in row])))
                else:
                    data = template % row
                ns = round(row[0] * 1e9)
                add(channel, log_time=ns, data=data.encode(), publish_time=ns, sequence=n)
                n += 1
            writer.flush()
            self.written = n
            if self.fsync and self._file is not None:
                os.fsync(self._file.fileno())

    def close(self, summary: dict[str, Any] | None) -> list[str]:
        """Stop the thread, write the rows left, the summary (attachment and metadata) and the footer,
        fsync and close the file. Returns the problems (empty when every row is in the file)."""
        if not stop_thread(self._stop, self._thread):
            self._fail(f"{self.path}: the MCAP writer thread did not return within {THREAD_JOIN:g} s")
        self._thread = None
        problems = [self._failed] if self._failed else []
        if self._file is None:
            return problems
        try:
            if self._failed is None:
                self.drain()
                if summary is not None:
                    blob = json.dumps(summary, default=str).encode()
                    ns = round(float(summary.get("duration") or 0.0) * 1e9)
                    self._writer.add_attachment(create_time=ns, log_time=ns, name="summary.json",
                                                media_type="application/json", data=blob)
                    self._writer.add_metadata("hilsplc.run", {k: str(summary.get(k)) for k in
                                                              ("station", "started", "ended", "reason", "scans")})
                self._writer.finish()
                self._file.flush()
                os.fsync(self._file.fileno())
        except (OSError, ValueError) as exc:  # ValueError: the file object was closed under us
            problems.append(f"{self.path}: {getattr(exc, 'strerror', None) or exc}")
        finally:
            self.abort()
        if problems:
            problems.append(f"{self.path}: holds the first {self.written} rows only")
        return problems

    def abort(self) -> None:
        """Close the file as it is (no footer); idempotent."""
        f, self._file = self._file, None
        self._stop.set()
        if f is not None:
            try:
                f.close()
            except OSError:
                pass

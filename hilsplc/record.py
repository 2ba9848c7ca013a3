"""Run records: one directory per run.

``scan.csv``
    one row per executed scan: ``t[s]`` then every signal of the process image
    (header ``name[unit]``), floats written with ``repr`` (shortest exact form).
    Each row is flushed to the OS when written, so a killed process loses no
    completed scan; ``fsync`` runs every ``fsync_interval`` seconds in a background
    thread, off the scan path.
``summary.json``
    written when the run starts (``"ended": null``) and rewritten atomically when it
    ends: the station name, the resolved station and its hash, start time, versions,
    duration, scan counts, timing statistics, how the run ended and any fault.
``station.yaml``
    a byte-for-byte copy of the station file (``--set`` overrides are in the summary).
"""
from __future__ import annotations

import json
import math
import os
import threading
from pathlib import Path
from typing import Any, TextIO

from .errors import RecordError
from .image import ProcessImage


class Recorder:
    """Writes one run directory. ``row()`` is on the scan path: one write and one flush."""

    def __init__(self, out_dir: Path, image: ProcessImage, *, station_text: str, fsync_interval: float = 1.0):
        self.dir = Path(out_dir)
        self.image = image
        self.station_text = station_text
        self.fsync_interval = fsync_interval
        self._csv: TextIO | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._opened = False  # the directory is ours: close() may write the final summary

    def open(self, summary: dict[str, Any]) -> None:
        """Create the directory and write the header, the station copy and the first summary."""
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            if any(self.dir.iterdir()):
                raise RecordError(f"run directory {self.dir} exists and is not empty (choose another --out)")
            (self.dir / "station.yaml").write_text(self.station_text, encoding="utf-8")
            self.write_summary(summary)
            self._csv = open(self.dir / "scan.csv", "w", encoding="ascii", newline="\n")
        except OSError as exc:
            raise RecordError(f"cannot write run directory {self.dir}: {exc.strerror or exc}") from None
        self._csv.write(",".join(["t[s]"] + self.image.header()) + "\n")
        self._csv.flush()
        self._opened = True
        if self.fsync_interval > 0:
            self._thread = threading.Thread(target=self._fsync_loop, name="hilsplc-fsync", daemon=True)
            self._thread.start()

    def bind_row(self) -> Any:
        """Return the per-scan function ``row(t)`` that appends the image as one CSV line."""
        assert self._csv is not None, "open() first"
        write = self._csv.write
        flush = self._csv.flush
        values = self.image.values
        join = ",".join
        fr = float.__repr__  # a value that is not a float is an error here, never a malformed row

        def row(t: float) -> None:
            write(f"{t!r},{join(map(fr, values))}\n")
            flush()

        return row

    def _fsync_loop(self) -> None:
        while not self._stop.wait(self.fsync_interval):
            csv = self._csv
            if csv is None:
                return
            try:
                os.fsync(csv.fileno())
            except (OSError, ValueError):
                return

    def write_summary(self, summary: dict[str, Any]) -> None:
        """Write summary.json atomically (temporary file, fsync, rename)."""
        tmp = self.dir / "summary.json.tmp"
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(_finite(summary), f, indent=2, sort_keys=False, default=str, allow_nan=False)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.dir / "summary.json")

    def close(self, summary: dict[str, Any] | None = None) -> None:
        """Flush and fsync the scans, stop the fsync thread, write the final summary. Idempotent.

        The summary is written only into a directory this recorder opened, and even when
        the scan record cannot be flushed (its error is then in ``record_error``)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        csv, self._csv = self._csv, None
        error = None
        if csv is not None:
            try:
                csv.flush()
                os.fsync(csv.fileno())
            except (OSError, ValueError) as exc:
                error = f"scan.csv: {exc}"
            finally:
                try:
                    csv.close()
                except OSError as exc:
                    error = error or f"scan.csv: {exc}"
        if summary is not None and self._opened:
            if error:
                summary = {**summary, "record_error": error}
            self.write_summary(summary)


def _finite(value: Any) -> Any:
    """Replace NaN and infinities (invalid JSON) by None, recursively."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value

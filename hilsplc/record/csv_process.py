"""CSV tables written by a writer process (``record.csv_writer: process``, the default): the scan thread only copies.

With ``record.csv_writer: scan`` each row is formatted (``repr`` of every value) and written on the scan
thread, about 450 ns a signal. With ``process``, the scan thread packs ``t`` and the row's values into
a **ring of rows in shared memory** (one ``struct.pack_into``: 7-13 ns a signal from 100 signals up,
about 0.5 us a row at 10; ``bench/scale.py``) and a writer process (``python -m
hilsplc.record.csv_process`` started with the run's ``sys.path``, :mod:`hilsplc.contract.child`; in its
own session, ignoring SIGINT, SIGTERM and SIGHUP) formats them exactly as the scan thread would (the
files are byte-identical) and writes them to the files the recorder created, many rows a ``pwrite``.

Per table the ring is a memfd, its pages made at open (``MAP_POPULATE``): a header of int64 words
(``head``: rows the scan thread has committed, ``tail``: rows the writer has written, ``end``: the
file's offset after its last complete row, ``close``: the recorder asks the writer to finish,
``failed``, ``errno``), a message area, and ``capacity`` rows of float64. The scan thread writes a
row's values, then ``head``; the writer reads up to ``head``, writes the rows, then ``end`` and ``tail``.

* **A killed run** (SIGKILL of the run's process): the writer sees its parent gone, writes every
  committed row, fsyncs and exits: nothing committed is lost. A kill of both (the unit's whole
  cgroup) loses the rows not yet written, at most those of the writer's last few milliseconds.
* **A full disk** or any write error: the writer cuts the file back to its last complete row, says
  why in the header and stops; :meth:`CsvWriterProcess.check` returns the reason (the recorder's
  health: the run faults with component ``record`` at its next beat, within about a second).
* **A writer that falls behind** by a whole ring (``capacity`` rows: several seconds at 1 kHz) or
  dies: the scan thread's row raises :class:`~hilsplc.errors.RecordError` / ``check`` says so.
* ``close()`` asks the writer to finish, waits for it, and returns each table's ``end`` (the recorder
  then cuts, fsyncs and closes the files as it always does).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from hilsplc.contract.child import module_argv
from hilsplc.errors import RecordError
from hilsplc.record.ring import CLOSE, END, FAILED, HEAD, WRITTEN, Drainer, Ring, RingReader

IDLE = 0.002
"""Seconds the writer sleeps when no ring has a row for it."""
CLOSE_WAIT = 30.0
"""Seconds close() waits for the writer to write what is left and exit."""


@dataclass
class TableSpec:
    """One table for the writer: its file descriptor, the values a row has (after ``t``) and its decimation."""

    fd: int
    columns: Sequence[int] | None
    """The image slots of a row (None: the whole image)."""
    every: int = 1
    """Only every N-th scan is pushed, with its number (``scan[1]``) after ``t``."""
    end: int = 0
    """The file's offset after its header."""


class CsvWriterProcess:
    """The parent's side: the rings, the writer process, the scan thread's rows (see the module docstring)."""

    def __init__(self, tables: Sequence[TableSpec], values: list[float], name: str = "scan.csv"):
        self.values = values
        self.tables = list(tables)
        self.rings: list[Ring] = []
        try:
            for t in self.tables:
                n = len(values) if t.columns is None else len(t.columns)
                self.rings.append(Ring(1 + (t.every > 1) + n, end=t.end, what="the CSV writer"))
        except RecordError as exc:
            for ring in self.rings:
                ring.close()
            raise RecordError(f"{exc} (record.csv_writer: scan needs none)") from None
        spec = {"parent": os.getpid(), "tables": [{**r.spec(), "fd": t.fd, "scan_column": t.every > 1}
                                                   for r, t in zip(self.rings, self.tables)]}
        fds = [x for r, t in zip(self.rings, self.tables) for x in (r.fd, t.fd)]
        self.proc = subprocess.Popen(module_argv("hilsplc.record.csv_process", json.dumps(spec)),
                                     pass_fds=fds, start_new_session=True, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL)
        self.name = name

    def row(self, k: int) -> Callable[[float], None]:
        """The scan thread's ``row(t)`` of table ``k``: one pack of its values into the ring."""
        ring, spec = self.rings[k], self.tables[k]
        return ring.bind_row(self.values, lambda: self.check() or f"{self.name}: {ring.behind('CSV')}",
                             columns=spec.columns, every=spec.every)

    def check(self) -> str | None:
        """None while the writer is fine, else why not (it failed to write, or died)."""
        for ring in self.rings:
            if (why := ring.failure()) is not None:
                return why
        code = self.proc.poll()
        if code is not None and not all(r.header[CLOSE] for r in self.rings):
            return f"the CSV writer process ended early (exit status {code}): the record is incomplete"
        return None

    def close(self) -> tuple[list[int], list[str]]:
        """Ask the writer to finish, wait for it; each table's ``end`` and the problems. Idempotent."""
        for ring in self.rings:
            ring.header[CLOSE] = 1
        problems = []
        try:
            code = self.proc.wait(CLOSE_WAIT)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            code = self.proc.wait()
            problems.append(f"the CSV writer process did not finish within {CLOSE_WAIT:g} s: the record lacks "
                            "the rows it had not written")
        why = self.check()
        if why is not None:
            problems.append(why)
        elif code:
            problems.append(f"the CSV writer process ended with exit status {code}")
        for k, ring in enumerate(self.rings):
            if ring.header[WRITTEN] != ring.header[HEAD]:  # the rows after a failure (the scans went on until a beat)
                problems.append(f"{self.name if k == 0 else f'table {k}'}: {ring.header[WRITTEN]} of the "
                                f"{ring.header[HEAD]} rows given to the CSV writer process were written")
        ends = [int(r.header[END]) for r in self.rings]
        for ring in self.rings:
            ring.close()
        self.rings = []
        return ends, problems

    def abort(self) -> None:
        """Kill the writer and free the rings (a failed open of the record)."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        for ring in self.rings:
            ring.close()
        self.rings = []


# ---- the writer process ----------------------------------------------------------------------

def _fail(ring: RingReader, exc: OSError, fd: int, end: int) -> None:
    try:
        os.ftruncate(fd, end)
    except OSError:
        pass
    path = os.readlink(f"/proc/self/fd/{fd}") if os.path.exists(f"/proc/self/fd/{fd}") else f"fd {fd}"
    ring.fail(f"{path}: {exc.strerror or exc}", exc.errno or 0)


def _write(fd: int, data: bytes, offset: int) -> int:
    """Write all of ``data`` at ``offset`` (however many calls it takes); the offset after it. Raises OSError."""
    view = memoryview(data)
    while view:
        w = os.pwrite(fd, view, offset)
        if w <= 0:
            raise OSError(5, "write wrote nothing")
        view, offset = view[w:], offset + w
    return offset


def serve(spec: dict[str, Any]) -> int:
    """Write every ring's rows to its file until each ring is closed (or the parent is gone) and drained."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGXFSZ):
        signal.signal(sig, signal.SIG_IGN)  # the run's shutdown ends it, through close; a file size limit is EFBIG
    parent = int(spec["parent"])  # the run's pid, given: it may be dead already when this process starts
    rings = [(RingReader(s), s["fd"], s["scan_column"]) for s in spec["tables"]]
    Drainer([r for r, _, _ in rings])
    done = [False] * len(rings)
    fr, join = float.__repr__, ",".join
    while True:
        busy = False
        orphan = os.getppid() != parent
        for i, (ring, fd, scan_column) in enumerate(rings):
            header = ring.header
            if done[i] or header[FAILED]:
                continue
            n, rows = ring.rows(4096)
            if n:
                busy = True
                if scan_column:
                    lines = [f"{row[0]!r},{int(row[1])},{join(map(fr, row[2:]))}\n" for row in rows]
                else:
                    lines = [f"{row[0]!r},{join(map(fr, row[1:]))}\n" for row in rows]
                end = header[END]
                try:
                    header[END] = end = _write(fd, "".join(lines).encode(), end)
                except OSError:  # the batch did not fit: row by row, as the scan thread would, up to the error
                    for k, line in enumerate(lines):
                        try:
                            end = _write(fd, line.encode(), end)
                        except OSError as exc:
                            ring.done(k)
                            header[END] = end
                            _fail(ring, exc, fd, end)
                            break
                    if header[FAILED]:
                        continue
                    header[END] = end
                ring.done(n)
            elif (header[CLOSE] or orphan) and not ring.pending():
                done[i] = True
        if all(d or r.header[FAILED] for d, (r, _, _) in zip(done, rings)):
            break
        if not busy:
            time.sleep(IDLE)
    if os.getppid() != parent:  # the run was killed: what was written must outlive the machine too
        for _, fd, _ in rings:
            try:
                os.fsync(fd)
            except OSError:
                pass
    return 0


if __name__ == "__main__":
    sys.exit(serve(json.loads(sys.argv[1])))

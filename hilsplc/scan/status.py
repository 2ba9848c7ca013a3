"""A run's live status: ``status.json`` in the run directory, a live terminal line, and reading them back.

The executive calls its observers with a status *snapshot* (a mapping: ``state`` ``"running"`` or
``"ended"``, ``station``, ``clock``, ``period``, ``t``, ``duration``, ``scans``, ``overruns``,
``skipped``, ``lateness_p99_us``, ``execution_p99_us``, ``devices`` (name -> ``ok``/``stale``/
``fault``/``warnings`` counts), ``warnings``, ``fault``, ``ended``, ``exit_code``, ``wall``,
``pid``) at the start, about once a second, and once at the end, from outside the per-scan path.
An observer returns quickly and never raises.

* :class:`StatusFile` writes each snapshot to ``RUN_DIR/status.json`` atomically (a temporary
  file, then ``os.replace``; the temporary file is removed when a write fails), adding
  ``updated`` (Unix time), ``host`` and, for the snapshot's ``pid`` (the writing process),
  ``pid_start`` (its start time: field 22 of ``/proc/PID/stat``, clock ticks since boot) and
  ``boot_id`` (``/proc/sys/kernel/random/boot_id``), both None where /proc does not tell,
  from a writer thread (the final snapshot at once). It
  never creates the run directory (the recorder does); a failed write is logged (rate-limited)
  and the next snapshot tries again.
* :class:`TerminalLine` keeps one live line on a terminal (``\\r`` + clear-to-end): progress
  ``t / duration`` and % for a virtual run, scans, overruns and lateness p99 for a real-time
  one; a newline after the ``ended`` snapshot. It writes nothing when the stream is not a TTY.
* :func:`read_run` gives what ``hilsplc status`` shows: ``status.json`` merged with
  ``summary.json`` when the run has ended (or status.json is missing), plus whether the process
  is still alive (:func:`run_alive`: the pid exists **and** has the recorded start time, on the
  recorded boot; a record without ``pid_start``, from an older hilsplc, by the pid alone, and
  the output says so), and ``mcap_needs_recovery`` when ``scan.mcap`` has no footer (its writer was
  killed: ``hilsplc recover``); :func:`hilsplc.scan.status_text.format_status` renders it.
"""
from __future__ import annotations

import json
import logging
import math
import os
import shutil
import socket
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TextIO

from hilsplc.contract.logs import CLEAR_LINE, RateLimitedLog
from hilsplc.errors import UsageError
from hilsplc.scan.summary import describe_end

log = logging.getLogger("hilsplc")

STATUS_FILE = "status.json"
SUMMARY_FILE = "summary.json"
_TMP = ".status.json.tmp"


class StatusFile:
    """Observer: writes every snapshot to ``run_dir/status.json``, atomically (see the module docstring).

    With ``background`` (the default) a call only hands the snapshot to a writer thread (a few
    microseconds: the write itself, 0.1-3 ms on a VM's disk, happens off the scan thread, and
    a snapshot not yet written is replaced by a newer one); the ``ended`` snapshot is written
    before the call returns, and nothing after it. :meth:`flush` waits for the pending write.
    """

    def __init__(self, run_dir: str | Path, *, background: bool = True):
        self.dir = Path(run_dir)
        self.path = self.dir / STATUS_FILE
        self._tmp = self.dir / _TMP
        self._host = socket.gethostname()
        self._errors = RateLimitedLog(log, 60.0)
        self._background = background
        self._lock = threading.Lock()  # held while writing: the final write waits for a running one
        self._wake = threading.Condition()
        self._pending: dict[str, Any] | None = None
        self._thread: threading.Thread | None = None
        self._ended = False
        self._pid = os.getpid()
        self._identity = {"pid_start": process_start(self._pid), "boot_id": boot_id()}

    def __call__(self, snapshot: Mapping[str, Any]) -> None:
        data = dict(snapshot, updated=round(time.time(), 3), host=self._host)
        if data.get("pid") == self._pid:  # the run's own process: how to tell it from a later one with its pid
            for key, value in self._identity.items():
                data.setdefault(key, value)
        if not self._background or data.get("state") == "ended":
            with self._wake:
                self._pending = None
                self._ended = data.get("state") == "ended"
                self._wake.notify_all()
            with self._lock:
                self._write(data)
            return
        with self._wake:
            if self._ended:
                return
            self._pending = data
            self._wake.notify_all()
        if self._thread is None:
            self._thread = threading.Thread(target=self._writer, name="hilsplc-status", daemon=True)
            self._thread.start()

    def flush(self, timeout: float = 10.0) -> bool:
        """Wait until no snapshot is pending (True), or ``timeout`` seconds (False)."""
        with self._wake:
            return self._wake.wait_for(lambda: self._pending is None, timeout)

    def _writer(self) -> None:
        while True:
            with self._wake:
                self._wake.wait_for(lambda: self._pending is not None or self._ended)
                if self._ended:
                    return
                data = self._pending
            with self._lock:
                if data is not None:
                    self._write(data)
            with self._wake:
                if self._pending is data:
                    self._pending = None
                self._wake.notify_all()

    def _write(self, data: Mapping[str, Any]) -> None:
        try:
            text = json.dumps(data, default=str, allow_nan=False)
        except ValueError:  # a NaN or an infinity somewhere: keep the file valid JSON
            text = json.dumps(json.loads(json.dumps(data, default=str), parse_constant=lambda _c: None))
        try:
            with open(self._tmp, "w", encoding="utf-8") as f:
                f.write(text + "\n")
            os.replace(self._tmp, self.path)
        except FileNotFoundError:
            if self.dir.is_dir():  # the directory exists: something else is wrong
                self._failed("the temporary file vanished")
            # else: no run directory (yet): the recorder reports that
        except OSError as exc:
            self._failed(exc.strerror or str(exc))

    def _failed(self, why: str) -> None:
        try:
            self._tmp.unlink(missing_ok=True)
        except OSError:
            pass
        self._errors.warning("status", "cannot write %s: %s", self.path, why)


def _us(value: Any) -> str:
    return "-" if value is None else f"{value:.0f} us"


def progress(snapshot: Mapping[str, Any]) -> str:
    """``t 12.3 / 60 s (20 %)`` (with a duration) or ``t 12.3 s``: the station time the scans have
    covered (the last scan's ``t`` plus a period), as ``summary.json``'s ``duration`` counts it."""
    scans, period = snapshot.get("scans") or 0, snapshot.get("period") or 0.0
    t = float(snapshot.get("t") or 0.0) + period if scans else 0.0
    duration = snapshot.get("duration")
    if duration:
        return f"t {t:.1f} / {duration:g} s ({100 * t / duration:.0f} %)"
    return f"t {t:.1f} s"


def one_line(snapshot: Mapping[str, Any]) -> str:
    """The live line: progress, scans, overruns (and lateness p99 on the real-time clock; each task's in a
    multi-task run), problems."""
    parts = [str(snapshot.get("station", "")), progress(snapshot)]
    tasks = snapshot.get("tasks")
    rows = tasks.items() if isinstance(tasks, Mapping) and tasks else [("", snapshot)]
    for name, task in rows:  # a multi-task run: each task's scans, overruns and lateness
        if not isinstance(task, Mapping):
            continue
        parts.append(f"{name + ' ' if name else ''}{task.get('scans', 0)} scans")
        if snapshot.get("clock") == "realtime":
            parts.append(f"{task.get('overruns', 0)} overruns")
            parts.append(f"late p99 {_us(task.get('lateness_p99_us'))}")
        elif task.get("overruns"):
            parts.append(f"{task.get('overruns')} overruns")
    devices: Mapping[str, Mapping[str, int]] = snapshot.get("devices") or {}
    stale = sum(int(d.get("stale", 0)) for d in devices.values())
    if stale:
        parts.append(f"{stale} stale")
    if snapshot.get("warnings"):
        parts.append(f"{len(snapshot['warnings'])} warnings")
    fault = snapshot.get("fault")
    if fault:
        who = fault.get("component")
        parts.append(f"FAULT {who + ': ' if who else ''}{fault.get('reason', '')}")
    elif snapshot.get("state") == "ended":
        parts.append(describe_end(snapshot.get("ended"), snapshot.get("reason") or ""))
    return "  ".join(p for p in parts if p)


class TerminalLine:
    """Observer: one live status line on a terminal ``stream``; nothing at all when it is not a TTY."""

    def __init__(self, stream: TextIO):
        self.stream = stream
        try:
            self.tty = bool(stream.isatty())
        except (AttributeError, ValueError, OSError):
            self.tty = False
        self._width = shutil.get_terminal_size((100, 24)).columns if self.tty else 0

    def __call__(self, snapshot: Mapping[str, Any]) -> None:
        if not self.tty:
            return
        line = one_line(snapshot)
        if len(line) >= self._width:  # a wrapped line cannot be rewritten with \r
            line = line[:max(self._width - 2, 1)] + "…"
        end = "\n" if snapshot.get("state") == "ended" else ""
        try:
            self.stream.write(f"{CLEAR_LINE}{line}{end}")
            self.stream.flush()
        except (OSError, ValueError):
            self.tty = False  # the terminal went away: stop writing to it


# ---- reading a run back (hilsplc status) ---------------------------------------------------------


def process_start(pid: int) -> int | None:
    """Process ``pid``'s start time: field 22 of ``/proc/PID/stat`` (clock ticks since boot); None if unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text(encoding="ascii", errors="replace")
        return int(stat[stat.rindex(")") + 2:].split()[19])  # after "pid (comm) ": field 3 (state) on
    except (OSError, ValueError, IndexError):
        return None


def boot_id() -> str | None:
    """This boot's id (``/proc/sys/kernel/random/boot_id``); None if unknown."""
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text(encoding="ascii").strip() or None
    except OSError:
        return None


def pid_exists(pid: Any) -> bool | None:
    """Whether a process ``pid`` exists here (``kill(pid, 0)``); None if unknown or not a pid."""
    if not isinstance(pid, int) or isinstance(pid, bool) or pid <= 0:
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, owned by another user
    except OSError:
        return None
    return True


def run_alive(record: Mapping[str, Any]) -> tuple[bool | None, str]:
    """Whether the process that wrote ``record`` (a status.json) still runs, and how that was decided.

    Alive when process ``pid`` exists, has the recorded ``pid_start`` and this is the recorded
    ``boot_id``'s boot; a pid that exists with another start time (or after a reboot) is another
    process that got the number. A record without ``pid_start`` (an older hilsplc) is judged by the
    pid alone. Returns ``(alive, how)``: ``alive`` None when it cannot be told; ``how`` is ``""``
    when pid and start time decided, else a phrase for the output.
    """
    pid = record.get("pid")
    exists = pid_exists(pid)
    if not exists or not isinstance(pid, int):
        return exists, "" if exists is False else "its pid cannot be checked"
    start = record.get("pid_start")
    if not isinstance(start, int) or isinstance(start, bool):
        return True, "judged by the pid alone: status.json has no start time (an older record)"
    recorded_boot, this_boot = record.get("boot_id"), boot_id()
    if recorded_boot and this_boot and recorded_boot != this_boot:
        return False, f"the machine was rebooted since: pid {pid} is another process"
    now = process_start(pid)
    if now is None:
        if pid_exists(pid) is False:  # it ended meanwhile
            return False, ""
        return True, "judged by the pid alone: its start time cannot be read here"
    if now != start:
        return False, f"pid {pid} is now another process (started at tick {now}, the run at {start})"
    return True, ""


def from_summary(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The snapshot fields that a run's final ``summary.json`` gives."""
    timing = summary.get("timing") or {}
    ended = summary.get("ended")
    out: dict[str, Any] = {
        "state": "ended" if ended else "running",
        "station": summary.get("station"),
        "clock": summary.get("clock"),
        "period": summary.get("period"),
        "duration": summary.get("requested_duration"),
        "scans": summary.get("scans", 0),
        "ended": ended,
    }
    if ended:
        out.update({
            "t": round(float(summary.get("duration") or 0.0) - float(summary.get("period") or 0.0), 9)
            if summary.get("scans") else 0.0,
            "overruns": timing.get("overruns", 0),
            "skipped": summary.get("skipped_scans", 0),
            "lateness_p99_us": (timing.get("lateness") or {}).get("p99"),
            "execution_p99_us": (timing.get("execution") or {}).get("p99"),
            "warnings": list(summary.get("warnings") or []),
            "fault": summary.get("fault"),
            "reason": summary.get("reason"),
            "exit_code": summary.get("exit_code"),
            "wall": summary.get("wall_time"),
            "devices": summary.get("device_counts"),
        })
    return out


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _count(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _opt(check: Any) -> Any:
    return lambda v: v is None or check(v)


def _str(v: Any) -> bool:
    return isinstance(v, str)


def _counts(v: Any) -> bool:
    """Per device: counts, and its ``state`` and ``reason`` (strings)."""
    return isinstance(v, dict) and all(isinstance(c, dict) and all(_str(n) if k in ("state", "reason") else _count(n)
                                                                   for k, n in c.items()) for c in v.values())


def _floats(v: Any) -> bool:
    return isinstance(v, dict) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v.values())


def _plain_values(v: Any) -> bool:
    return isinstance(v, dict) and all(x is None or isinstance(x, (bool, int, float, str)) for x in v.values())


def _fault(v: Any) -> bool:
    return isinstance(v, dict) and _opt(_str)(v.get("reason")) and _opt(_str)(v.get("component"))


def _strings(v: Any) -> bool:
    return isinstance(v, list) and all(isinstance(x, str) for x in v)


def _positive(v: Any) -> bool:
    return _number(v) and v > 0


_STATUS_TYPES: dict[str, tuple[str, Any]] = {  # what hilsplc status reads of status.json: key -> (what, check)
    "state": ("'running' or 'ended'", lambda v: v in ("running", "ended")),
    "station": ("a string", _str), "clock": ("a string", _str), "host": ("a string", _str),
    "period": ("a positive number", _positive), "t": ("a number", _number),
    "duration": ("a positive number or null", _opt(_positive)),
    "scans": ("a whole number >= 0", _count), "overruns": ("a whole number >= 0", _count),
    "skipped": ("a whole number >= 0", _count),
    "lateness_p99_us": ("a number or null", _opt(_number)), "execution_p99_us": ("a number or null", _opt(_number)),
    "devices": ("an object of counts", _opt(_counts)), "warnings": ("a list of strings", _opt(_strings)),
    "fault": ("null or an object with a reason", _opt(_fault)), "ended": ("a string or null", _opt(_str)),
    "reason": ("a string or null", _opt(_str)), "exit_code": ("a whole number or null", _opt(_count)),
    "wall": ("a number or null", _opt(_number)), "updated": ("a number", _number),
    "pid": ("a whole number", _count), "pid_start": ("a whole number or null", _opt(_count)),
    "boot_id": ("a string or null", _opt(_str)),
    "values": ("an object of numbers", _opt(_floats)), "forced": ("an object of numbers", _opt(_floats)),
    "units": ("an object of strings", _opt(lambda v: isinstance(v, dict) and all(map(_str, v.values())))),
    "parameters": ("an object of values", _opt(_plain_values)), "changes": ("a whole number >= 0", _opt(_count)),
    "live": ("a string or null", _opt(_str)), "control": ("a string or null", _opt(_str)),
}
_SUMMARY_TYPES: dict[str, tuple[str, Any]] = {  # what from_summary reads of summary.json
    "station": ("a string", _str), "clock": ("a string", _str),
    "period": ("a positive number", _positive),
    "requested_duration": ("a positive number or null", _opt(_positive)),
    "duration": ("a number >= 0 or null", _opt(lambda v: _number(v) and v >= 0)),
    "scans": ("a whole number >= 0", _count), "skipped_scans": ("a whole number >= 0", _count),
    "ended": ("a string or null", _opt(_str)), "reason": ("a string or null", _opt(_str)),
    "timing": ("an object", _opt(lambda v: isinstance(v, dict) and _opt(_count)(v.get("overruns"))
                                 and all(_opt(lambda x: isinstance(x, dict) and _opt(_number)(x.get("p99")))(v.get(k))
                                         for k in ("lateness", "execution")))),
    "warnings": ("a list of strings", _opt(_strings)), "fault": ("null or an object with a reason", _opt(_fault)),
    "exit_code": ("a whole number or null", _opt(_count)), "wall_time": ("a number or null", _opt(_number)),
    "device_counts": ("an object of counts", _opt(_counts)),
}


def _read_json(path: Path, types: Mapping[str, tuple[str, Any]]) -> dict[str, Any] | None:
    """The JSON object at ``path`` (None when there is none), its keys of ``types`` checked: UsageError naming
    the file and what is wrong (not UTF-8, malformed or cut-off JSON, not an object, a key of the wrong type)."""
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise UsageError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except (OSError, ValueError) as exc:
        raise UsageError(f"{path}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    if not isinstance(data, dict):
        raise UsageError(f"{path}: not a JSON object (a {'null' if data is None else type(data).__name__})")
    for key, (what, ok) in types.items():
        if key in data and not ok(data[key]):
            raise UsageError(f"{path}: {key} must be {what}, not {data[key]!r:.60}")
    return data


def _consistent(path: Path, covered: float, period: float, scans: int, key: str) -> None:
    """UsageError unless the station time ``covered`` is a whole number of periods holding the ``scans``."""
    slots = covered / period
    if scans and (abs(slots - round(slots)) > 1e-6 or round(slots) < scans):
        raise UsageError(f"{path}: {key} ({covered - period if key == 't' else covered:g} s) disagrees with the "
                         f"period ({period:g} s) and the {scans} scans")


def find_run(path: str | Path) -> Path:
    """``path`` itself when it is a run directory, else its newest run subdirectory (e.g. ``runs/``)."""
    p = Path(path)
    if not p.is_dir():
        raise UsageError(f"{p}: no such directory")
    if (p / STATUS_FILE).exists() or (p / SUMMARY_FILE).exists():
        return p
    runs = [d for d in p.iterdir() if d.is_dir() and ((d / STATUS_FILE).exists() or (d / SUMMARY_FILE).exists())]
    if not runs:
        raise UsageError(f"{p}: not a run directory (no {STATUS_FILE} or {SUMMARY_FILE}) and holds none")
    return max(runs, key=lambda d: d.stat().st_mtime)


def read_run(run_dir: str | Path) -> dict[str, Any]:
    """What ``hilsplc status`` shows about ``run_dir`` (see the module docstring); adds ``run_dir``, ``alive``."""
    d = find_run(run_dir)
    status = _read_json(d / STATUS_FILE, _STATUS_TYPES)
    summary = _read_json(d / SUMMARY_FILE, _SUMMARY_TYPES)
    if summary is not None and summary.get("ended"):  # a final summary: what the output is computed from
        missing = [k for k in ("station", "clock", "period", "scans", "duration") if k not in summary]
        if missing:
            raise UsageError(f"{d / SUMMARY_FILE}: a final summary without {', '.join(missing)}")
        _consistent(d / SUMMARY_FILE, summary["duration"], summary["period"], summary["scans"], "duration")
        req = summary.get("requested_duration")
        if summary["ended"] == "duration" and req is not None and not (
                summary["duration"] - summary["period"] < req <= summary["duration"] + 1e-9):
            raise UsageError(f"{d / SUMMARY_FILE}: the run ended by its duration, but requested_duration ({req:g} s) "
                             f"is not the {summary['duration']:g} s it ran")
    if status is not None and isinstance(status.get("t"), (int, float)) and "period" in status:
        _consistent(d / STATUS_FILE, status["t"] + status["period"], status["period"], status.get("scans", 0), "t")
    if status is None and summary is None:
        raise UsageError(f"{d}: neither {STATUS_FILE} nor {SUMMARY_FILE} is readable")
    out: dict[str, Any] = dict(status or {})
    if summary is not None and (summary.get("ended") or status is None or status.get("state") == "ended"):
        out.update({k: v for k, v in from_summary(summary).items() if v is not None or k not in out})
    out["run_dir"] = str(d)
    mcap = d / "scan.mcap"
    if mcap.is_file():
        from hilsplc.record.recover import has_footer
        out["mcap_needs_recovery"] = not has_footer(mcap)
    here = out.get("host") in (None, socket.gethostname())
    if out.get("state") != "running":
        out["alive"], out["alive_how"] = False, ""
    elif here:
        out["alive"], out["alive_how"] = run_alive(out)
    else:
        out["alive"], out["alive_how"] = None, f"it runs on {out.get('host')}, not here"
    return out

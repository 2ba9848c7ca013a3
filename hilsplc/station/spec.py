"""Station files: parsed once into typed, validated, frozen objects.

A station file is YAML with the top-level sections ``station``, ``scan``,
``devices``, ``blocks`` and ``record`` (see ``docs/stations.md`` and the files in
``stations/``). :func:`load_station` reads it, applies ``--set KEY=VALUE``
overrides by dotted path, validates every section and every device and block
instance against the schema its type declares, and returns a :class:`Station`.

Every error is a :class:`~hilsplc.errors.StationError` naming the file, line and
column, and the key, never another exception, whatever the file holds (``yamlsrc`` bounds
its size, nesting, aliases, characters and tags). ``--set`` values go through the same
validation and are located as ``--set KEY=VALUE``.

Beyond each key's schema: instance names (keys under ``devices``/``blocks``) are
identifiers (``[A-Za-z_][A-Za-z0-9_]*``: they become ``devices.NAME`` keys and CSV headers;
signal names are checked as the wiring is, in ``image``); ``scan.realtime.cpus`` must be
CPUs this process may run on. :func:`check_runnable` holds what a run needs beyond a valid station (the clock,
the duration); ``hilsplc check`` and ``hilsplc run`` both call it.
"""
from __future__ import annotations

import hashlib
import importlib
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hilsplc.contract.logs import LEVELS, LogSpec, log_spec
from hilsplc.contract.params import Param, Schema, did_you_mean
from hilsplc.contract.text import bad_char, shown
from hilsplc.errors import Location, StationError, UsageError
from hilsplc.station.instances import InstanceSpec, instances, station_types
from hilsplc.station.overrides import SECTIONS, apply_override
from hilsplc.station.registry import Registry
from hilsplc.station.tasks import TaskSpec, default_task, parse_tasks, resolved_tasks
from hilsplc.station.yamlsrc import MAX_BYTES, LocMap, copy_tree, decode, loads

MIN_PERIOD, MAX_PERIOD = 1e-3, 10.0
"""Bounds of ``scan.period`` [s]."""
MAX_DURATION = 365 * 86400.0
"""Longest ``scan.duration`` or ``--duration`` [s] (one year; null runs until stopped)."""
MIN_FSYNC, MAX_FSYNC = 0.01, 3600.0
"""Bounds of a non-zero ``record.fsync_interval`` [s]."""


RECORD_FORMATS = ("csv", "mcap", "both")
"""The values of ``record.format``."""


def mcap_missing() -> str | None:
    """None when the ``mcap`` package can be imported, else the message that says how to install it."""
    try:
        importlib.import_module("mcap.writer")
    except ImportError:
        return "needs the mcap package, which is not installed: pip install 'hilsplc[mcap]'"
    return None


def _station_name(value: str) -> str | None:
    if (not value.strip() or value != value.strip() or bad_char(value, key=True) or "/" in value or "\\" in value
            or value.startswith(".")):
        return ("expected a name usable in a directory name (no '/', '\\', line breaks or control characters; "
                "no leading '.' or spaces)")
    return None


def _record_format(value: str) -> str | None:
    return mcap_missing() if value != "csv" else None


def _fsync_interval(value: float) -> str | None:
    if value != 0 and not MIN_FSYNC <= value <= MAX_FSYNC:
        return f"must be 0 (never) or from {MIN_FSYNC} s to {MAX_FSYNC:g} s, got {value} s"
    return None


STATION_SCHEMA = Schema((
    Param("name", "str", check=_station_name, doc="station name (used in records and run directory names)"),
    Param("description", "str", default=""),
    Param("seed", "int", default=0, minimum=0, doc="random seed of the run (noise, disturbances)"),
))
SCAN_SCHEMA = Schema((
    Param("period", unit="s", minimum=MIN_PERIOD, maximum=MAX_PERIOD, doc="scan period"),
    Param("clock", "choice", default=None, choices=("virtual", "realtime"), nullable=True,
          doc="default clock; when absent: virtual if every device is simulated, else realtime"),
    Param("duration", unit="s", default=None, nullable=True, minimum=0.0, exclusive_minimum=True, maximum=MAX_DURATION,
          doc="default run duration; absent = until stopped"),
    Param("overrun", "mapping", default={}),
    Param("realtime", "mapping", default={}),
    Param("timing", "choice", default="summary", choices=("summary", "detailed"),
          doc="per-device and per-block timing: count, mean and max on every 16th scan (summary), or on every "
              "scan with p50/p99 histograms (detailed); the phases are timed every scan, with histograms"),
))
OVERRUN_SCHEMA = Schema((
    Param("max_consecutive", "int", default=5, minimum=1,
          doc="fault after this many consecutive overrunning scans"),
    Param("max_scan_periods", default=10.0, unit="1", minimum=1.0,
          doc="fault when one scan takes longer than this many periods"),
    Param("grace_scans", "int", default=0, minimum=0,
          doc="overruns in the first N scans are counted but never fault"),
))
REALTIME_SCHEMA = Schema((
    Param("spin", unit="s", default=None, nullable=True, minimum=0.0,
          doc="sleep to deadline - spin, then busy-wait (costs CPU, cuts lateness); default (null): a margin "
              "the clock learns from its own oversleeps, at most min(0.3 * period, 2 ms); 0 turns it off"),
    Param("fifo_priority", "int", default=None, nullable=True, minimum=1, maximum=99,
          doc="SCHED_FIFO priority, when the process may (a warning otherwise)"),
    Param("cpus", "list", default=None, nullable=True, doc="CPU affinity"),
    Param("timer_slack", "bool", default=True, doc="set the timer slack to 1 ns (prctl)"),
))
RECORD_SCHEMA = Schema((
    Param("dir", "str", default="runs",
          doc="folder under which run directories are made (relative to the working directory)"),
    Param("fsync_interval", unit="s", default=1.0, minimum=0.0, check=_fsync_interval,
          doc="fsync the record this often, off the scan path (0 = never)"),
    Param("format", "choice", default="csv", choices=RECORD_FORMATS, check=_record_format,
          doc="scan.csv, scan.mcap (Foxglove, PlotJuggler; needs the mcap extra) or both"),
    Param("csv_writer", "choice", default="process", choices=("scan", "process"),
          doc="who formats the CSV rows: a writer process fed through shared memory (process: the scan thread "
              "only copies the values), or the scan thread (scan: one pwrite a row, a full disk seen at once)"),
    Param("every", "int", default=1, minimum=1, maximum=1_000_000,
          doc="record every N-th scan (of each task; its table gets a scan column); the statistics cover every scan"),
))
LIVE_SCHEMA = Schema((
    Param("host", "str", default="127.0.0.1",
          doc="address the Foxglove server binds (any other than loopback: read-only unless allow_changes)"),
    Param("port", "int", default=None, nullable=True, minimum=0, maximum=65535,
          doc="Foxglove WebSocket port (0: a free port; null: no Foxglove server; --live sets it)"),
    Param("rate", unit="Hz", default=20.0, minimum=0.0, exclusive_minimum=True, maximum=1000.0,
          doc="messages per second on /hilsplc/image (the scans are decimated to it)"),
    Param("forceable", "names", default=(), doc="signals that 'hilsplc force' and Foxglove may force"),
    Param("allow_changes", "bool", default=False,
          doc="allow parameter changes and forces over a Foxglove server bound to a non-loopback address"),
    Param("control", "bool", default=True,
          doc="serve the control socket RUN_DIR/control.sock (hilsplc set, force, unforce)"),
))
LOG_SCHEMA = Schema((
    Param("level", "choice", default="warning", choices=LEVELS,
          doc="level of every logger not named in loggers (-v lowers it to info)"),
    Param("loggers", "mapping", default={},
          doc="logger name -> level, e.g. {canopen: error, hilsplc.serial_scale: debug}"),
))


@dataclass(frozen=True)
class OverrunPolicy:
    max_consecutive: int = 5
    max_scan_periods: float = 10.0
    grace_scans: int = 0


@dataclass(frozen=True)
class RealtimeOptions:
    spin: float | None = None
    """The spin margin [s]; None (the default): learned by the clock (:class:`hilsplc.contract.clock.RealtimeClock`)."""
    fifo_priority: int | None = None
    cpus: tuple[int, ...] | None = None
    timer_slack: bool = True


@dataclass(frozen=True)
class ScanSpec:
    period: float
    clock: str | None
    duration: float | None
    overrun: OverrunPolicy
    realtime: RealtimeOptions
    timing: str = "summary"


@dataclass(frozen=True)
class RecordSpec:
    dir: str = "runs"
    fsync_interval: float = 1.0
    format: str = "csv"
    """``csv``, ``mcap`` or ``both`` (:data:`RECORD_FORMATS`)."""
    every: int = 1
    """Record every N-th scan (of each task); 1: every scan."""
    csv_writer: str = "process"
    """Who formats the CSV rows: ``process`` (:mod:`hilsplc.record.csv_process`) or ``scan`` (the scan thread)."""


@dataclass(frozen=True)
class LiveSpec:
    """The ``live:`` section: the online mode (see ``docs/online.md``)."""

    host: str = "127.0.0.1"
    port: int | None = None
    """None: no Foxglove server."""
    rate: float = 20.0
    forceable: tuple[str, ...] = ()
    allow_changes: bool = False
    control: bool = True
    where: Location | None = field(default=None, compare=False)
    """Where the section is (``forceable``'s value when given): errors about it name that line."""


@dataclass(frozen=True)
class Station:
    """A validated station. ``resolved`` is plain data (every default filled in)."""

    name: str
    description: str
    seed: int
    path: Path | None
    text: str
    scan: ScanSpec
    devices: tuple[InstanceSpec, ...]
    blocks: tuple[InstanceSpec, ...]
    record: RecordSpec
    resolved: Mapping[str, Any]
    overrides: tuple[str, ...]
    log: LogSpec = LogSpec()
    live: LiveSpec = LiveSpec()
    tasks: tuple[TaskSpec, ...] = ()
    """The declared tasks (:mod:`hilsplc.station.tasks`); empty: one task at ``scan.period``."""

    @property
    def digest(self) -> str:
        """sha256 of the resolved station (canonical JSON)."""
        blob = json.dumps(self.resolved, sort_keys=True, separators=(",", ":"), default=str)
        return hashlib.sha256(blob.encode()).hexdigest()

    @property
    def main_period(self) -> float:
        """The period of the default task (``scan.csv``'s rows, ``summary.json``'s ``period``): ``scan.period``
        without ``tasks:``."""
        return default_task(self.tasks).period if self.tasks else self.scan.period

    @property
    def simulated(self) -> bool:
        """True when no device touches hardware."""
        return all(getattr(d.type.cls, "SIMULATED", False) for d in self.devices)

    @property
    def default_clock(self) -> str:
        return self.scan.clock or ("virtual" if self.simulated else "realtime")

    @property
    def source(self) -> str:
        return str(self.path) if self.path else "<station>"


def _section(tree: LocMap, name: str, required: bool) -> LocMap:
    if name not in tree:
        if required:
            raise StationError(f"missing section {name!r}", location=tree.loc, key=name)
        return LocMap(loc=tree.loc)
    sec = tree[name]
    if sec is None:
        return LocMap(loc=tree.where(name))
    if not isinstance(sec, LocMap):
        raise StationError("expected a mapping", location=tree.where(name), key=name)
    return sec


def _sub(parent: LocMap, key: str, value: Any) -> LocMap:
    if isinstance(value, LocMap):
        return value
    if isinstance(value, Mapping):
        return LocMap(value, loc=parent.where(key))
    raise StationError("expected a mapping", location=parent.where(key), key=key)


def available_cpus() -> frozenset[int]:
    """The CPUs this process may run on (its affinity mask; all of ``os.cpu_count()`` where there is none)."""
    if hasattr(os, "sched_getaffinity"):
        return frozenset(os.sched_getaffinity(0))
    return frozenset(range(os.cpu_count() or 1))


def _ranges(cpus: frozenset[int]) -> str:
    out: list[str] = []
    for c in sorted(cpus):
        if out and out[-1].split("-")[-1] == str(c - 1):
            out[-1] = f"{out[-1].split('-')[0]}-{c}"
        else:
            out.append(str(c))
    return ",".join(out)


def _cpus(raw: Any, rt_raw: LocMap) -> tuple[int, ...] | None:
    """``scan.realtime.cpus`` as CPU numbers this process may run on (the raw list: floats are refused)."""
    if raw is None:
        return None
    where, key = rt_raw.where("cpus"), "scan.realtime.cpus"
    given = rt_raw.get("cpus")
    if not given or not all(isinstance(c, int) and not isinstance(c, bool) for c in given):
        raise StationError(f"expected a non-empty list of CPU numbers (integers), or null, got {shown(given)}",
                           location=where, key=key)
    have = available_cpus()
    missing = sorted(set(given) - have)
    if missing:
        raise StationError(f"CPU {', '.join(map(str, missing))} not available on this machine "
                           f"(this process may run on CPUs {_ranges(have)})", location=where, key=key)
    return tuple(given)


def check_runnable(station: Station, clock_name: str, duration: float | None, *, need_duration: bool = True) -> None:
    """Refuse what a run of ``station`` on ``clock_name`` for ``duration`` [s] cannot do (UsageError).

    ``duration`` is the run's (``--duration`` or ``scan.duration``): positive, finite, at most
    MAX_DURATION. A virtual clock needs a duration (unless ``need_duration`` is False:
    ``hilsplc check``, which cannot know ``--duration``) and only simulated devices (it
    would scan hardware as fast as the CPU allows). ``hilsplc check`` and ``hilsplc run``
    both call this, so check refuses everything run refuses before it starts."""
    if duration is not None and not (math.isfinite(duration) and 0 < duration <= MAX_DURATION):
        raise UsageError(f"must be a positive number of seconds up to {MAX_DURATION:.0f} (one year), got {duration}",
                         option="--duration")
    if duration is None and clock_name == "virtual" and need_duration:
        raise UsageError("a virtual-clock run needs a duration (scan.duration or --duration): "
                         "it would never end", option="--duration")
    if clock_name == "virtual" and not station.simulated:
        hardware = [d.name for d in station.devices if not getattr(d.type.cls, "SIMULATED", False)]
        where = "--clock" if station.scan.clock != "virtual" else "scan.clock"
        raise UsageError(f"devices {', '.join(hardware)} drive real hardware: a virtual clock would scan them "
                         "as fast as the CPU allows; use the realtime clock", option=where)


def _plain(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


_TREES: dict[tuple[str, str], Any] = {}
"""The last texts parsed, ``(source, text) -> tree``: a sweep loads one station many times."""


def _parsed(text: str, source: str) -> Any:
    """``loads(text, source)``, parsed once per text: a fresh copy of the tree every call."""
    key = (source, text)
    tree = _TREES.get(key)
    if tree is None:
        tree = loads(text, source)
        if len(_TREES) >= 8:
            _TREES.clear()
        _TREES[key] = tree
    return copy_tree(tree)


def parse_station(text: str, registry: Registry, *, source: str = "<station>", path: Path | None = None,
                  overrides: Sequence[str] = ()) -> Station:
    """Validate station ``text`` (YAML) against ``registry``; see :func:`load_station`."""
    tree = _parsed(text, source)
    if not isinstance(tree, LocMap):
        raise StationError("a station file must be a mapping of sections", location=Location(source, 1, 1))
    for assignment in overrides:
        apply_override(tree, assignment)
    for key in tree:
        if key not in SECTIONS:
            raise StationError(f"unknown section{did_you_mean(key, SECTIONS)} (sections: {', '.join(SECTIONS)})",
                               location=tree.key_loc.get(key, tree.loc), key=key)
    st = STATION_SCHEMA.validate(_section(tree, "station", True), prefix="station",
                                 where=_section(tree, "station", True), what="keys of this section")
    scan_raw = _section(tree, "scan", True)
    scan = SCAN_SCHEMA.validate(scan_raw, prefix="scan", where=scan_raw, what="keys of this section")
    ov_raw = _sub(scan_raw, "overrun", scan_raw.get("overrun") or {})
    ov = OVERRUN_SCHEMA.validate(ov_raw, prefix="scan.overrun", where=ov_raw, what="keys of this section")
    rt_raw = _sub(scan_raw, "realtime", scan_raw.get("realtime") or {})
    rt = REALTIME_SCHEMA.validate(rt_raw, prefix="scan.realtime", where=rt_raw, what="keys of this section")
    rec_raw = _section(tree, "record", False)
    rec = RECORD_SCHEMA.validate(rec_raw, prefix="record", where=rec_raw, what="keys of this section")
    log_raw = _section(tree, "log", False)
    log = log_spec(LOG_SCHEMA.validate(log_raw, prefix="log", where=log_raw, what="keys of this section"), log_raw)
    live_raw = _section(tree, "live", False)
    lv = LIVE_SCHEMA.validate(live_raw, prefix="live", where=live_raw, what="keys of this section")
    live = LiveSpec(lv["host"], lv["port"], lv["rate"], tuple(lv["forceable"]), lv["allow_changes"], lv["control"],
                    where=live_raw.where("forceable") if "forceable" in live_raw else live_raw.loc)
    # every type at once, before any is resolved: a lazy registry loads all it needs first, so a type
    # two loaded plugins provide is a conflict whichever section needed the second plugin
    registry.require([*station_types(_section(tree, "devices", False), "device"),
                      *station_types(_section(tree, "blocks", False), "block")])
    tasks = (parse_tasks(tree["tasks"], scan["period"], ov, tree, OVERRUN_SCHEMA, OverrunPolicy)
             if "tasks" in tree else None)
    devices = instances(_section(tree, "devices", False), "devices", registry, scan["period"], tasks)
    blocks = instances(_section(tree, "blocks", False), "blocks", registry, scan["period"], tasks)
    names: dict[str, str] = {}
    for inst in devices + blocks:
        if inst.name in names:
            raise StationError(f"instance name already used by {names[inst.name]}", location=inst.location,
                               key=f"{inst.kind}s.{inst.name}")
        names[inst.name] = f"{inst.kind}s.{inst.name}"
    if not devices and not blocks:
        raise StationError("a station needs at least one device or block", location=tree.loc, key="devices")
    cpus = _cpus(rt["cpus"], rt_raw)
    scan_spec = ScanSpec(
        period=scan["period"], clock=scan["clock"], duration=scan["duration"],
        overrun=OverrunPolicy(ov["max_consecutive"], ov["max_scan_periods"], ov["grace_scans"]),
        timing=scan["timing"],
        realtime=RealtimeOptions(rt["spin"], rt["fifo_priority"], cpus,
                                 rt["timer_slack"]))
    if scan_spec.realtime.spin is not None and scan_spec.realtime.spin >= scan_spec.period:
        raise StationError("spin must be shorter than the scan period", location=rt_raw.where("spin"),
                           key="scan.realtime.spin")

    def inst_plain(inst: InstanceSpec) -> dict[str, Any]:
        d: dict[str, Any] = {"type": inst.type.name, **_plain(inst.params)}
        if inst.signals:
            d["signals"] = dict(inst.signals)
        if inst.kind == "device":
            d["stale_limit"] = inst.stale_limit
            d["safe_timeout"] = inst.stop_deadline
        if inst.task is not None:
            d["task"] = inst.task.name
        return d

    resolved = {
        "station": _plain(st),
        "scan": {"period": scan_spec.period, "clock": scan_spec.clock, "duration": scan_spec.duration,
                 "timing": scan_spec.timing, "overrun": _plain(ov),
                 "realtime": {**_plain(rt), "spin": scan_spec.realtime.spin}},
        "devices": {i.name: inst_plain(i) for i in devices},
        "blocks": {i.name: inst_plain(i) for i in blocks},
        "record": {k: v for k, v in _plain(rec).items()  # the defaults of the new keys left out: the hash as before
                   if (k, v) not in (("every", 1), ("csv_writer", "process"))},
        "log": {"level": log.level, "loggers": dict(log.loggers)},
    }
    if "live" in tree:  # a station without the section resolves as before (its hash unchanged)
        resolved["live"] = _plain(lv)
    if tasks:
        resolved["tasks"] = resolved_tasks(tasks)
    return Station(name=st["name"], description=st["description"], seed=st["seed"], path=path, text=text,
                   scan=scan_spec, devices=devices, blocks=blocks,
                   record=RecordSpec(rec["dir"], rec["fsync_interval"], rec["format"], rec["every"], rec["csv_writer"]),
                   resolved=resolved,
                   overrides=tuple(overrides), log=log, live=live, tasks=tasks or ())


def load_station(path: str | Path, registry: Registry, overrides: Sequence[str] = ()) -> Station:
    """Read, override and validate the station file at ``path``.

    Raises StationError (file:line:col, key, message) for anything wrong; touches no hardware.
    """
    p = Path(path)
    source = str(p) if not bad_char(str(p), key=True) else shown(str(p), 200)
    try:
        with p.open("rb") as f:
            data = f.read(MAX_BYTES + 1)  # a bounded read: /dev/zero or a huge file is refused, not read
    except OSError as exc:
        raise StationError(f"cannot read station file: {exc.strerror or exc}", location=Location(source)) from None
    return parse_station(decode(data, source), registry, source=source, path=p, overrides=overrides)


__all__ = ["Station", "LiveSpec", "ScanSpec", "RecordSpec", "InstanceSpec", "OverrunPolicy", "RealtimeOptions",
           "load_station", "parse_station", "apply_override", "check_runnable", "available_cpus"]

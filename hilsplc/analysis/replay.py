"""Replay: the blocks of a recorded run re-run on its recorded device inputs (``hilsplc replay``).

``hilsplc replay RUN_DIR [--set KEY=VALUE]... [--out DIR]`` reads, from the run directory,
``station.yaml`` (the station text), ``summary.json`` (the run's ``overrides``, its ``signals``
with the component that wrote each, ``replay.seed`` and ``period``) and ``scan.csv``. It then:

1. parses the station text with the run's overrides, then the replay's ``--set``, then its
   ``devices`` section replaced: **none of the run's devices is built**, so a replay never touches
   hardware (not even for a rig's run) and needs no device plugin. In place of each device, a
   :class:`RecordedDevice` of the same name writes the signals that device wrote in the run, with
   their recorded units, from the recorded rows (so the wiring is checked as in a run: a block that
   reads a signal no device wrote and no block computes is refused), and one
   :class:`RecordingCheck` reads every block output and counts the rows that differ from the
   recording;
2. runs that station through the executive (:class:`hilsplc.Session`, the virtual clock), one scan
   per recorded row at the row's slot (skipped scans stay skipped: the executive's ``schedule``),
   with the run's seed: the executive's every rule holds (the non-finite check, faults, the
   record, the summary);
3. the new run directory (default ``RUN_DIR/replay-<UTC time>``, or ``--out``) is a run like any
   other (``scan.csv``, ``station.yaml``, ``summary.json`` with ``replay_of``, ``replay.sets``,
   ``replay.rows_recorded`` and, in the check device's facts, ``devices.<check>.differences``: per
   block output, how many rows differ from the recording and by how much at most): ``compare`` and
   ``plot`` read it as any run, and it can be replayed in turn.

**Open loop.** The recorded device inputs do not react to a change: when a ``--set`` changes a block
whose outputs reach, through the wiring, a signal a device read (a command to the testbed), the
replay logs a warning naming the recorded inputs that would have been different in a closed loop,
and records them in its summary's ``replay.open_loop_inputs`` (the commands in ``replay.open_loop``;
:mod:`hilsplc.analysis.open_loop`). The closed-loop what-if is ``hilsplc whatif`` (docs/whatif.md).

**Multi-task runs** (``tasks:``): each recorded device runs in its task and reads that task's table
(``scan.TASK.csv``), and each task with block outputs has its own check device (``replay_check`` for
the default task, ``replay_check_TASK`` for the others); the replay's tables are the run's.

**Exactness.** Without ``--set``, every column equals the recorded one bit for bit: blocks are
functions of the image, the scan time, the period and the seed (their generators are drawn from
the run's ``replay.seed``), values are read back exactly (``repr`` in ``scan.csv``). The replay
assumes what the device contract says: devices write the image in ``read``, at the start of a
scan.

**Not replayable** (:class:`NotReplayable`, exit status 2, naming the run directory and file):
a missing or unreadable file, or one that is not UTF-8 (``scan.csv``: ASCII) text; a summary
without ``signals`` and their writers, or one that says ``"replayable": false`` (and why), or whose
``period`` is not a positive number of seconds (or ``replay``, ``overrides``, ``scans``,
``skipped_scans``, ``ended`` of the wrong type); a ``scan.csv`` whose header does not match the
summary's signals, a malformed row (file:line: not one finite number per column, or one beyond
``MAX_VALUE`` of :mod:`hilsplc.analysis.runs`), or rows missing: a first row not at ``t = 0``,
times not increasing, a time that is not a whole number of periods, more slots missing between
rows than the run skipped, or (for a run that ended) another number of rows than its scans; a ``--set`` of
``devices.*``, ``scan.period``, ``tasks.*`` or a block's ``task`` (the inputs, their times and tasks are the
recording's); a multi-task run in which a task skipped scans; a block that
looks up a device. A run that faulted or was killed mid-way is replayable up to its last row; a
block fault in the replay ends it with the rows before it recorded (exit status 3).
"""
from __future__ import annotations

import json
import logging
import math
from array import array
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, NoReturn

from hilsplc.analysis.open_loop import open_loop
from hilsplc.analysis.reruns import new_run_dir, recorded_changes
from hilsplc.analysis.runs import MAX_VALUE, SLOT_TOLERANCE
from hilsplc.contract.component import Device, Ports, Status
from hilsplc.contract.hookspecs import hookimpl
from hilsplc.contract.params import Param
from hilsplc.errors import HilsError, StationError
from hilsplc.record.recorder import SCAN_CSV, STATION_COPY, SUMMARY
from hilsplc.session import Session
from hilsplc.station.image import STATUS_PREFIX, status_signal
from hilsplc.station.registry import Registry, load_registry
from hilsplc.station.spec import parse_station

log = logging.getLogger("hilsplc")


class NotReplayable(HilsError):
    """A run directory cannot be replayed (or a replay's option is invalid): exit status 2."""


class Recording:
    """What a run directory holds for a replay (checked as it is read; see the module docstring)."""

    def __init__(self, run_dir: Path):
        self.dir = run_dir
        self.summary = self._summary()
        self.station_text = self._read(STATION_COPY)
        signals = self.summary.get("signals")
        if not isinstance(signals, list) or not all(isinstance(s, dict) and all(isinstance(s.get(k), str) for k in
                                                                                ("name", "unit", "writer"))
                                                    for s in signals):
            self.refuse(SUMMARY, "it does not say which component wrote each signal (a record made before "
                                 "hilsplc recorded signals with their writers)")
        self.signals: list[dict[str, str]] = signals
        replay = self.summary.get("replay") or {}
        if not isinstance(replay, dict):
            self.refuse(SUMMARY, f"replay must be an object, not {replay!r:.60}")
        if self.summary.get("replayable") is False:
            self.refuse(SUMMARY, str(replay.get("not_replayable") or "the run says so"))
        seed = replay.get("seed", self.summary.get("seed"))
        if not isinstance(seed, int) or isinstance(seed, bool):
            self.refuse(SUMMARY, "the run's random seed is not recorded (replay.seed)")
        self.seed: int = seed
        period = self.summary.get("period")
        if not (isinstance(period, (int, float)) and not isinstance(period, bool) and math.isfinite(period)
                and period > 0):
            self.refuse(SUMMARY, f"period must be a positive number of seconds, not {period!r:.60}")
        self.period = float(period)
        overrides = self.summary.get("overrides") or []
        if not isinstance(overrides, list) or not all(isinstance(o, str) for o in overrides):
            self.refuse(SUMMARY, f"overrides must be a list of strings, not {overrides!r:.60}")
        for key in ("scans", "skipped_scans"):
            value = self.summary.get(key)
            if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < 0):
                self.refuse(SUMMARY, f"{key} must be a whole number >= 0, not {value!r:.60}")
        ended = self.summary.get("ended")
        if ended is not None and not isinstance(ended, str):
            self.refuse(SUMMARY, f"ended must be a string or null, not {ended!r:.60}")
        self.overrides: list[str] = overrides
        self.inputs = [s for s in signals if str(s["writer"]).startswith("devices.")]
        self.tasks: dict[str, dict[str, Any]] = self._tasks()
        """A multi-task run's tasks (``summary.json``'s ``tasks``: each with its ``table`` and ``columns``)."""
        self.header = self._header()

    def refuse(self, name: str, why: str) -> NoReturn:
        raise NotReplayable(f"{self.dir / name}: not replayable: {why}")

    def _read(self, name: str) -> str:
        try:
            return (self.dir / name).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            return self.refuse(name, f"cannot be read ({getattr(exc, 'strerror', None) or exc})")

    def _summary(self) -> dict[str, Any]:
        if not self.dir.is_dir():
            raise NotReplayable(f"{self.dir}: not a run directory")
        try:
            summary = json.loads(self._read(SUMMARY))
        except ValueError as exc:
            return self.refuse(SUMMARY, f"malformed JSON ({exc})")
        return summary if isinstance(summary, dict) else self.refuse(SUMMARY, "not a JSON object")

    def _tasks(self) -> dict[str, dict[str, Any]]:
        tasks = self.summary.get("tasks")
        if tasks is None:
            return {}
        if not isinstance(tasks, dict) or not all(
                isinstance(v, dict) and isinstance(v.get("table"), str) and "/" not in v["table"]
                and isinstance(v.get("columns"), list) and isinstance(v.get("devices"), list) for v in tasks.values()):
            self.refuse(SUMMARY, "tasks must map each task to its table, columns and devices")
        for name, task in tasks.items():
            if task.get("skipped_scans"):
                self.refuse(SUMMARY, f"task {name} skipped {task['skipped_scans']} scans: a multi-task run is "
                                     "replayed only when no task skipped a scan")
        return tasks

    def task_of(self, device: str) -> str | None:
        """The task ``device`` ran in (None for a run without tasks)."""
        return next((n for n, t in self.tasks.items() if device in t["devices"]), None)

    def table_of(self, task: str | None) -> str:
        return SCAN_CSV if task is None else str(self.tasks[task]["table"])

    def _header(self, table: str = SCAN_CSV) -> list[str]:
        try:
            with open(self.dir / table, encoding="ascii") as f:
                first = f.readline()
        except (OSError, UnicodeDecodeError) as exc:
            return self.refuse(table, f"cannot be read ({getattr(exc, 'strerror', None) or exc})")
        header = first.rstrip("\n").split(",")
        signals = self.signals
        task = next((t for t in self.tasks.values() if t["table"] == table), None)
        if task is not None:
            unit = {s["name"]: s["unit"] for s in self.signals}
            signals = [{"name": n, "unit": unit.get(n, "?")} for n in task["columns"]]
        expected = ["t[s]"] + [f"{s['name']}[{s['unit']}]" for s in signals]
        if header != expected:
            self.refuse(table, f"its header ({','.join(header)[:200]}) does not match the signals of "
                               f"{SUMMARY} ({','.join(expected)[:200]})")
        return [h.split("[", 1)[0] for h in header]

    def header_of(self, table: str) -> list[str]:
        """The column names of ``table`` (checked against the summary)."""
        return self.header if table == SCAN_CSV else self._header(table)

    def rows(self, table: str = SCAN_CSV) -> Iterator[list[float]]:
        """Every complete row of ``table`` (``scan.csv``), as numbers, read as they are needed (a long run's
        record is never held in memory). A last row without its line end (cut off by a kill) is left out."""
        width = len(self.header_of(table))
        n = 1  # the last line read whole
        try:
            with open(self.dir / table, encoding="ascii") as f:
                f.readline()
                for n, line in enumerate(f, start=2):
                    if not line.endswith("\n"):
                        return
                    try:
                        row = [float(x) for x in line.split(",")]
                    except ValueError:
                        row = []
                    if len(row) != width or not all(abs(x) <= MAX_VALUE for x in row):
                        self.refuse(f"{table}:{n}", f"malformed row (expected {width} finite numbers of "
                                                       f"magnitude at most {MAX_VALUE:g})")
                    yield row
        except UnicodeDecodeError as exc:
            self.refuse(table, f"not ASCII text after line {n} (a byte {exc.object[exc.start]:#04x})")
        except OSError as exc:
            self.refuse(table, f"cannot be read ({exc.strerror or exc})")

    def check_rows(self) -> int:
        """Read every row once before the replay starts: numbers, a first row at t = 0, increasing
        times, no more slots missing than the run skipped. Returns the number of rows."""
        count, slot, last = 0, 0, -math.inf
        for n, row in enumerate(self.rows(), start=2):
            t = row[0]
            if count == 0 and t != 0.0:
                self.refuse(f"{SCAN_CSV}:{n}", f"the first row is at t = {t!r} s, not 0: rows are missing")
            if not t > last:
                self.refuse(f"{SCAN_CSV}:{n}", f"t = {t!r} s does not follow {last!r} s")
            if abs(t / self.period - round(t / self.period)) > SLOT_TOLERANCE:
                self.refuse(f"{SCAN_CSV}:{n}", f"t = {t!r} s is not a whole number of periods of {self.period:g} s "
                                               f"(the period of {SUMMARY}): the time column disagrees with it")
            count, last, slot = count + 1, t, round(t / self.period)
        if not count:
            self.refuse(SCAN_CSV, "no scan recorded")
        gaps = slot - (count - 1)
        skipped = self.summary.get("skipped_scans")
        if self.summary.get("ended") is not None and isinstance(skipped, int) and gaps > skipped:
            self.refuse(SCAN_CSV, f"rows are missing: {gaps} slots are missing between rows but the run skipped "
                                  f"{skipped} scans")
        scans = self.summary.get("scans")
        if self.summary.get("ended") is not None and isinstance(scans, int) and count != scans:
            self.refuse(SCAN_CSV, f"{count} complete rows, but {SUMMARY} counts {scans} scans")
        return count


CHECK = "replay_check"
"""The name of the :class:`RecordingCheck` device of a replay (``_`` appended while a device of the run has it)."""


class RecordedDevice(Device):
    """Stands in for one device of the recorded run: each scan, writes the signals that device wrote.

    Parameters: ``run`` (the run directory), ``writes`` (signal -> unit: the signals the device wrote).
    The columns are read from ``scan.csv`` in ``on_configure`` (the rows were checked before); ``read``
    puts the next row's values into the image (one row per scan: the executive scans the recorded
    slots only)."""

    TYPE = "replay.recorded"
    SIMULATED = True
    PARAMS = (Param("run", "str", doc="the recorded run directory"),
              Param("writes", "mapping", doc="signal -> unit: what the device wrote in the run"),
              Param("status", "bool", default=False,
                    doc="replay the device's recorded status column too: STALE in the scans it was STALE"),
              Param("table", "str", default=SCAN_CSV, doc="the record's table of its task (scan.TASK.csv)"))

    def ports(self) -> Ports:
        return Ports({}, {str(k): str(v) for k, v in self.params["writes"].items()})

    def on_configure(self) -> None:
        rec = Recording(Path(self.params["run"]))
        table = self.params["table"]
        index = {n: k for k, n in enumerate(rec.header_of(table))}
        cols = [index[str(name)] for name in self.params["writes"]]
        self._columns = [array("d") for _ in cols]
        for row in rec.rows(table):
            for col, store in zip(cols, self._columns):
                store.append(row[col])
        self._slots = [self.slot[str(name)] for name in self.params["writes"]]
        self._row = 0
        self._stale = array("b")
        status_col = index.get(status_signal(self.name)) if self.params["status"] else None
        if status_col is not None:
            self._stale.extend(1 if row[status_col] == 1.0 else 0 for row in rec.rows(table))
        self._n = len(self._columns[0]) if self._columns else (len(self._stale) if status_col is not None else -1)
        self.stale_reason = "STALE in the recorded run"

    def read(self, t: float) -> Status:
        i = self._row
        if 0 <= self._n <= i:
            self.fault_reason = f"no recorded row for t = {t} s"
            return Status.FAULT
        image = self.image
        for slot, store in zip(self._slots, self._columns):
            image[slot] = store[i]
        self._row = i + 1
        if self._stale and self._stale[i]:
            return Status.STALE
        return Status.OK


class RecordingCheck(Device):
    """Reads every block output of a replay and counts, per signal, the rows that differ from the recording.

    Parameters: ``run``, ``reads`` (signal -> unit). Its facts (``info()``, kept in the summary under
    ``devices.<name>``): ``differences`` (signal -> ``rows``, ``max_abs``) and ``rows_recorded``."""

    TYPE = "replay.check"
    SIMULATED = True
    STATUS_COLUMN = False  # hilsplc's own instrument, not a device of the run: no column of its own
    PARAMS = (Param("run", "str", doc="the recorded run directory"),
              Param("reads", "mapping", doc="signal -> unit: the block outputs to compare"),
              Param("table", "str", default=SCAN_CSV, doc="the record's table of its task (scan.TASK.csv)"))

    def ports(self) -> Ports:
        return Ports({str(k): str(v) for k, v in self.params["reads"].items()}, {})

    def on_configure(self) -> None:
        rec = Recording(Path(self.params["run"]))
        table = self.params["table"]
        index = {n: k for k, n in enumerate(rec.header_of(table))}
        self._names = [str(n) for n in self.params["reads"] if str(n) in index]
        cols = [index[n] for n in self._names]
        self._columns = [array("d") for _ in cols]
        self._rows_recorded = 0
        for row in rec.rows(table):
            self._rows_recorded += 1
            for col, store in zip(cols, self._columns):
                store.append(row[col])
        self._slots = [self.slot[n] for n in self._names]
        self._rows = [0] * len(self._names)
        self._max = [0.0] * len(self._names)
        self._row = 0

    def write(self, t: float) -> Status:
        i, image = self._row, self.image
        for k, (slot, store) in enumerate(zip(self._slots, self._columns)):
            d = image[slot] - store[i]
            if d:
                self._rows[k] += 1
                if abs(d) > self._max[k]:
                    self._max[k] = abs(d)
        self._row = i + 1
        return Status.OK

    def info(self) -> Mapping[str, Any]:
        rows, top = getattr(self, "_rows", []), getattr(self, "_max", [])
        names = getattr(self, "_names", [])
        return {"rows_recorded": getattr(self, "_rows_recorded", 0),
                "differences": {n: {"rows": r, "max_abs": m} for n, r, m in zip(names, rows, top)}}


class _ReplayTypes:
    """The replay's device types, registered as any plugin's are (through the registry's hooks)."""

    @staticmethod
    @hookimpl
    def hilsplc_device_types() -> list[type[Device]]:
        return [RecordedDevice, RecordingCheck]


def replay_registry(registry: Registry) -> Registry:
    """``registry``'s blocks with the replay's device types in place of every device type."""
    own = load_registry({"replay": _ReplayTypes}, entry_points=False)
    if own.broken:
        raise own.broken[0]
    return Registry(devices=dict(own.devices), blocks=dict(registry.blocks), plugins=[*registry.plugins, *own.plugins],
                    broken=list(registry.broken))


def replay_session(rec: Recording, sets: Sequence[str], registry: Registry) -> Session:
    """The replay's :class:`~hilsplc.session.Session`: the recorded station, the run's overrides, ``sets``,
    its devices replaced by recorded ones and the check (module docstring), on the virtual clock."""
    for s in sets:
        key = s.partition("=")[0].strip()
        if (key in ("devices", "scan.period", "tasks") or key.startswith(("devices.", "tasks."))
                or (key.startswith("blocks.") and key.endswith(".task"))):
            raise NotReplayable(f"--set {s}: a replay re-runs the blocks on the recorded device inputs, at the "
                                f"recorded periods, in the recorded tasks: {key} cannot change")
    writers: dict[str, dict[str, str]] = {}
    for s in rec.inputs:
        writers.setdefault(str(s["writer"]).removeprefix("devices."), {})[str(s["name"])] = str(s["unit"])
    check = CHECK
    while check in writers:
        check += "_"
    outputs = {str(s["name"]): str(s["unit"]) for s in rec.signals if str(s["writer"]).startswith("blocks.")}
    # in the run's device order (its status columns'), so that the replay's columns are the run's
    scanned = [str(s["name"])[len(STATUS_PREFIX):] for s in rec.signals
               if s["writer"] == "scan" and str(s["name"]).startswith(STATUS_PREFIX)]
    order = [*scanned, *(w for w in writers if w not in scanned)]
    devices = [f"devices.{name}=" + json.dumps({"type": RecordedDevice.TYPE, "run": str(rec.dir),
                                                "writes": writers.get(name, {}), "status": name in scanned,
                                                "stale_limit": None, **_in_task(rec, rec.task_of(name))})
               for name in order]
    for task in rec.tasks or [None]:  # a check per task, of the outputs of that task's blocks (its own columns)
        blocks = set(rec.tasks[task].get("blocks") or ()) if task is not None else None
        mine = {n: u for n, u in outputs.items() if blocks is None or _writer(rec, n) in blocks}
        if mine:
            name = check if task is None or rec.tasks[task]["table"] == SCAN_CSV else f"{check}_{task}"
            devices.append(f"devices.{name}=" + json.dumps({"type": RecordingCheck.TYPE, "run": str(rec.dir),
                                                             "reads": mine, **_in_task(rec, task)}))
    overrides = [*rec.overrides, *sets, "devices={}", *devices]
    seed = None if any(s.partition("=")[0].strip() == "station.seed" for s in sets) else rec.seed
    reg = replay_registry(registry)
    source = str(rec.dir / STATION_COPY)
    try:
        station = parse_station(rec.station_text, reg, source=source, overrides=overrides)
        if station.record.format == "mcap":  # a replay reads scan.csv: it records one too
            station = parse_station(rec.station_text, reg, source=source, overrides=[*overrides, "record.format=both"])
        return Session(station, clock="virtual", seed=seed, registry=reg)
    except StationError as exc:
        raise NotReplayable(f"{rec.dir}: not replayable: {exc}") from None


def _in_task(rec: Recording, task: str | None) -> dict[str, str]:
    """A replaced device's keys for a multi-task run: its ``task`` and its ``table``."""
    return {} if task is None else {"task": task, "table": rec.table_of(task)}


def _writer(rec: Recording, signal: str) -> str:
    """The name of the block that wrote ``signal`` in the run ("" for none)."""
    return next((str(s["writer"]).removeprefix("blocks.") for s in rec.signals if s["name"] == signal), "")


def replay(run_dir: Path, sets: Sequence[str], out: Path | None,
           registry: Registry) -> tuple[int, Path, dict[str, Any]]:
    """Replay ``run_dir`` with ``sets`` into ``out`` (default ``run_dir/replay-<UTC time>``).

    Returns (exit status, the replay's directory, its summary). Raises NotReplayable."""
    rec = Recording(run_dir)
    session = replay_session(rec, sets, registry)
    n_rows = rec.check_rows()
    slots = [round(row[0] / rec.period) for row in rec.rows()]
    out = out or new_run_dir(run_dir, "replay")
    loop = open_loop(sets, session.assembly.image.signals, rec.signals, [b.name for b in session.assembly.blocks])
    if loop is not None:  # a change inside the loop: the recorded inputs would have reacted to it
        log.warning("replay: %s", loop.message())
    base = {"replay_of": str(rec.dir), "overrides": [*rec.overrides, *sets],
            "replay": {"of": str(rec.dir), "sets": list(sets), "rows_recorded": n_rows,
                       "open_loop_inputs": loop.inputs_json() if loop else [],
                       "open_loop": loop.as_json() if loop else None}}
    online, refused = recorded_changes(session.assembly, rec.summary)
    if refused:
        rec.refuse(SUMMARY, refused)
    result = session.executive(out, duration=(slots[-1] + 1) * rec.period, summary_base=base,
                               schedule=None if rec.tasks else slots, online=online).run()
    return result.exit_code, out, result.summary


def differences(summary: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Per block output of a replay's summary: the rows that differ from the recording, and the largest difference."""
    for facts in (summary.get("devices") or {}).values():
        if isinstance(facts, Mapping) and "differences" in facts:
            return dict(facts["differences"])
    return {}


__all__ = ["NotReplayable", "RecordedDevice", "Recording", "RecordingCheck", "differences", "replay",
           "replay_registry", "replay_session"]

"""A recorded run, read back: its rows, its columns with units and its summary, checked as they are read.

Contract: :func:`load_run` reads a run directory (``scan.csv``, ``summary.json``) into a :class:`Run`
or raises :class:`~hilsplc.errors.CompareError` naming the file (``file:line`` for a row) and what is
wrong; :func:`finished_run` is the run of an experiment's row, or None for one that did not run or
cannot be read. Every analysis tool reads runs through this module, so that none of them computes a
figure from a damaged record. A record is refused (:func:`load_run`) when:

* a file is missing where one is needed (``scan.csv``), is a directory, cannot be read, or is not
  UTF-8 text; ``summary.json`` (optional: a record from elsewhere may have none) is not a JSON object;
* the header of ``scan.csv`` is not ``t[s]`` then ``name[unit]`` cells with distinct names, or does
  not match the ``signals`` (names and units, in order) that ``summary.json`` lists;
* a row does not have one number per header cell, a value is not finite (the executive records none)
  or larger in magnitude than :data:`MAX_VALUE`, the last row has no line end (cut off), or there
  are fewer than two rows;
* ``summary.json``'s ``period`` is there but is not a positive finite number of seconds (``null``, 0,
  a negative number, NaN, ``"0.1 s"``), or the time column disagrees with it (or, without one, with
  itself): the times must be ``slot * period`` for increasing slots starting at 0 (so duplicated,
  reordered or dropped rows are found), with no more slots missing than the summary's
  ``skipped_scans`` (none without it, for a run that ended);
* a final summary (``ended`` set) counts another number of ``scans`` than there are rows;
* a key the tools use has the wrong type (``station``, ``scans``, ``skipped_scans``, ``ended``,
  ``signals``, ``resolved_station``, ``overrides``).

A run still being written (its summary is the first one, ``ended`` null) is read as far as it has
been recorded (the recorder writes whole rows); a scans count or a slot gap is checked only in a
final summary.
"""
from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hilsplc.errors import CompareError

MAX_VALUE = 1e12
"""Largest magnitude a recorded value may have: anything above is taken as a damaged record (no signal
of a wheel on soil, in SI units, comes near it)."""
SLOT_TOLERANCE = 1e-6
"""How far (in periods) a recorded time may be from ``slot * period``."""


@dataclass(frozen=True)
class Run:
    path: Path
    t: np.ndarray
    columns: dict[str, np.ndarray]
    period: float
    station: str
    summary: Mapping[str, Any] = field(default_factory=dict)
    """``summary.json`` as read and checked (empty for a record without one)."""
    units: Mapping[str, str] = field(default_factory=dict)
    """Each column's unit, from the header of ``scan.csv``."""
    table: str = "scan.csv"
    """The file its rows are from (a multi-task run's other tasks: ``scan.TASK.csv``)."""

    def signal(self, name: str) -> np.ndarray:
        try:
            return self.columns[name]
        except KeyError:
            raise CompareError(f"{self.path / self.table}: no signal {name!r} "
                               f"(signals: {', '.join(self.columns)})") from None


def read_text(path: Path) -> str:
    """The UTF-8 text of ``path``; CompareError naming it when it is missing, a directory, unreadable or not UTF-8."""
    if path.is_dir():
        raise CompareError(f"{path}: a directory, not a file")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CompareError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CompareError(f"{path}: not UTF-8 text (byte {exc.start} is {data[exc.start]:#04x})") from None


def _kind(value: Any) -> str:
    return "null" if value is None else type(value).__name__


def _positive(value: Any) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
            and value > 0)


def _count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


_TYPES: dict[str, tuple[str, Any]] = {  # key -> (what it must be, the check)
    "station": ("a string", lambda v: isinstance(v, str)),
    "scans": ("a whole number >= 0", _count),
    "skipped_scans": ("a whole number >= 0", _count),
    "ended": ("a string or null", lambda v: v is None or isinstance(v, str)),
    "resolved_station": ("an object", lambda v: isinstance(v, dict)),
    "overrides": ("a list of strings", lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v)),
    "signals": ("a list of {name, unit, writer} objects",
                lambda v: isinstance(v, list) and all(isinstance(s, dict) and isinstance(s.get("name"), str)
                                                      and isinstance(s.get("unit"), str) for s in v)),
}


def read_summary(path: Path, *, required: bool = False) -> dict[str, Any]:
    """``summary.json`` at ``path``, checked (module docstring); ``{}`` when there is none and not ``required``."""
    if not path.exists() and not path.is_symlink() and not required:
        return {}
    text = read_text(path)
    try:
        summary = json.loads(text)
    except ValueError as exc:
        raise CompareError(f"{path}: malformed JSON, cut off or damaged ({exc})") from None
    if not isinstance(summary, dict):
        raise CompareError(f"{path}: not a JSON object (a {_kind(summary)})")
    for key, (what, ok) in _TYPES.items():
        if key in summary and not ok(summary[key]):
            raise CompareError(f"{path}: {key} must be {what}, not {summary[key]!r:.60}")
    if "period" in summary and not _positive(summary["period"]):
        raise CompareError(f"{path}: period must be a positive number of seconds, not {summary['period']!r:.60}")
    return summary


def _header(csv_path: Path, line: str) -> tuple[list[str], list[str]]:
    names, units = [], []
    for k, cell in enumerate(line.split(","), start=1):
        name, bracket, unit = cell.partition("[")
        if not bracket or not unit.endswith("]") or not name.isidentifier():
            raise CompareError(f"{csv_path}:1: header cell {k} ({cell[:40]!r}) is not NAME[UNIT]")
        names.append(name)
        units.append(unit[:-1])
    if names[0] != "t" or units[0] != "s":
        raise CompareError(f"{csv_path}:1: the first column must be t[s], not {line.split(',')[0][:40]!r}")
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise CompareError(f"{csv_path}:1: two columns are named {dup!r}")
    return names, units


def _bad_line(csv_path: Path, lines: list[str], width: int) -> CompareError:
    """The error of the first row that is not ``width`` numbers."""
    for n, line in enumerate(lines[1:], start=2):
        cells = line.split(",")
        if len(cells) != width:
            return CompareError(f"{csv_path}:{n}: {len(cells)} values, the header has {width} columns")
        for cell in cells:
            try:
                float(cell)
            except ValueError:
                return CompareError(f"{csv_path}:{n}: not a number: {cell[:40]!r}")
    return CompareError(f"{csv_path}: malformed scan record")


def _rows(csv_path: Path, text: str) -> tuple[list[str], list[str], np.ndarray]:
    if not text:
        raise CompareError(f"{csv_path}: empty (no header)")
    if not text.endswith("\n"):
        raise CompareError(f"{csv_path}:{text.count(chr(10)) + 1}: the last row is cut off (no line end)")
    lines = text[:-1].split("\n")
    names, units = _header(csv_path, lines[0])
    width = len(names)
    if len(lines) < 3:
        raise CompareError(f"{csv_path}: fewer than two scans recorded ({len(lines) - 1})")
    if any(not line for line in lines):
        raise CompareError(f"{csv_path}:{lines.index('') + 1}: an empty line")
    try:
        data = np.loadtxt(lines[1:], delimiter=",", ndmin=2, comments=None, dtype=float)
    except ValueError:
        raise _bad_line(csv_path, lines, width) from None
    if data.shape[1] != width:
        raise _bad_line(csv_path, lines, width)
    bad = ~(np.abs(data) <= MAX_VALUE)  # NaN too
    if bad.any():
        i, j = (int(x[0]) for x in np.nonzero(bad))
        what = "not finite" if not math.isfinite(data[i, j]) else f"beyond {MAX_VALUE:g} in magnitude"
        raise CompareError(f"{csv_path}:{i + 2}: {names[j]} = {float(data[i, j])!r} is {what}")
    return names, units, data


def _check_times(csv_path: Path, t: np.ndarray, period: float, summary: Mapping[str, Any], said: str) -> None:
    slots = t / period
    whole = np.round(slots)
    off = np.nonzero(np.abs(slots - whole) > SLOT_TOLERANCE)[0]
    if len(off):
        i = int(off[0])
        raise CompareError(f"{csv_path}:{i + 2}: t = {t[i]!r} s is not a whole number of periods of {period:g} s "
                           f"({said}): the time column disagrees with the period")
    if whole[0] != 0:
        raise CompareError(f"{csv_path}:2: the first row is at t = {t[0]!r} s, not 0: rows are missing")
    back = np.nonzero(np.diff(whole) <= 0)[0]
    if len(back):
        i = int(back[0]) + 1
        raise CompareError(f"{csv_path}:{i + 2}: t = {t[i]!r} s does not follow {t[i - 1]!r} s "
                           "(rows duplicated or out of order)")
    gaps = int(whole[-1]) - (len(t) - 1)
    skipped = summary.get("skipped_scans")
    allowed = skipped if isinstance(skipped, int) else (0 if summary.get("ended") or not summary else None)
    if allowed is not None and gaps > allowed:
        raise CompareError(f"{csv_path}: {gaps} scan slots are missing between rows, but the run skipped "
                           f"{allowed} ({said}): rows are missing or the period is wrong")


def _task_table(p: Path, summary: Mapping[str, Any], task: str | None) -> tuple[str, dict[str, Any] | None]:
    """The table of ``task`` in a multi-task run (``scan.csv``, the default task's, when None) and its facts."""
    tasks = summary.get("tasks")
    if not isinstance(tasks, Mapping) or not tasks:
        if task is not None:
            raise CompareError(f"{p}: a run without tasks has no task {task!r} (its one table is scan.csv)")
        return "scan.csv", None
    if task is None:
        task = next((n for n, v in tasks.items() if isinstance(v, Mapping) and v.get("table") == "scan.csv"), None)
    info = tasks.get(task) if task is not None else None
    if not isinstance(info, Mapping) or not isinstance(info.get("table"), str) or "/" in info["table"]:
        raise CompareError(f"{p / 'summary.json'}: no task {task!r} (tasks: {', '.join(map(str, tasks))})")
    return info["table"], dict(info)


def load_run(path: str | Path, task: str | None = None) -> Run:
    """Read and check ``scan.csv`` and ``summary.json`` of a run directory (module docstring); of a multi-task
    run, the table of ``task`` (``scan.TASK.csv``; None: the default task's, ``scan.csv``)."""
    p = Path(path)
    csv_path = p / "scan.csv"
    if not p.is_dir():
        raise CompareError(f"{csv_path}: cannot be read ({p} {'does not exist' if not p.exists() else 'is a file'})")
    summary_path = p / "summary.json"
    summary = read_summary(summary_path)
    table, info = _task_table(p, summary, task)
    csv_path = p / table
    if not csv_path.exists():
        raise CompareError(f"{csv_path}: cannot be read (no such file)")
    names, units, data = _rows(csv_path, read_text(csv_path))
    signals = summary.get("signals")
    if signals is not None:
        if info is not None:
            unit_of = {s["name"]: s["unit"] for s in signals}
            signals = [{"name": n, "unit": unit_of.get(n, "?")} for n in info.get("columns") or ()]
        every = (info or summary).get("record_every")
        expected = ["t[s]"] + (["scan[1]"] if isinstance(every, int) and every > 1 else []) + [
            f"{s['name']}[{s['unit']}]" for s in signals]
        header = [f"{n}[{u}]" for n, u in zip(names, units)]
        if header != expected:
            raise CompareError(f"{csv_path}:1: the header ({','.join(header)[:160]}) does not match the signals of "
                               f"{summary_path} ({','.join(expected)[:160]})")
    t = data[:, 0]
    if info is not None:  # a task's table: its period, scans and skipped slots
        summary = {**summary, "period": info.get("period"), "scans": info.get("scans"),
                   "skipped_scans": info.get("skipped_scans")}
        if not _positive(summary["period"]):
            raise CompareError(f"{summary_path}: the period of task {task!r} must be a positive number of seconds")
    if "period" in summary:
        period, said = float(summary["period"]), f"the period of {summary_path}"
    else:
        period, said = float(np.median(np.diff(t))), "the period the rows give"
        if not period > 0:
            raise CompareError(f"{csv_path}: the time column does not increase")
    every = summary.get("record_every") if info is None else info.get("record_every")
    every = every if isinstance(every, int) and not isinstance(every, bool) and every > 1 else 1
    # decimated: every N-th scan recorded; the gaps between rows are the decimation's (and the skipped slots)
    _check_times(csv_path, t, period, {**summary, "skipped_scans": None, "ended": None} if every > 1 else summary,
                 said)
    scans = summary.get("scans")
    if summary.get("ended") and isinstance(scans, int) and -(-scans // every) != len(t):
        raise CompareError(f"{csv_path}: {len(t)} rows, but {summary_path} counts {scans} scans"
                           + (f", every {every}-th recorded" if every > 1 else ""))
    columns = {n: data[:, i] for i, n in enumerate(names)}
    return Run(p, t, columns, period, str(summary.get("station", p.name)), summary, dict(zip(names, units)), table)


def load_task_run(path: str | Path, task: str | None) -> Run:
    """:func:`load_run` of ``task``'s table when the run has tasks; a run without tasks has one table, read as
    it is (the commands' ``--task`` applies to the multi-task runs among those given)."""
    p = Path(path)
    if task is not None and p.is_dir() and not isinstance(read_summary(p / "summary.json").get("tasks"), Mapping):
        task = None
    return load_run(p, task)


def finished_run(directory: Path, row: Mapping[str, Any] | None) -> Any:
    """The run's record (a :class:`~hilsplc.analysis.compare.Run`), or None if it did not run or cannot be read."""
    if row is None or row.get("ended") in ("not run", "error"):
        return None
    try:
        return load_run(directory)
    except CompareError:
        return None

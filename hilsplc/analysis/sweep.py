"""Parameter sweeps: one station, many runs, one table.

``hilsplc sweep STATION --vary KEY=V1,V2,... [--vary ...]`` runs the station once for every
combination of the varied values (the cartesian product, in order), each as if with
``--set KEY=V`` (same validation), on the virtual clock, into ``OUT/<k>-<key=value,...>/``,
and writes ``OUT/sweep.csv``: one row per run with the varied values, how it ended, the
scans, the steady-state mean of the velocity signal (see :mod:`hilsplc.analysis.compare`;
empty for a run that never reaches steady state), ``steady_velocity`` (the mean over the last
10 s, which does not depend on where steady state starts), ``overshoot`` and ``settling_time``
(:func:`hilsplc.analysis.metrics.transient_metrics`), ``max_abs_v`` (``max |v|``), ``diverged``
and ``diverged_why`` (divergence by what it is: a non-finite velocity, the guard's fault, a
velocity beyond a physical bound, a growing oscillation envelope; see
:mod:`hilsplc.analysis.divergence`); with ``--against ACTUAL_RUN`` also each run's
Table 2 rows against that run.

**Values** (:func:`parse_vary`): a list ``KEY=V1,V2,...`` (each value YAML text, as with
``--set``), or a grid ``KEY=START:STOP:STEP [UNIT]``: START, START + STEP, ... up to and
including STOP, computed in decimal so that the labels are exact (``0.990:0.998:0.002`` gives
``0.990``, ``0.992``, ..., ``0.998``, with as many decimals as the most precise of the three),
with the unit appended (``5:15:5 deg/s`` gives ``5 deg/s``, ``10 deg/s``, ``15 deg/s``). STEP
must be positive, STOP not below START, and STEP must divide STOP - START; an axis holds at
most :data:`MAX_AXIS_POINTS` values and a sweep at most :data:`MAX_RUNS` runs.

Runs go to separate processes (``--jobs``, default the number of CPUs; see
:mod:`hilsplc.analysis.batch`), or to a Dask cluster (``scheduler``; see
:mod:`hilsplc.analysis.sweep_dask`): a sweep never shares a process with a real-time loop.
Both give the same rows.

**Resume** (``resume=True``): ``OUT/sweep.json`` records what the sweep is (the station file's
sha256, the axes, the overrides, the duration, ``against``, the signal); resuming a directory
of another sweep is a UsageError. A point whose run directory holds a complete record
(:func:`complete_record`: ``summary.json`` says it ended by its duration, or by a fault that
is not the record's, with the point's overrides) is not rerun: its row is recomputed from the
record, which gives the same values as the run gave. Any other run directory (a run stopped
halfway, one killed with no final summary) is renamed ``<name>.partial[-k]`` (kept, never
deleted) and the point runs again; so is one whose record :func:`~hilsplc.analysis.runs.load_run`
refuses (a damaged ``scan.csv`` or ``summary.json``: a warning names the file and what is wrong).
An ``against`` run is read and checked before anything runs: a damaged one fails the sweep.
"""
from __future__ import annotations

import csv
import hashlib
import itertools
import json
import logging
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hilsplc.analysis.batch import Row, run_all, run_recorded
from hilsplc.errors import CompareError, StationError, UsageError

if TYPE_CHECKING:
    from hilsplc.analysis.runs import Run

log = logging.getLogger("hilsplc")

MAX_AXIS_POINTS = 10_000
"""Most values a ``START:STOP:STEP`` grid may give."""
MAX_RUNS = 100_000
"""Most runs (combinations) in one sweep."""
DEFINITION = "sweep.json"
"""The file in the sweep directory that says what the sweep is (for a resume)."""

_GRID = re.compile(r"^\s*([-+]?[0-9.]+(?:[eE][-+]?[0-9]+)?)\s*:\s*([-+]?[0-9.]+(?:[eE][-+]?[0-9]+)?)\s*:"
                   r"\s*([-+]?[0-9.]+(?:[eE][-+]?[0-9]+)?)\s*(.*?)\s*$")

Job = tuple[str, tuple[str, ...], float, str, "str | None", str]
"""(station path, overrides, duration, run directory, against, signal)."""


@dataclass(frozen=True)
class Axis:
    key: str
    values: tuple[str, ...]


def parse_vary(text: str) -> Axis:
    """``KEY=V1,V2,...`` or ``KEY=START:STOP:STEP [UNIT]`` -> Axis (see the module docstring).

    Values stay text (YAML, parsed by the station loader)."""
    if "=" not in text:
        raise StationError("expected KEY=V1,V2,... or KEY=START:STOP:STEP (e.g. blocks.dynamics.d=0.990,0.992)",
                           key="--vary")
    key, _, values = text.partition("=")
    if "," not in values and (m := _GRID.match(values)):
        items = grid(m.group(1), m.group(2), m.group(3), m.group(4), where=f"--vary {text}")
    else:
        items = tuple(v.strip() for v in values.split(",") if v.strip())
    if not key.strip() or not items:
        raise StationError("expected KEY=V1,V2,... with at least one value", key=f"--vary {text}")
    return Axis(key.strip(), items)


def grid(start: str, stop: str, step: str, unit: str = "", *, where: str = "--vary") -> tuple[str, ...]:
    """The exact decimal labels ``start, start + step, ..., stop`` (each followed by `` unit``)."""
    try:
        a, b, s = Decimal(start), Decimal(stop), Decimal(step)
    except InvalidOperation:
        raise UsageError(f"not numbers: {start}:{stop}:{step}", option=where) from None
    if not s > 0:
        raise UsageError(f"the step must be positive, got {step}", option=where)
    if b < a:
        raise UsageError(f"the stop {stop} is below the start {start}", option=where)
    count, rest = divmod(b - a, s)
    if rest != 0:
        raise UsageError(f"the step {step} does not divide {stop} - {start} (the last value would be "
                         f"{a + count * s}, not {stop})", option=where)
    n = int(count) + 1
    if n > MAX_AXIS_POINTS:
        raise UsageError(f"{n} values: at most {MAX_AXIS_POINTS} in one grid", option=where)
    places = max(0, *(-int(x.as_tuple().exponent) for x in (a, b, s)))
    suffix = f" {unit}" if unit else ""
    return tuple(f"{a + k * s:.{places}f}{suffix}" for k in range(n))


def combinations(axes: Sequence[Axis]) -> list[tuple[str, ...]]:
    """Every assignment list ``("k1=v1", "k2=v2", ...)`` of the cartesian product, in order."""
    n = 1
    for a in axes:
        n *= len(a.values)
    if n > MAX_RUNS:
        raise UsageError(f"{n} combinations: at most {MAX_RUNS} runs in one sweep", option="--vary")
    return [tuple(f"{a.key}={v}" for a, v in zip(axes, combo))
            for combo in itertools.product(*(a.values for a in axes))]


def axis_values(axes: Sequence[Axis]) -> list[tuple[str, ...]]:
    """Assignment lists that give every value of every axis once, the other axes at their first value
    (what a sweep validates before it runs: the sum of the axes' lengths, not their product)."""
    first = [f"{a.key}={a.values[0]}" for a in axes]
    out = [tuple(first)]
    for k, a in enumerate(axes):
        for v in a.values[1:]:
            out.append(tuple(first[:k] + [f"{a.key}={v}"] + first[k + 1:]))
    return out


def run_dir_name(index: int, assignment: Sequence[str]) -> str:
    short = ",".join(f"{k.split('.')[-1]}={v}" for k, _, v in (a.partition("=") for a in assignment))
    safe = "".join(c if c.isalnum() or c in "=,.-_" else "_" for c in short)
    return f"{index:03d}-{safe}"


@lru_cache(maxsize=4)
def _actual(path: str) -> Run:
    """The ``against`` run, read once per process."""
    from hilsplc.analysis.runs import load_run
    return load_run(path)


def summarise(row: Row, run: Run, against: str | None, signal: str) -> Row:
    """Add the sweep's columns of ``run`` (its record) to ``row`` (how it ended); returns ``row``."""
    from hilsplc.analysis.compare import compare, steady_state
    from hilsplc.analysis.metrics import transient_metrics

    try:
        if len(run.t) < 2:  # as load_run says of such a record
            raise CompareError(f"{run.path / 'scan.csv'}: fewer than two scans recorded")
        v = run.signal(signal)
        ss = steady_state(run.t, v)
        if ss is not None and ss.reached:
            row.update(steady_start=ss.start, steady_mean=ss.mean)
        tm = transient_metrics(run, signal)  # the last-10 s mean, and the diverged flag (hilsplc.analysis.metrics)
        row.update(steady_velocity=tm["steady_velocity"], overshoot=tm["overshoot"],
                   settling_time=tm["settling_time"], diverged=tm["diverged"], diverged_why=tm["diverged_why"],
                   max_abs_v=float(abs(v).max()))
        if against:
            c = compare(run, _actual(against), signal=signal)
            row.update(relative_error=c.relative_error, v_actual=c.v_actual, f_max_at_dt=c.f_max_hils)
            if c.warnings:  # never steady, zero actual velocity: why a figure is empty
                row["note"] = "; ".join(c.warnings)
    except CompareError as exc:
        row["note"] = str(exc)
    return row


def _one(job: Job) -> Row:
    """Run one combination in this (worker) process and summarise it from the run's rows in memory."""
    station_path, overrides, duration, out, against, signal = job
    row, run = run_recorded(station_path, overrides, duration, out)
    return summarise(row, run, against, signal)


def complete_record(out: Path, overrides: Sequence[str]) -> dict[str, Any] | None:
    """The final summary of the run directory ``out`` if it is a complete record of these overrides, else None.

    Complete: ``summary.json`` is final (``ended`` is set), the run ended by its duration or by a
    fault that is not the record's (a deterministic run faults again the same way), its
    ``overrides`` are ``overrides``, and ``scan.csv`` is there."""
    try:
        summary = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(summary, dict) or list(summary.get("overrides") or ()) != list(overrides):
        return None
    fault = summary.get("fault") or {}
    ended = summary.get("ended")
    if ended == "duration" or (ended == "fault" and isinstance(fault, dict) and fault.get("component") != "record"):
        return summary if (out / "scan.csv").is_file() else None
    return None


def _resumed(job: Job) -> Row | None:
    """The row of a point whose run directory is complete, from its record; None if it must run."""
    from hilsplc.analysis.runs import load_run

    station_path, overrides, duration, out, against, signal = job
    summary = complete_record(Path(out), overrides)
    if summary is None:
        return None
    row: Row = {"run": out, "ended": summary["ended"], "reason": summary.get("reason", ""),
                "scans": summary.get("scans")}
    try:
        run = load_run(out)
    except CompareError as exc:  # damaged: the point runs again (its directory set aside, never deleted)
        log.warning("sweep: %s: the point runs again", exc)
        return None
    return summarise(row, run, against, signal)


def _set_aside(out: Path) -> None:
    """Rename an incomplete run directory to ``<name>.partial[-k]`` (kept, never deleted)."""
    if not out.exists():
        return
    k, target = 1, out.with_name(out.name + ".partial")
    while target.exists():
        k += 1
        target = out.with_name(f"{out.name}.partial-{k}")
    out.rename(target)


def definition(station_path: str, axes: Sequence[Axis], overrides: Sequence[str], duration: float,
               against: str | None, signal: str) -> dict[str, Any]:
    """What a sweep is, as ``sweep.json`` holds it (compared on a resume)."""
    try:
        digest = hashlib.sha256(Path(station_path).read_bytes()).hexdigest()
    except OSError as exc:
        raise UsageError(f"cannot read the station file {station_path}: {exc.strerror or exc}") from None
    return {"station": str(station_path), "station_sha256": digest, "axes": [[a.key, list(a.values)] for a in axes],
            "overrides": list(overrides), "duration": duration,
            "against": str(Path(against).resolve()) if against else None, "signal": signal}


def _check_definition(out: Path, wanted: dict[str, Any], resume: bool) -> None:
    path = out / DEFINITION
    if resume and path.exists():
        try:
            had = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise UsageError(f"{path}: cannot read the sweep's definition ({exc})", option="--resume") from None
        differ = [k for k in wanted if k != "station" and had.get(k) != wanted[k]]
        if differ:
            raise UsageError(f"{out} holds another sweep: its {', '.join(differ)} differ ({path})", option="--resume")
    path.write_text(json.dumps(wanted, indent=1) + "\n")


def sweep(station_path: str, axes: Sequence[Axis], *, overrides: Sequence[str] = (), duration: float,
          out: Path, against: str | None = None, signal: str = "v", jobs: int | None = None,
          should_stop: Callable[[], bool] | None = None,
          on_done: Callable[[int, dict[str, Any]], None] | None = None,
          resume: bool = False, scheduler: str | None = None) -> list[dict[str, Any]]:
    """Run every combination and write ``out/sweep.csv``; return its rows.

    ``should_stop`` (a stop signal's flag) is polled while the runs go on: once it is true, the
    runs not started are cancelled, the running ones finish, and the table is written (the
    cancelled rows say ``not run``). ``on_done(index, row)``: see :func:`.batch.run_all` (called
    for the resumed points too, first). ``resume``: see the module docstring. ``scheduler``: the
    address of a Dask scheduler to run the points on (:func:`.sweep_dask.run_on_cluster`)."""
    combos = combinations(axes)
    if against:  # read and checked before anything runs: a damaged actual run fails the sweep (exit 2)
        _actual(str(against))
    if scheduler is not None:  # the workers of a cluster find the files by these paths (a shared file system)
        station_path = str(Path(station_path).resolve())
        out = out.resolve()
        against = str(Path(against).resolve()) if against else None
    out.mkdir(parents=True, exist_ok=True)
    _check_definition(out, definition(station_path, axes, overrides, duration, against, signal), resume)
    jobs_list: list[Job] = [(station_path, tuple(overrides) + combo, duration, str(out / run_dir_name(i, combo)),
                             against, signal) for i, combo in enumerate(combos)]
    rows: list[dict[str, Any]] = [{"run": job[3], "ended": "not run"} for job in jobs_list]

    def finished(i: int, row: dict[str, Any]) -> None:  # kept as each run ends: a Ctrl-C loses none
        rows[i] = {"run": jobs_list[i][3], **row}
        if on_done is not None:
            on_done(i, rows[i])

    todo = list(range(len(jobs_list)))
    if resume:
        todo = []
        for i, job in enumerate(jobs_list):
            row = _resumed(job)
            if row is None:
                _set_aside(Path(job[3]))
                todo.append(i)
            else:
                finished(i, row)
    try:
        pending = [jobs_list[i] for i in todo]

        def done(k: int, row: dict[str, Any]) -> None:
            finished(todo[k], row)

        if scheduler is not None:
            from hilsplc.analysis.sweep_dask import run_on_cluster
            run_on_cluster(_one, pending, scheduler, should_stop=should_stop, on_done=done)
        elif pending:
            run_all(_one, pending, workers=jobs, should_stop=should_stop, on_done=done)
    finally:  # also on Ctrl-C: the table of what finished is written
        for combo, row in zip(combos, rows):
            for assignment in combo:
                k, _, v = assignment.partition("=")
                row[k] = v
        _write_table(out / "sweep.csv", axes, rows, against)
    return rows


COLUMNS = ("ended", "scans", "steady_start", "steady_mean", "steady_velocity", "overshoot", "settling_time",
           "max_abs_v", "diverged", "diverged_why")
AGAINST_COLUMNS = ("v_actual", "relative_error", "f_max_at_dt")


def _write_table(path: Path, axes: Sequence[Axis], rows: list[dict[str, Any]], against: str | None) -> None:
    columns = [a.key for a in axes] + list(COLUMNS) + (list(AGAINST_COLUMNS) if against else [])
    columns += ["reason", "note", "run"]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        for row in rows:
            w.writerow(row)

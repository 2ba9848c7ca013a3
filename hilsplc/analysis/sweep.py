"""Parameter sweeps: one station, many runs, one table.

``hilsplc sweep STATION --vary KEY=V1,V2,... [--vary ...]`` runs the station once for every
combination of the varied values (the cartesian product, in order), each as if with
``--set KEY=V`` (same validation), on the virtual clock, into ``OUT/<k>-<key=value,...>/``,
and writes ``OUT/sweep.csv``: one row per run with the varied values, how it ended, the
scans, the steady-state mean of the velocity signal (see :mod:`hilsplc.analysis.compare`;
empty for a run that never reaches steady state), ``steady_velocity`` (the mean over the last
10 s, which does not depend on where steady state starts), ``v_max`` and ``diverged``
(``max |v| > 3 |steady_velocity|`` or a non-finite velocity: see
:func:`hilsplc.analysis.metrics.diverged`); with ``--against ACTUAL_RUN`` also each run's
Table 2 rows against that run.

Runs go to separate processes (``--jobs``, default the number of CPUs): a sweep never
shares a process with a real-time loop.
"""
from __future__ import annotations

import csv
import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import StationError
from .batch import run_all, run_station


@dataclass(frozen=True)
class Axis:
    key: str
    values: tuple[str, ...]


def parse_vary(text: str) -> Axis:
    """``KEY=V1,V2,...`` -> Axis; values stay text (YAML, parsed by the station loader)."""
    if "=" not in text:
        raise StationError("expected KEY=V1,V2,... (e.g. blocks.dynamics.d=0.990,0.992)", key="--vary")
    key, _, values = text.partition("=")
    items = tuple(v.strip() for v in values.split(",") if v.strip())
    if not key.strip() or not items:
        raise StationError("expected KEY=V1,V2,... with at least one value", key=f"--vary {text}")
    return Axis(key.strip(), items)


def combinations(axes: Sequence[Axis]) -> list[tuple[str, ...]]:
    """Every assignment list ``("k1=v1", "k2=v2", ...)`` of the cartesian product, in order."""
    return [tuple(f"{a.key}={v}" for a, v in zip(axes, combo))
            for combo in itertools.product(*(a.values for a in axes))]


def run_dir_name(index: int, assignment: Sequence[str]) -> str:
    short = ",".join(f"{k.split('.')[-1]}={v}" for k, _, v in (a.partition("=") for a in assignment))
    safe = "".join(c if c.isalnum() or c in "=,.-_" else "_" for c in short)
    return f"{index:03d}-{safe}"


def _one(job: tuple[str, Sequence[str], float, str, str | None, str]) -> dict[str, Any]:
    """Run one combination in this (worker) process and summarise it."""
    from .compare import CompareError, compare, load_run, steady_state
    from .metrics import transient_metrics

    station_path, overrides, duration, out, against, signal = job
    row = run_station(station_path, overrides, duration, out)
    try:
        run = load_run(out)
        v = run.signal(signal)
        ss = steady_state(run.t, v)
        if ss is not None and ss.reached:
            row.update(steady_start=ss.start, steady_mean=ss.mean)
        tm = transient_metrics(run, signal)  # the last-10 s mean, and the diverged flag (hilsplc.analysis.metrics)
        row.update(steady_velocity=tm["steady_velocity"], diverged=tm["diverged"], v_max=float(abs(v).max()))
        if against:
            c = compare(run, load_run(against), signal=signal)
            row.update(relative_error=c.relative_error, v_actual=c.v_actual, f_max_at_dt=c.f_max_hils)
            if c.warnings:  # never steady, zero actual velocity: why a figure is empty
                row["note"] = "; ".join(c.warnings)
    except CompareError as exc:
        row["note"] = str(exc)
    return row


def sweep(station_path: str, axes: Sequence[Axis], *, overrides: Sequence[str] = (), duration: float,
          out: Path, against: str | None = None, signal: str = "v", jobs: int | None = None,
          should_stop: Callable[[], bool] | None = None,
          on_done: Callable[[int, dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Run every combination and write ``out/sweep.csv``; return its rows.

    ``should_stop`` (a stop signal's flag) is polled while the runs go on: once it is true, the
    runs not started are cancelled, the running ones finish, and the table is written (the
    cancelled rows say ``not run``). ``on_done(index, row)``: see :func:`.batch.run_all`."""
    combos = combinations(axes)
    out.mkdir(parents=True, exist_ok=True)
    jobs_list = [(station_path, tuple(overrides) + combo, duration, str(out / run_dir_name(i, combo)),
                  against, signal) for i, combo in enumerate(combos)]
    rows: list[dict[str, Any]] = [{"run": job[3], "ended": "not run"} for job in jobs_list]

    def finished(i: int, row: dict[str, Any]) -> None:  # kept as each run ends: a Ctrl-C loses none
        rows[i] = {"run": jobs_list[i][3], **row}
        if on_done is not None:
            on_done(i, rows[i])

    try:
        run_all(_one, jobs_list, workers=jobs, should_stop=should_stop, on_done=finished)
    finally:  # also on Ctrl-C: the table of what finished is written
        for combo, row in zip(combos, rows):
            for assignment in combo:
                k, _, v = assignment.partition("=")
                row[k] = v
        _write_table(out / "sweep.csv", axes, rows, against)
    return rows


def _write_table(path: Path, axes: Sequence[Axis], rows: list[dict[str, Any]], against: str | None) -> None:
    columns = [a.key for a in axes] + ["ended", "scans", "steady_start", "steady_mean", "steady_velocity", "v_max",
                                       "diverged"]
    if against:
        columns += ["v_actual", "relative_error", "f_max_at_dt"]
    columns += ["reason", "note", "run"]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        for row in rows:
            w.writerow(row)

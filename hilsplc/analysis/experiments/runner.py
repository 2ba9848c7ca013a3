"""Running experiments: every run in worker processes, then the tables and the figures.

Contract: :func:`run_experiments` runs every run of the chosen experiments on the virtual clock in
worker processes (:func:`hilsplc.analysis.batch.run_all`), each into ``OUT/<key>/`` (with ``all``,
``OUT/<exp>/<key>/``), the user's ``--set`` overrides applied to every run before the run's own.
Every station with the overrides is validated before anything runs (a bad value raises
:class:`~hilsplc.errors.UsageError` naming the station). Once ``should_stop`` is true the runs not
started are cancelled; the tables and figures of what finished are still written. Every table is
judged (:func:`~hilsplc.analysis.experiments.verdicts.judge`: the paper's bands unless
``paper_limits`` is false, and ``limits``) before it is written.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from hilsplc.analysis.experiments.catalog import STATIONS, select
from hilsplc.analysis.experiments.declarations import Experiment
from hilsplc.analysis.experiments.tables import Table, experiment_table, write_table
from hilsplc.analysis.experiments.verdicts import check_user_limits, judge
from hilsplc.analysis.limits import Limit
from hilsplc.errors import HilsError, UsageError

Job = tuple[str, tuple[str, ...], str]


def run_job(job: Job) -> dict[str, Any]:
    """One run, in a worker process: ``(station path, overrides, run directory)``."""
    from hilsplc.analysis.batch import run_station
    station, overrides, out = job
    return run_station(station, overrides, None, out)


def _jobs(experiments: Sequence[Experiment], dirs: Mapping[str, Path], overrides: Sequence[str],
          stations: Path) -> list[Job]:
    from hilsplc.station.registry import load_registry
    from hilsplc.station.spec import load_station
    reg = load_registry()
    jobs: list[Job] = []
    for exp in experiments:
        for r in exp.runs:
            path = stations / r.station
            if not path.is_file():
                raise UsageError(f"{exp.name}: station file {path} not found (the experiments run the station files "
                                 "installed with hilsplc, in hilsplc/stations)", option="--stations")
            args = tuple(overrides) + r.overrides
            try:
                station = load_station(path, reg, list(args))
            except HilsError as exc:
                raise UsageError(f"{exp.name} {r.label}: {exc}", option="--set") from None
            if station.record.format == "mcap":
                raise UsageError(f"{exp.name}: the tables and figures read scan.csv: record.format must be csv or "
                                 "both", option="--set")
            if not station.simulated or station.scan.duration is None:
                raise UsageError(f"{exp.name}: {path} must be simulated and have a scan.duration", option="--set")
            jobs.append((str(path), args, str(dirs[exp.name] / r.key)))
    return jobs


@dataclass
class Outcome:
    """What :func:`run_experiments` did: per experiment its directory, its run rows and its table."""

    dirs: dict[str, Path]
    rows: dict[str, dict[str, dict[str, Any]]]
    tables: dict[str, Table]
    figures: dict[str, list[Path]]
    figure_errors: list[str] = field(default_factory=list)


def run_experiments(name: str, out: Path, *, overrides: Sequence[str] = (), workers: int | None = None,
                    should_stop: Callable[[], bool] | None = None, figures: bool = True,
                    stations: Path = STATIONS, progress: TextIO | None = None,
                    limits: Sequence[Limit] = (), paper_limits: bool = True, dpi: int | None = None,
                    fmt: str | None = None) -> Outcome:
    """Run the experiment(s) into ``out``, then write their tables and figures (module docstring; the figures
    at ``dpi`` in the format ``fmt``, PNG by default)."""
    from hilsplc.analysis.batch import Progress, run_all
    experiments = select(name)
    check_user_limits([e.table for e in experiments], limits)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UsageError(f"report directory {out} exists and is not an empty directory", option="--out")
    dirs = {e.name: out / e.name if name == "all" else out for e in experiments}
    jobs = _jobs(experiments, dirs, overrides, stations)
    keys = [(e.name, r.key) for e in experiments for r in e.runs]
    out.mkdir(parents=True, exist_ok=True)
    rows: dict[str, dict[str, dict[str, Any]]] = {e.name: {} for e in experiments}
    labels = [f"{e} {k}" for e, k in keys]
    show = Progress(len(jobs), labels, stream=progress)

    def done(i: int, row: dict[str, Any]) -> None:
        rows[keys[i][0]][keys[i][1]] = row
        show(i, row)

    try:
        run_all(run_job, jobs, workers=workers, should_stop=should_stop, on_done=done)
    finally:  # also on Ctrl-C: what finished gets its tables
        outcome = Outcome(dirs, rows, {}, {})
        for exp in experiments:
            table = experiment_table(exp, dirs[exp.name], rows[exp.name])
            judge(table, limits, paper=paper_limits)
            write_table(table, dirs[exp.name])
            outcome.tables[exp.name] = table
    if figures:
        from hilsplc.analysis.experiments.figures import draw_experiments
        outcome.figures, outcome.figure_errors = draw_experiments(experiments, dirs, rows, workers, dpi=dpi, fmt=fmt)
    return outcome

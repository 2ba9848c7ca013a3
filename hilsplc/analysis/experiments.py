"""The paper's four experiments, declared: which runs each one has, its table, its figures.

Contract:

* :data:`EXPERIMENTS` maps ``exp1`` ... ``exp4`` to an :class:`Experiment` (and :func:`lookup` also
  finds ``rover``, :mod:`.rover_experiment`, which is not one of the paper's and not in ``all``): its runs (each a
  :class:`RunSpec`: a station file of ``stations/``, extra ``--set`` overrides, the role
  ``hils`` or ``actual``, the group it is compared within, e.g. a load, and a legend label),
  the kind of its table and the kinds of its figures (:mod:`hilsplc.analysis.figures`).
* :func:`run_experiments` runs every run of the chosen experiments on the virtual clock in
  worker processes (:func:`hilsplc.analysis.batch.run_all`), each into ``OUT/<key>/`` (with
  ``all``, ``OUT/<exp>/<key>/``), the user's ``--set`` overrides applied to every run before
  the run's own. Every station with the overrides is validated before anything runs (a bad
  value raises :class:`~hilsplc.errors.UsageError` naming the station). Once ``should_stop``
  is true the runs not started are cancelled; the tables and figures of what finished are
  still written.
* :func:`experiment_table` computes an experiment's table from its run directories with the
  tools that define each figure: Table 2 with :func:`~hilsplc.analysis.compare.compare`, the
  steady velocity, overshoot, settling time and sinkage with
  :func:`~hilsplc.analysis.metrics.transient_metrics`, the bar's dip and surge with
  :func:`~hilsplc.analysis.metrics.bar_metrics`; Exp. 2's vibration is the standard deviation
  of ``v`` over the same last 10 s as the steady velocity (:func:`vibration`). A run that did not finish gives ``None``
  cells, never a guess. :func:`write_table` writes ``NAME.txt``, ``NAME.json`` and ``NAME.csv``.
* The paper's own numbers and statements stand in :data:`PAPER` beside ours (in every table).
"""
from __future__ import annotations

import csv
import json
import math
import textwrap
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TextIO

from ..errors import CompareError, HilsError, UsageError

STATIONS = Path(__file__).resolve().parents[2] / "stations"
"""The repository's station files, which the experiments run."""

Role = Literal["hils", "actual"]


@dataclass(frozen=True)
class RunSpec:
    """One run of an experiment: ``key`` names its directory; ``group`` pairs HILS and actual runs."""

    key: str
    station: str
    role: Role
    group: str
    label: str
    overrides: tuple[str, ...] = ()
    params: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Experiment:
    name: str
    title: str
    runs: tuple[RunSpec, ...]
    table: str
    figures: tuple[str, ...]

    def run(self, key: str) -> RunSpec:
        return next(r for r in self.runs if r.key == key)


LOADS = ("3.9", "9.8", "19.6", "28.4", "38.3", "46.1")
CONDITIONS = ("surface", "half-buried")
SPEEDS = ("5", "15")
DAMPING = ("0.990", "0.992", "0.994", "0.996", "0.998")


def _pair(group: str, hils: str, actual: str, label: str = "") -> tuple[RunSpec, RunSpec]:
    suffix = f"-{group}" if group else ""
    tail = f" {label}" if label else ""
    return (RunSpec(f"hils{suffix}", hils, "hils", group, f"HILS{tail}"),
            RunSpec(f"actual{suffix}", actual, "actual", group, f"actual{tail}"))


def _exp4_runs() -> tuple[RunSpec, ...]:
    runs: list[RunSpec] = []
    for w in SPEEDS:
        runs += [RunSpec(f"hils-w{w}-d{d}", f"sim-exp4-hils-w{w}.yaml", "hils", f"w{w}", f"HILS d = {d}",
                         (f"blocks.dynamics.d={d}",), {"omega": float(w), "d": float(d)}) for d in DAMPING]
        runs.append(RunSpec(f"actual-w{w}", f"sim-exp4-actual-w{w}.yaml", "actual", f"w{w}", "actual",
                            (), {"omega": float(w)}))
    return tuple(runs)


EXPERIMENTS: dict[str, Experiment] = {
    "exp1": Experiment("exp1", "Experiment 1: normal travel at 10 deg/s",
                       _pair("", "sim-exp1-hils.yaml", "sim-exp1-actual.yaml"), "table2",
                       ("velocity", "force", "slip_sinkage")),
    "exp2": Experiment("exp2", "Experiment 2: traction loads 3.9 ... 46.1 N",
                       tuple(r for load in LOADS for r in _pair(load, f"sim-exp2-hils-{load}.yaml",
                                                                f"sim-exp2-actual-{load}.yaml", f"{load} N")),
                       "loads", ("velocity", "force", "slip_sinkage")),
    "exp3": Experiment("exp3", "Experiment 3: passage over a 30 mm bar",
                       tuple(r for c in CONDITIONS for r in _pair(c, f"sim-exp3-hils-{c}.yaml",
                                                                  f"sim-exp3-actual-{c}.yaml", c)),
                       "bar", ("bar", "force")),
    "exp4": Experiment("exp4", "Experiment 4: damping coefficient d by wheel speed",
                       _exp4_runs(), "grid", ("grid",)),
}

PAPER: dict[str, dict[str, Any]] = {
    "exp1": {"v_actual": 1.56e-2, "v_hils": 1.58e-2, "relative_error": 0.0539, "f_dt_actual": 2.55,
             "f_dt_hils": 25.02,
             "statement": "Table 2: average velocity 1.56e-2 m/s (actual) and 1.58e-2 m/s (HILS), average relative "
                          "error 5.39 %, maximum driving force at t = dt 2.55 N (actual) and 25.02 N (HILS)"},
    "exp2": {"statement": "Fig. 7, 8: the HILS velocity matches the actual one at steady state; under 28.4 N and "
                          "46.1 N it vibrates significantly; the HILS sinkage is smaller than the actual one "
                          "(no numbers printed)"},
    "exp3": {"statement": "Fig. 10: the velocity drops on contact with the bar and rises when sliding off; the "
                          "HILS velocity shows no large spikes, unlike the actual one (no numbers printed)"},
    "exp4": {"statement": "Fig. 12: at 5 deg/s the HILS velocity equals the actual one at steady state and the "
                          "overshoot decreases as d increases; at 15 deg/s the steady velocity varies with d "
                          "(no numbers printed)"},
}


def lookup(name: str) -> Experiment:
    """The experiment called ``name``: one of :data:`EXPERIMENTS` or ``rover`` (KeyError otherwise)."""
    if name == "rover":
        from .rover_experiment import ROVER
        return ROVER
    return EXPERIMENTS[name]


def select(name: str) -> list[Experiment]:
    """The experiments of ``exp1`` ... ``exp4``, ``rover`` or ``all`` (the paper's four)."""
    if name == "all":
        return list(EXPERIMENTS.values())
    try:
        return [lookup(name)]
    except KeyError:
        raise UsageError(f"no experiment {name!r} (experiments: {', '.join(EXPERIMENTS)}, rover, all)",
                         option="EXPERIMENT") from None


Job = tuple[str, tuple[str, ...], str]


def run_job(job: Job) -> dict[str, Any]:
    """One run, in a worker process: ``(station path, overrides, run directory)``."""
    from .batch import run_station
    station, overrides, out = job
    return run_station(station, overrides, None, out)


def _jobs(experiments: Sequence[Experiment], dirs: Mapping[str, Path], overrides: Sequence[str],
          stations: Path) -> list[Job]:
    from ..plugins import load_registry
    from ..station import load_station
    reg = load_registry()
    jobs: list[Job] = []
    for exp in experiments:
        for r in exp.runs:
            path = stations / r.station
            if not path.is_file():
                raise UsageError(f"{exp.name}: station file {path} not found (experiments run the station files of "
                                 "a checkout of hilsplc: install it with pip install -e)", option="--stations")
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
                    stations: Path = STATIONS, progress: TextIO | None = None) -> Outcome:
    """Run the experiment(s) into ``out``, then write their tables and figures (module docstring)."""
    from .batch import Progress, run_all
    experiments = select(name)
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
            write_table(table, dirs[exp.name])
            outcome.tables[exp.name] = table
    if figures:
        from .figures import draw_experiments
        outcome.figures, outcome.figure_errors = draw_experiments(experiments, dirs, rows, workers)
    return outcome


# --- tables -------------------------------------------------------------------------------------------------

Column = tuple[str, str, str]  # key, heading, format of a float


@dataclass
class Table:
    """An experiment's table: rows of values (None where a figure is not defined), its columns, the paper's."""

    name: str
    title: str
    columns: list[Column]
    rows: list[dict[str, Any]]
    paper: dict[str, Any]
    text: str = ""

    def as_text(self) -> str:
        lines = [self.title, ""]
        if self.text:
            lines.append(self.text)
        else:
            cells = [[cell(r.get(k), f) for k, _, f in self.columns] for r in self.rows]
            widths = [max([len(h)] + [len(c[i]) for c in cells]) + 2 for i, (_, h, _) in enumerate(self.columns)]
            lines.append("".join(f"{h:>{w}s}" for (_, h, _), w in zip(self.columns, widths)))
            lines += ["".join(f"{c:>{w}s}" for c, w in zip(row, widths)) for row in cells]
        lines += ["", *textwrap.wrap(f"paper: {self.paper['statement']}", 100, subsequent_indent="  ")]
        return "\n".join(lines)


TABLE2_COLUMNS: list[Column] = [
    ("quantity", "", "{}"), ("actual", "actual", "{:.4g}"), ("hils", "HILS", "{:.4g}"),
    ("paper_actual", "paper actual", "{:.4g}"), ("paper_hils", "paper HILS", "{:.4g}")]

LOADS_COLUMNS: list[Column] = [
    ("load", "load [N]", "{}"), ("hils_ended", "HILS ended", "{}"), ("v_ss_hils", "HILS v_ss [m/s]", "{:.4e}"),
    ("v_ss_actual", "act. v_ss [m/s]", "{:.4e}"), ("v_ss_difference", "v_ss diff.", "{:+.2%}"),
    ("relative_error", "rel. error", "{:.2%}"), ("overshoot_hils", "HILS overshoot", "{:.2%}"),
    ("sd_hils", "HILS v_sd [m/s]", "{:.2e}"), ("sd_actual", "act. v_sd [m/s]", "{:.2e}"),
    ("sinkage_hils", "HILS sink. [mm]", "{:.2f}"), ("sinkage_actual", "act. sink. [mm]", "{:.2f}"),
    ("diverged_hils", "HILS diverged", "{}")]

BAR_COLUMNS: list[Column] = [
    ("condition", "condition", "{}"), ("role", "run", "{}"), ("v_before", "v_before [m/s]", "{:.4e}"),
    ("dip", "dip [m/s]", "{:.3e}"), ("dip_relative", "dip rel.", "{:.1%}"), ("dip_time", "t_dip [s]", "{:.1f}"),
    ("surge", "surge [m/s]", "{:.3e}"), ("surge_relative", "surge rel.", "{:.1%}"),
    ("surge_time", "t_surge [s]", "{:.1f}")]

GRID_COLUMNS: list[Column] = [
    ("omega", "omega [deg/s]", "{:g}"), ("d", "d", "{:.3f}"), ("ended", "ended", "{}"),
    ("steady_velocity", "v_ss [m/s]", "{:.4e}"), ("v_ss_difference", "v_ss - act.", "{:+.3%}"),
    ("overshoot", "overshoot", "{:.2%}"), ("settling_time", "t_settle [s]", "{:.1f}"),
    ("diverged", "diverged", "{}")]


def cell(value: Any, fmt: str) -> str:
    """A table cell: ``-`` for None or a non-finite number, yes/no for a flag."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return fmt.format(value) if isinstance(value, (int, float)) else str(value)


def write_table(table: Table, out: Path) -> list[Path]:
    """``out/NAME.txt``, ``.json`` (title, columns, rows, the paper's) and ``.csv`` (the rows)."""
    paths = [out / f"{table.name}.{ext}" for ext in ("txt", "json", "csv")]
    paths[0].write_text(table.as_text() + "\n")
    paths[1].write_text(json.dumps({"title": table.title, "columns": [c[0] for c in table.columns],
                                    "rows": table.rows, "paper": table.paper}, indent=2) + "\n")
    with open(paths[2], "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[c[0] for c in table.columns], extrasaction="ignore")
        w.writeheader()
        w.writerows([{k: "" if v is None else v for k, v in r.items()} for r in table.rows])
    return paths


def finished_run(directory: Path, row: Mapping[str, Any] | None) -> Any:
    """The run's record (a :class:`~hilsplc.analysis.compare.Run`), or None if it did not run or cannot be read."""
    from .compare import load_run
    if row is None or row.get("ended") in ("not run", "error"):
        return None
    try:
        return load_run(directory)
    except CompareError:
        return None


def experiment_table(exp: Experiment, out: Path, rows: Mapping[str, Mapping[str, Any]]) -> Table:
    """The experiment's table from its run directories under ``out`` (module docstring)."""
    runs = {r.key: finished_run(out / r.key, rows.get(r.key)) for r in exp.runs}
    ended = {r.key: _ended((rows.get(r.key) or {}).get("ended", "not run"), runs[r.key]) for r in exp.runs}
    if exp.table == "rover":
        from .rover_experiment import rover_table
        return rover_table(exp, runs, ended, rows)
    return {"table2": _table2, "loads": _loads, "bar": _bar, "grid": _grid}[exp.table](exp, runs, ended, rows)


def _ended(ended: str, run: Any) -> str:
    """How a run ended, with the time for one that ended early (``fault at 5.0 s``)."""
    return f"{ended} at {run.t[-1]:.1f} s" if run is not None and ended not in ("duration", "stopped") else ended


def _table2(exp: Experiment, runs: Mapping[str, Any], ended: Mapping[str, str],
            rows_in: Mapping[str, Mapping[str, Any]]) -> Table:
    from .compare import compare
    paper = PAPER[exp.name]
    columns = TABLE2_COLUMNS
    hils, actual = runs["hils"], runs["actual"]
    if hils is None or actual is None:
        text = f"not run: HILS {ended['hils']}, actual {ended['actual']}"
        return Table("table2", exp.title, columns, [], paper, text)
    c = compare(hils, actual)
    rows = [{"quantity": "average velocity at steady state [m/s]", "actual": c.v_actual, "hils": c.v_hils,
             "paper_actual": paper["v_actual"], "paper_hils": paper["v_hils"]},
            {"quantity": "average of relative error", "actual": None, "hils": c.relative_error,
             "paper_actual": None, "paper_hils": paper["relative_error"]},
            {"quantity": "maximum driving force at t = dt [N]", "actual": c.f_max_actual, "hils": c.f_max_hils,
             "paper_actual": paper["f_dt_actual"], "paper_hils": paper["f_dt_hils"]}]
    return Table("table2", exp.title, columns, rows, paper, c.table())


def _relative(a: Any, b: Any) -> float | None:
    return (a - b) / abs(b) if isinstance(a, float) and isinstance(b, float) and b != 0.0 else None


def vibration(run: Any, window: float = 10.0) -> float | None:
    """The standard deviation of ``v`` over the last ``window`` seconds [m/s]; None for a shorter run."""
    import numpy as np
    if run is None or run.t[-1] - run.t[0] <= window:
        return None
    v = run.columns["v"][run.t >= run.t[-1] - window]
    return float(np.std(v))


def _mm(value: Any) -> float | None:
    return value * 1e3 if isinstance(value, float) else None


def _loads(exp: Experiment, runs: Mapping[str, Any], ended: Mapping[str, str],
           rows_in: Mapping[str, Mapping[str, Any]]) -> Table:
    from .compare import compare
    from .metrics import transient_metrics
    columns = LOADS_COLUMNS
    rows = []
    for load in LOADS:
        hils, actual = runs[f"hils-{load}"], runs[f"actual-{load}"]
        th = transient_metrics(hils) if hils is not None else {}
        ta = transient_metrics(actual) if actual is not None else {}
        error = compare(hils, actual).relative_error if hils is not None and actual is not None else None
        sink = {k: _mm(m.get("final_sinkage")) for k, m in (("h", th), ("a", ta))}
        rows.append({"load": load, "hils_ended": ended[f"hils-{load}"],
                     "hils_reason": (rows_in.get(f"hils-{load}") or {}).get("reason"),
                     "v_ss_hils": th.get("steady_velocity"),
                     "v_ss_actual": ta.get("steady_velocity"),
                     "v_ss_difference": _relative(th.get("steady_velocity"), ta.get("steady_velocity")),
                     "relative_error": error, "overshoot_hils": th.get("overshoot"), "sd_hils": vibration(hils),
                     "sd_actual": vibration(actual), "sinkage_hils": sink["h"],
                     "sinkage_actual": sink["a"], "diverged_hils": th.get("diverged")})
    return Table("loads", exp.title, columns, rows, PAPER[exp.name])


def _bar(exp: Experiment, runs: Mapping[str, Any], ended: Mapping[str, str],
         rows_in: Mapping[str, Mapping[str, Any]]) -> Table:
    from .metrics import bar_metrics
    columns = BAR_COLUMNS
    rows = []
    for r in exp.runs:
        run = runs[r.key]
        m = bar_metrics(run) if run is not None and "x" in run.columns else {}
        rows.append({"condition": r.group, "role": "HILS" if r.role == "hils" else "actual", "ended": ended[r.key],
                     **{k: m.get(k) for k, _, _ in columns[2:]}})
    return Table("bar", exp.title, columns, rows, PAPER[exp.name])


def _grid(exp: Experiment, runs: Mapping[str, Any], ended: Mapping[str, str],
          rows_in: Mapping[str, Mapping[str, Any]]) -> Table:
    from .metrics import transient_metrics
    columns = GRID_COLUMNS
    metrics = {k: transient_metrics(run) if run is not None else {} for k, run in runs.items()}
    rows = []
    for r in exp.runs:
        m, ref = metrics[r.key], metrics[f"actual-{r.group}"]
        rows.append({"omega": r.params["omega"], "d": r.params.get("d"), "role": r.role, "ended": ended[r.key],
                     "steady_velocity": m.get("steady_velocity"), "overshoot": m.get("overshoot"),
                     "settling_time": m.get("settling_time"), "diverged": m.get("diverged"),
                     "v_ss_difference": _relative(m.get("steady_velocity"), ref.get("steady_velocity"))
                     if r.role == "hils" else None})
    return Table("grid", exp.title, columns, rows, PAPER[exp.name])

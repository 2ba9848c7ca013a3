"""The tables of the experiments, computed from their run directories.

Contract: :func:`experiment_table` computes an experiment's table from its run directories with the
tools that define each figure: Table 2 with :func:`~hilsplc.analysis.compare.compare`, the steady
velocity, overshoot, settling time and sinkage with
:func:`~hilsplc.analysis.metrics.transient_metrics`, the bar's dip and surge with
:func:`~hilsplc.analysis.metrics.bar_metrics`; Exp. 2's vibration is the standard deviation of ``v``
over the same last 10 s as the steady velocity (:func:`vibration`); the rover's with
:func:`rover_table`. A run that did not finish gives ``None`` cells, never a guess.
:func:`write_table` writes ``NAME.txt``, ``NAME.json`` and ``NAME.csv``.
"""
from __future__ import annotations

import csv
import json
import math
import textwrap
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hilsplc.analysis.experiments.catalog import PAPER, STATEMENT
from hilsplc.analysis.experiments.declarations import LOADS, Column, Experiment
from hilsplc.analysis.experiments.rover_figures import load_mismatch
from hilsplc.analysis.runs import finished_run


@dataclass
class Table:
    """An experiment's table: rows of values (None where a figure is not defined), its columns, the paper's."""

    name: str
    title: str
    columns: list[Column]
    rows: list[dict[str, Any]]
    paper: dict[str, Any]
    text: str = ""
    report: str = ""
    """The verdicts of the rows (:func:`hilsplc.analysis.experiments.verdicts.judge`), as text; empty when unjudged."""

    def as_text(self) -> str:
        lines = [self.title, ""]
        if self.text:
            lines.append(self.text)
        else:
            cells = [[row_cell(r, k, f) for k, _, f in self.columns] for r in self.rows]
            widths = [max([len(h)] + [len(c[i]) for c in cells]) + 2 for i, (_, h, _) in enumerate(self.columns)]
            lines.append("".join(f"{h:>{w}s}" for (_, h, _), w in zip(self.columns, widths)))
            lines += ["".join(f"{c:>{w}s}" for c, w in zip(row, widths)) for row in cells]
        if self.report:
            lines += ["", self.report]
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


def row_cell(row: Mapping[str, Any], key: str, fmt: str) -> str:
    """The cell of ``key`` in ``row``: the row's own format for it when it has one (``formats``, e.g. a relative
    error in % in a column of m/s), else the column's."""
    formats = row.get("formats")
    return cell(row.get(key), formats.get(key, fmt) if isinstance(formats, Mapping) else fmt)


def write_table(table: Table, out: Path) -> list[Path]:
    """``out/NAME.txt``, ``.json`` (title, columns, rows, the paper's) and ``.csv`` (the rows)."""
    paths = [out / f"{table.name}.{ext}" for ext in ("txt", "json", "csv")]
    paths[0].write_text(table.as_text() + "\n")
    verdicts = [r["verdict"] for r in table.rows if r.get("verdict") in ("PASS", "FAIL")]
    paths[1].write_text(json.dumps({"title": table.title, "columns": [c[0] for c in table.columns],
                                    "rows": table.rows, "paper": table.paper,
                                    "verdict": ("FAIL" if "FAIL" in verdicts else "PASS") if verdicts else None},
                                   indent=2) + "\n")
    with open(paths[2], "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[c[0] for c in table.columns], extrasaction="ignore")
        w.writeheader()
        w.writerows([{k: "" if v is None else v for k, v in r.items()} for r in table.rows])
    return paths


def experiment_table(exp: Experiment, out: Path, rows: Mapping[str, Mapping[str, Any]]) -> Table:
    """The experiment's table from its run directories under ``out`` (module docstring)."""
    runs = {r.key: finished_run(out / r.key, rows.get(r.key)) for r in exp.runs}
    ended = {r.key: _ended((rows.get(r.key) or {}).get("ended", "not run"), runs[r.key]) for r in exp.runs}
    if exp.table == "rover":
        from hilsplc.analysis.experiments.tables import rover_table
        return rover_table(exp, runs, ended, rows)
    return {"table2": _table2, "loads": _loads, "bar": _bar, "grid": _grid}[exp.table](exp, runs, ended, rows)


def _ended(ended: str, run: Any) -> str:
    """How a run ended, with the time for one that ended early (``fault at 5.0 s``)."""
    return f"{ended} at {run.t[-1]:.1f} s" if run is not None and ended not in ("duration", "stopped") else ended


def _table2(exp: Experiment, runs: Mapping[str, Any], ended: Mapping[str, str],
            rows_in: Mapping[str, Mapping[str, Any]]) -> Table:
    from hilsplc.analysis.compare import compare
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
             "paper_actual": None, "paper_hils": paper["relative_error"],
             "formats": {"hils": "{:.2%}", "paper_hils": "{:.2%}"}},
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
    from hilsplc.analysis.compare import compare
    from hilsplc.analysis.metrics import transient_metrics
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
    from hilsplc.analysis.metrics import bar_metrics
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
    from hilsplc.analysis.metrics import transient_metrics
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


ROVER_COLUMNS: list[Column] = [
    ("label", "run", "{}"), ("ended", "ended", "{}"), ("v_ss", "v_ss [m/s]", "{:.4e}"),
    ("v_ss_difference", "v_ss - all virtual", "{:+.3%}"), ("x_end", "x_rover end [m]", "{:.3f}"),
    ("W_mismatch_mean", "W_err mean [N]", "{:.2f}"), ("W_mismatch_max", "W_err max [N]", "{:.2f}"),
    ("model_error_max", "max |F_hat - DP_model| [N]", "{:.3f}")]


def _steady(run: Any) -> float | None:
    return None if run is None else float(np.mean(run.signal("v")[run.t > run.t[-1] - 5.0]))


def rover_table(exp: Experiment, runs: Mapping[str, Any], ended: Mapping[str, str],
                rows_in: Mapping[str, Mapping[str, Any]]) -> Table:
    """The rover experiment's table (module docstring)."""
    reference = _steady(runs.get("virtual-flat"))
    rows = []
    for r in exp.runs:
        run = runs[r.key]
        v_ss = _steady(run)
        mismatch = load_mismatch(run) if run is not None else None
        model = None
        if run is not None and "DP_model" in run.columns:
            late = run.t > 10.0  # after the start's transient; a run of 10 s or less has no such figure
            if np.any(late):
                model = float(np.max(np.abs(run.signal("F_hat") - run.signal("DP_model"))[late]))
        rows.append({"label": r.label, "ended": ended[r.key], "v_ss": v_ss,
                     "v_ss_difference": (v_ss - reference) / abs(reference)
                     if r.group == "flat" and r.role == "hils" and v_ss is not None and reference else None,
                     "x_end": float(run.signal("x_rover")[-1]) if run is not None else None,
                     "W_mismatch_mean": mismatch[0] if mismatch else None,
                     "W_mismatch_max": mismatch[1] if mismatch else None, "model_error_max": model})
    return Table("rover", exp.title, ROVER_COLUMNS, rows, {"statement": STATEMENT})

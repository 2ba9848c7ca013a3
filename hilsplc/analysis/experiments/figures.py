"""The figures of the experiments, of the kinds the paper shows, drawn headless (Agg) as PNG, PDF or SVG.

Contract: one function per kind of figure, each taking the runs to draw (``Series``: a label,
a role ``hils`` or ``actual``, a group, the run's record and how it ended) and a title, and returning
the :class:`~matplotlib.figure.Figure`; :func:`draw_experiment` saves an experiment's figures as
``<kind>.<format>`` (``png`` unless ``fmt`` says ``pdf`` or ``svg``, at ``dpi``) in its report
directory. They are drawn with the figure kit (:mod:`hilsplc.analysis.figure_kit`: sized for a
paper's column or page, no text smaller than 8 pt or outside the canvas, axes labelled with units,
HILS solid, actual black dashed, a run that faulted marked with an x where it ended and its
legend label saying when), overlaid within each group; every run drawn is in a legend.

Kinds: ``velocity`` (v over t, a panel per group), ``force`` (F_hat over t, a panel per
group; with several groups each panel is titled by what its runs' labels share, e.g. ``3.9 N``),
``slip_sinkage`` (slip and sinkage [mm] over t, a colour per group for the HILS runs: the slip
is the record's ``slip`` signal, or ``1 - v / (r omega)`` with the wheel radius r of the run's
station), ``bar`` (Exp. 3: v over the carriage position x, the bar and the reach of the wheel
shaded, a panel per condition) and ``grid`` (Exp. 4: a panel per wheel speed and d, HILS against
actual, one legend); the rover's ``rover_wheels``, ``rover_loads`` and ``rover_force`` are
:mod:`hilsplc.analysis.experiments.rover_figures`'.
"""
from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hilsplc.analysis.experiments import rover_figures
from hilsplc.analysis.figure_kit import (
    COLUMN,
    FONT,
    PAGE,
    Series,
    axis_label,
    draw,
    early,
    figure_legend,
    finish,
    handles_of,
    legend,
    new_figure,
    out_path,
    save,
    shown,
)
from hilsplc.analysis.figure_kit import title as suptitle

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from hilsplc.analysis.experiments.declarations import Experiment
    from hilsplc.analysis.runs import Run


def _groups(series: Sequence[Series]) -> list[str]:
    return list(dict.fromkeys(s.group for s in series))


def _panels(series: Sequence[Series], signal: str, what: str, heading: str) -> Figure:
    groups = _groups(series)
    cols = min(3, len(groups))
    rows = -(-len(groups) // cols)
    width = COLUMN if cols == 1 else PAGE / cols
    fig, axes = new_figure(rows, cols, width=width, height=2.4 if cols == 1 else 2.0)
    for i, g in enumerate(groups):
        ax = axes[i // cols][i % cols]
        members = [s for s in series if s.group == g]
        tail = _common_tail([s.label for s in members]) if len(groups) > 1 else ""
        for s in members:
            if signal in s.run.columns:
                draw(ax, replace(s, label=s.label[:len(s.label) - len(tail)]) if tail else s,
                     s.run.columns[signal], color="C0")
        if len(groups) > 1:
            ax.set_title(tail.strip() or g)
        ax.set_xlabel(axis_label(members, "t", "time"))
        ax.set_ylabel(axis_label(members, signal, what))
        ax.grid(True, alpha=0.3)
        legend(ax, width)
    for j in range(len(groups), rows * cols):
        axes[j // cols][j % cols].set_visible(False)
    suptitle(fig, heading)
    return finish(fig)


def _common_tail(labels: Sequence[str]) -> str:
    """The words every label of a panel ends with (``HILS 3.9 N``, ``actual 3.9 N``: `` 3.9 N``), said once in
    its title; empty unless each label keeps a word of its own."""
    if len(labels) < 2:
        return ""
    words = [lb.split(" ") for lb in labels]
    n = 0
    while all(len(w) > n + 1 for w in words) and len({w[-1 - n] for w in words}) == 1:
        n += 1
    return " " + " ".join(words[0][len(words[0]) - n:]) if n else ""


def velocity(series: Sequence[Series], title: str = "velocity") -> Figure:
    """The translational velocity v over time, HILS and actual overlaid, a panel per group."""
    return _panels(series, "v", "velocity", title)


def force(series: Sequence[Series], title: str = "traction force") -> Figure:
    """The measured traction force F_hat over time, HILS and actual overlaid, a panel per group."""
    return _panels(series, "F_hat", "traction force", title)


def _station(run: Run) -> dict[str, Any]:
    try:
        station = json.loads((run.path / "summary.json").read_text()).get("resolved_station") or {}
    except (OSError, ValueError):
        return {}
    return station if isinstance(station, dict) else {}


def wheel_radius(run: Run) -> float | None:
    """The wheel radius [m] of the run's ``sim.testbed`` (its resolved station), if it has one."""
    for spec in (_station(run).get("devices") or {}).values():
        if isinstance(spec, dict) and spec.get("type") == "sim.testbed" and isinstance(spec.get("r"), (int, float)):
            return float(spec["r"])
    return None


def slip(run: Run) -> np.ndarray | None:
    """The record's ``slip``, or ``1 - v / (r omega)`` (NaN where omega is 0); None without omega or r."""
    if "slip" in run.columns:
        return run.columns["slip"]
    r = wheel_radius(run)
    if r is None or "omega" not in run.columns or "v" not in run.columns:
        return None
    rw = r * run.columns["omega"]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(rw > 0, 1.0 - run.columns["v"] / rw, np.nan)


def slip_sinkage(series: Sequence[Series], title: str = "slip and sinkage") -> Figure:
    """Slip and sinkage [mm] over time: the HILS runs solid, a colour per group, the actual ones black dashed;
    one legend below both panels."""
    heading = title
    fig, axes = new_figure(1, 2, width=PAGE / 2, height=3.0)
    groups = _groups(series)
    for s in series:
        color = f"C{groups.index(s.group) % 10}"
        # the actual runs are all black dashed: with several groups one legend entry names them all
        label = "actual runs" if s.role == "actual" and len(groups) > 1 and not early(s) else None
        sl = slip(s.run)
        if sl is not None:
            draw(axes[0][0], s, sl, color=color, label=label)
        if "sinkage" in s.run.columns:
            draw(axes[0][1], s, shown(s.run, "sinkage")[0], color=color, label=label)
    axes[0][0].set_ylabel("slip 1 - v / (r omega) [-]")
    axes[0][1].set_ylabel(axis_label(series, "sinkage"))
    for ax in axes[0]:
        ax.set_xlabel(axis_label(series, "t", "time"))
        ax.grid(True, alpha=0.3)
    figure_legend(fig, *handles_of(fig))
    suptitle(fig, heading)
    return finish(fig)


def bar(series: Sequence[Series], title: str = "passage over the bar") -> Figure:
    """Exp. 3: v over the carriage position x, a panel per condition, the bar and the wheel's reach shaded."""
    from hilsplc.analysis.metrics import station_bar
    groups = _groups(series)
    width = COLUMN if len(groups) == 1 else PAGE / len(groups)
    fig, axes = new_figure(1, len(groups), width=width, height=2.6)
    for i, g in enumerate(groups):
        ax = axes[0][i]
        members = [s for s in series if s.group == g and "x" in s.run.columns]
        for s in members:
            draw(ax, s, s.run.columns["v"], x=s.run.columns["x"], color="C0")
        where = next((b for b in (station_bar(s.run) for s in members) if b is not None), None)
        if where is not None:
            ax.axvspan(where.x - where.reach, where.x + where.width + where.reach, color="C1", alpha=0.12,
                       label="wheel touches the bar")
            ax.axvspan(where.x, where.x + where.width, color="C1", alpha=0.4, label="bar")
        ax.set_xlabel(axis_label(members, "x", "carriage position"))
        ax.set_ylabel(axis_label(members, "v", "velocity"))
        ax.set_title(g)
        ax.grid(True, alpha=0.3)
        legend(ax, width)
    suptitle(fig, title)
    return finish(fig)


def grid(series: Sequence[Series], title: str = "velocity by d and wheel speed") -> Figure:
    """Exp. 4: a panel per (wheel speed, d), the HILS run at that d against the actual run at that speed; the
    panels of a speed share their axes; one legend below them."""
    groups = _groups(series)
    hils = [[s for s in series if s.group == g and s.role == "hils"] for g in groups]
    cols = max(len(h) for h in hils)
    fig, axes = new_figure(len(groups), cols, width=max(2.0, PAGE / cols), height=1.8)
    for i, g in enumerate(groups):
        actual = [s for s in series if s.group == g and s.role == "actual"]
        for j, s in enumerate(hils[i]):
            ax = axes[i][j]
            draw(ax, s, s.run.columns["v"], color="C0", label="HILS at the panel's d")
            for a in actual:
                draw(ax, a, a.run.columns["v"])
            ax.set_title(f"{g.replace('w', 'omega = ')} deg/s, {s.label.replace('HILS ', '')}", fontsize=FONT)
            ax.set_xlabel(axis_label([s, *actual], "t", "time") if i == len(groups) - 1 else "")
            ax.set_ylabel(axis_label([s, *actual], "v", "velocity") if j == 0 else "")
            ax.grid(True, alpha=0.3)
            if j:
                ax.sharey(axes[i][0])
                ax.tick_params(labelleft=False)
        for j in range(len(hils[i]), cols):
            axes[i][j].set_visible(False)
    figure_legend(fig, *handles_of(fig))
    suptitle(fig, title)
    return finish(fig)


KINDS = {"velocity": velocity, "force": force, "slip_sinkage": slip_sinkage, "bar": bar, "grid": grid,
         "rover_wheels": rover_figures.wheels, "rover_loads": rover_figures.loads,
         "rover_force": rover_figures.hardware_force}

TITLES = {"velocity": "velocity", "force": "traction force", "slip_sinkage": "slip and sinkage",
          "rover_wheels": "each wheel's slip, sinkage and drawbar pull", "rover_loads": "normal loads against x",
          "rover_force": "the rig's wheel against the model",
          "bar": "velocity over the bar", "grid": "velocity by d and wheel speed"}


def series_of(exp: Experiment, out: Path, rows: Mapping[str, Mapping[str, Any]]) -> list[Series]:
    """The runs of ``exp`` under ``out`` that finished (by their ``rows``), to draw; each knows how it ended."""
    from hilsplc.analysis.runs import finished_run
    series = []
    for r in exp.runs:
        row = rows.get(r.key)
        run = finished_run(out / r.key, row)
        if run is not None:
            series.append(Series(r.label, r.role, r.group, run, str((row or {}).get("ended") or "")))
    return series


def draw_experiment(exp: Experiment, out: Path, rows: Mapping[str, Mapping[str, Any]],
                    kinds: Sequence[str] | None = None, *, dpi: int | None = None,
                    fmt: str | None = None) -> list[Path]:
    """The figures of ``exp`` (or those of ``kinds``) from its finished runs under ``out``, as
    ``out/<kind>.<fmt>`` (PNG by default) at ``dpi``.

    Returns their paths; none when no run finished."""
    series = series_of(exp, out, rows)
    if not series:
        return []
    return [save(KINDS[kind](series, f"{exp.title}: {TITLES[kind]}"), out_path(out, kind, fmt), dpi)
            for kind in (kinds if kinds is not None else exp.figures)]


FigureJob = tuple[str, str, str, dict[str, dict[str, Any]], int | None, str | None]


def draw_job(job: FigureJob) -> dict[str, Any]:
    """One figure in a worker process: ``(experiment, kind, report directory, run rows, dpi, format)``."""
    from hilsplc.analysis.experiments.catalog import lookup
    name, kind, out, rows, dpi, fmt = job
    paths = draw_experiment(lookup(name), Path(out), rows, [kind], dpi=dpi, fmt=fmt)
    return {"ended": "drawn" if paths else "no run", "paths": [str(p) for p in paths]}


def draw_experiments(experiments: Sequence[Experiment], dirs: Mapping[str, Path],
                     rows: Mapping[str, Mapping[str, Mapping[str, Any]]],
                     workers: int | None = None, *, dpi: int | None = None,
                     fmt: str | None = None) -> tuple[dict[str, list[Path]], list[str]]:
    """Every figure of every experiment (at ``dpi``, in the format ``fmt``), one per worker process (the
    largest first).

    Returns the paths per experiment, in the experiment's order of figures, and a message for each figure
    that could not be drawn (naming the experiment, the figure and why)."""
    from hilsplc.analysis.batch import run_all
    jobs: list[FigureJob] = [(e.name, kind, str(dirs[e.name]), {k: dict(v) for k, v in rows[e.name].items()},
                              dpi, fmt)
                             for e in sorted(experiments, key=lambda e: -len(e.runs)) for kind in e.figures]
    results = run_all(draw_job, jobs, workers=workers)
    paths: dict[str, list[Path]] = {e.name: [] for e in experiments}
    errors = []
    by_job = {(j[0], j[1]): r for j, r in zip(jobs, results)}
    for e in experiments:
        for kind in e.figures:
            r = by_job[(e.name, kind)]
            if r.get("ended") == "error":
                errors.append(f"{e.name}: figure {out_path(dirs[e.name], kind, fmt)} not drawn: {r.get('reason')}")
            paths[e.name] += [Path(p) for p in r.get("paths", ())]
    return paths, errors

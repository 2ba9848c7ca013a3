"""``hilsplc plot``: any signals of any run directories on the time axis, runs overlaid.

Contract: :func:`plot` reads each run directory (``scan.csv``, in the format of
:mod:`hilsplc.record.recorder`: any run, recorded, swept or replayed), draws one panel per signal
(stacked, sharing the time axis ``t``, a column's width), every run a line labelled by its directory
in one legend below the panels, each axis labelled with the signal's unit from the records' headers
(sinkage in mm, as the tables give it),
and writes the figure in the format of the output's suffix (PNG, PDF or SVG, at ``dpi``; Agg,
:mod:`hilsplc.analysis.figure_kit`). A path that is not a run directory (no
``scan.csv``, or one that cannot be read) and a signal that some run does not have raise
:class:`~hilsplc.errors.UsageError` naming the run (and the signals it has); nothing is
written then.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from hilsplc.analysis.runs import Run, load_task_run
from hilsplc.errors import CompareError, UsageError

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def read_runs(paths: Sequence[str | Path], task: str | None = None) -> list[Run]:
    """Each run directory's record (of a multi-task run, ``task``'s table: :func:`load_task_run`); UsageError
    for a path that is not a readable run."""
    runs = []
    for path in paths:
        p = Path(path)
        if not (p / "scan.csv").is_file():
            what = ("does not exist" if not p.exists() else
                    "has only scan.mcap: plot reads scan.csv (record.format csv or both; open scan.mcap in Foxglove "
                    "or PlotJuggler)" if (p / "scan.mcap").exists() else "is not a run directory (no scan.csv)")
            raise UsageError(f"{p} {what}", option="RUN_DIR")
        try:
            runs.append(load_task_run(p, task))
        except CompareError as exc:
            raise UsageError(str(exc), option="RUN_DIR") from None
    return runs


def check_signals(runs: Sequence[Run], signals: Sequence[str]) -> None:
    """UsageError naming the first run that lacks one of ``signals``, with the signals it has."""
    for run in runs:
        missing = [s for s in signals if s not in run.columns or s == "t"]
        if missing:
            have = ", ".join(c for c in run.columns if c != "t")
            raise UsageError(f"{run.path}: no signal {missing[0]!r} (its signals: {have})", option="--signal")


def labels(runs: Sequence[Run]) -> list[str]:
    """A legend label per run: its directory's name, or its whole path where two names are the same."""
    names = [r.path.name or str(r.path) for r in runs]
    return [n if names.count(n) == 1 else str(r.path) for n, r in zip(names, runs)]


def plot(paths: Sequence[str | Path], signals: Sequence[str], out: Path, *, task: str | None = None,
         dpi: int | None = None) -> Path:
    """Draw ``signals`` of the runs at ``paths`` over time into ``out`` (PNG, PDF or SVG by its suffix, at
    ``dpi``: module docstring); of a multi-task run, those of ``task``'s table (None: the default task's)."""
    from hilsplc.analysis.figure_kit import save
    if not signals:
        raise UsageError("give at least one signal, e.g. --signal v,F_hat", option="--signal")
    runs = read_runs(paths, task)
    check_signals(runs, signals)
    return save(figure(runs, signals), out, dpi)


def figure(runs: Sequence[Run], signals: Sequence[str]) -> Figure:
    """The figure of :func:`plot` for runs already read and checked."""
    from hilsplc.analysis.figure_kit import axis_label, figure_legend, finish, handles_of, new_figure, shown
    fig, axes = new_figure(len(signals), 1, height=2.0)
    for i, name in enumerate(signals):
        ax = axes[i][0]
        for k, (run, label) in enumerate(zip(runs, labels(runs))):
            ax.plot(run.t, shown(run, name)[0], label=label, color=f"C{k % 10}", linewidth=1.1)
        ax.set_ylabel(axis_label(runs, name))
        ax.grid(True, alpha=0.3)
        if i:
            ax.sharex(axes[0][0])
        if i < len(signals) - 1:
            ax.tick_params(labelbottom=False)
    axes[-1][0].set_xlabel(axis_label(runs, "t", "time"))
    figure_legend(fig, *handles_of(fig))
    return finish(fig)

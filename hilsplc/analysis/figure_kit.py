"""The figure kit: headless (Agg) figures with labelled axes, one look for every figure of hilsplc.

Contract: figures are built on :class:`matplotlib.figure.Figure` with the Agg canvas (no pyplot, no
display, no global state), sized for a paper (:data:`COLUMN` wide a panel, a figure at most
:data:`PAGE` wide where it can) and saved at :data:`DPI` (``--dpi``) in the format of the path's
suffix, one of :data:`FORMATS` (``--format`` of the commands, :func:`out_path`); every text
is at least :data:`FONT` pt (tick labels and legends; axis labels and titles :data:`LABEL` pt) and
:func:`finish` sets those sizes and wraps titles and legend labels to the figure's width, so that
no text is clipped. Every axis is labelled with its unit, read from the header of the run's
``scan.csv`` (:func:`units`, :func:`axis_label`); HILS runs are drawn solid, actual
(self-propelled) runs black dashed (:data:`LINESTYLE`, :data:`ACTUAL`, :func:`draw`); a run that
ended early (a fault) is marked with an x at its last sample and its legend label says so
(``HILS 28.4 N (fault at 5.0 s)``, :func:`run_label`). Sinkage is drawn in mm (:data:`DISPLAY_UNITS`,
:func:`shown`), as the tables give it. matplotlib is imported only in the functions that draw:
:func:`matplotlib_missing` says how to install it when it is not there (``pip install 'hilsplc[plot]'``).
"""
from __future__ import annotations

import csv
import importlib.util
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from hilsplc.analysis.runs import Run


DPI = 200
"""Dots per inch of a raster figure (PNG) unless ``--dpi`` says otherwise."""

FORMATS = ("png", "pdf", "svg")
"""The formats a figure is written in (``--format``); PNG by default."""

COLUMN = 3.4
"""Width [in] of one panel: a paper's column."""

PAGE = 7.0
"""Width [in] of a paper's page of text: figures of several panels stay within it where they can."""

FONT = 8
"""Size [pt] of tick labels and legend texts: the smallest text of a figure."""

LABEL = 9
"""Size [pt] of axis labels and titles."""

INSTALL_HINT = "pip install 'hilsplc[plot]'"

LINESTYLE = {"hils": "-", "actual": "--"}

ACTUAL = "k"
"""The colour of an actual (self-propelled) run: black, dashed."""


def matplotlib_missing() -> str | None:
    """None when matplotlib can be imported; otherwise what to install."""
    if importlib.util.find_spec("matplotlib") is None:
        return f"figures need matplotlib, which is not installed: {INSTALL_HINT}"
    return None


def out_path(directory: Path, stem: str, fmt: str | None = None) -> Path:
    """``directory/stem.<fmt>`` (PNG without a format)."""
    return directory / f"{stem}.{fmt or 'png'}"


@dataclass(frozen=True)
class Series:
    label: str
    role: str
    group: str
    run: Run
    ended: str = ""
    """How the run ended (its row's ``ended``: ``duration``, ``fault``, ...); empty when not known."""


def early(s: Series) -> bool:
    """Whether the run ended before its duration (a fault, a refusal): it is marked where it ended."""
    return s.ended not in ("", "duration", "stopped")


def run_label(s: Series) -> str:
    """The run's legend label, with where it ended if it ended early (``HILS 28.4 N (fault at 5.0 s)``)."""
    return f"{s.label} ({s.ended} at {s.run.t[-1]:.1f} s)" if early(s) and len(s.run.t) else s.label


def units(run: Run) -> dict[str, str]:
    """Each signal's unit from the header of the run's table (``scan.csv``, or the task's ``scan.TASK.csv``:
    ``v[m/s]`` -> ``m/s``; ``-`` without)."""
    if run.units:
        return {name: unit or "-" for name, unit in run.units.items()}
    with open(run.path / run.table, newline="") as f:
        header = next(csv.reader(f))
    out = {}
    for h in header:
        name, _, rest = h.partition("[")
        out[name] = rest.rstrip("]") or "-"
    return out


def in_unit(run: Run, name: str, unit: str) -> np.ndarray:
    """The run's signal ``name`` in ``unit`` (converted from the unit of its record; as recorded without one)."""
    from hilsplc.contract.units import UnitError, linear
    have = units(run).get(name, "-")
    try:
        scale, offset = linear(have, unit)  # an offset unit (degC -> K) with its offset
    except UnitError:
        scale, offset = 1.0, 0.0
    values = np.asarray(run.columns[name]) * scale
    return values + offset if offset else values


DISPLAY_UNITS = {"sinkage": "mm"}
"""Signals drawn in another unit than their record's, as the tables give them (sinkage in mm)."""


def shown(run: Run, name: str) -> tuple[np.ndarray, str]:
    """The run's signal ``name`` as drawn, and its unit: in :data:`DISPLAY_UNITS` where it names one (and the
    record's unit converts to it), else as recorded."""
    from hilsplc.contract.units import UnitError, linear
    have = units(run).get(name, "-")
    want = DISPLAY_UNITS.get(name)
    if want is not None:
        try:
            linear(have, want)
            return in_unit(run, name, want), want
        except UnitError:
            pass
    return np.asarray(run.columns[name]), have


def axis_label(series: Sequence[Series] | Sequence[Run], name: str, what: str = "") -> str:
    """``what name [unit]`` with the unit of the runs' records (every unit found, if they differ; the unit it is
    drawn in for a signal of :data:`DISPLAY_UNITS`)."""
    runs = [s.run if isinstance(s, Series) else s for s in series]
    found = sorted({shown(r, name)[1] for r in runs if name in r.columns} or {"-"})
    head = f"{what} {name}".strip()
    return f"{head} [{', '.join(found)}]"


def new_figure(rows: int, cols: int, width: float = COLUMN, height: float = 2.4) -> tuple[Figure, Any]:
    """A figure with a rows x cols array of axes (each ``width`` x ``height`` inches) on the Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(width * cols, height * rows), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def text_width(text: str, size: float = FONT) -> float:
    """The width [in] of one line of ``text`` at ``size`` pt in the figures' font (measured, not drawn)."""
    from matplotlib.font_manager import FontProperties
    from matplotlib.textpath import text_to_path
    width, _, _ = text_to_path.get_text_width_height_descent(text, FontProperties(size=size), ismath=False)
    return float(width) / 72


def wrap(text: str, width_in: float, size: float = FONT) -> str:
    """``text`` in lines that fit ``width_in`` inches at ``size`` pt: broken at spaces (or, for a word longer
    than a line, such as a path, within it)."""
    out: list[str] = []
    for line in text.split("\n"):
        current = ""
        for word in line.split(" "):
            trial = f"{current} {word}" if current else word
            if current and text_width(trial, size) > width_in:
                out.append(current)
                trial = word
            while text_width(trial, size) > width_in and len(trial) > 1:  # a word longer than a line
                cut = max(1, int(len(trial) * width_in / text_width(trial, size)) - 1)
                out.append(trial[:cut])
                trial = trial[cut:]
            current = trial
        out.append(current)
    return "\n".join(out)


def legend(ax: Axes, width_in: float | None = None, ncols: int = 1, **kw: Any) -> None:
    """A legend of ``ax`` at :data:`FONT` pt, its labels wrapped to ``width_in`` inches (a column's
    width per legend column, less the handle, by default the axes' width)."""
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return
    width = (width_in if width_in is not None else _axes_width(ax)) * 0.8 / ncols - 0.45
    ax.legend(handles, [wrap(lb, width) for lb in labels], fontsize=FONT, ncols=ncols, **kw)


def figure_legend(fig: Figure, handles: Sequence[Any], labels: Sequence[str]) -> None:
    """One legend for the whole figure below its panels, in as many columns as its width holds."""
    if not handles:
        return
    width = fig.get_figwidth() * 0.95
    texts = [wrap(lb, width - 0.55) for lb in labels]
    longest = max(text_width(line) for lb in texts for line in lb.split("\n")) + 0.55
    most = max(1, min(len(labels), int(width // longest)))
    rows = -(-len(labels) // most)
    ncols = -(-len(labels) // rows)  # the rows as full as the columns allow, the columns balanced
    fig.legend(list(handles), texts, loc="outside lower center", ncols=ncols, fontsize=FONT)


def handles_of(fig: Figure) -> tuple[list[Any], list[str]]:
    """Every labelled artist of the figure's axes, one per label, in order of appearance."""
    seen: dict[str, Any] = {}
    for ax in fig.axes:
        for h, lb in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(lb, h)
    return list(seen.values()), list(seen)


def _axes_width(ax: Axes) -> float:
    """The width [in] of the panel of ``ax``: the figure's width over the columns of its grid."""
    fig = ax.get_figure(root=True)
    assert fig is not None
    spec = ax.get_subplotspec()
    if spec is None:
        return float(ax.get_position().width * fig.get_figwidth())
    cols = spec.get_gridspec().ncols
    return float(fig.get_figwidth() * (spec.colspan.stop - spec.colspan.start) / cols)


def _axes_height(ax: Axes) -> float:
    """The height [in] of the axes of ``ax`` (before the layout moves them)."""
    fig = ax.get_figure(root=True)
    assert fig is not None
    return float(ax.get_position().height * fig.get_figheight())


def title(fig: Figure, text: str) -> None:
    """The figure's title, wrapped to its width."""
    fig.suptitle(wrap(text, fig.get_figwidth() * 0.92, LABEL), fontsize=LABEL)


def finish(fig: Figure) -> Figure:
    """Every text at its size (module docstring): tick labels and legends :data:`FONT` pt, axis labels and
    titles :data:`LABEL` pt (an axes' title set smaller keeps its size, at least :data:`FONT`); axis labels and
    titles wrapped to their panel's width (height)."""
    for ax in fig.axes:
        ax.tick_params(labelsize=FONT)
        ax.xaxis.label.set_fontsize(LABEL)
        ax.yaxis.label.set_fontsize(LABEL)
        if ax.get_xlabel():
            ax.set_xlabel(wrap(ax.get_xlabel(), _axes_width(ax) * 0.8, LABEL))
        if ax.get_ylabel():
            ax.set_ylabel(wrap(ax.get_ylabel(), _axes_height(ax), LABEL))
        ax.xaxis.get_offset_text().set_fontsize(FONT)
        ax.yaxis.get_offset_text().set_fontsize(FONT)
        t = ax.title
        if t.get_text():  # LABEL pt, or one set smaller (not under FONT)
            size = max(FONT, min(LABEL, float(t.get_fontsize())))
            t.set_fontsize(size)
            t.set_text(wrap(t.get_text(), _axes_width(ax) * 0.9, size))
        leg = ax.get_legend()
        if leg is not None:
            for txt in leg.get_texts():
                txt.set_fontsize(max(FONT, txt.get_fontsize()))
    for leg in fig.legends:
        for txt in leg.get_texts():
            txt.set_fontsize(max(FONT, txt.get_fontsize()))
    return fig


def save(fig: Figure, path: Path, dpi: int | None = None) -> Path:
    """Write the figure to ``path`` in the format of its suffix (:data:`FORMATS`), at ``dpi`` (:data:`DPI`)."""
    finish(fig)
    fig.savefig(path, dpi=dpi or DPI)
    return path


def draw(ax: Axes, s: Series, y: np.ndarray, x: np.ndarray | None = None, color: str | None = None,
         label: str | None = None) -> None:
    """One run's line: HILS solid, actual black dashed; an x at the last sample of a run that ended early."""
    xs = s.run.t if x is None else x
    color = ACTUAL if s.role == "actual" else color
    line, = ax.plot(xs, y, label=run_label(s) if label is None else label, color=color,
                    linestyle=LINESTYLE[s.role], linewidth=1.2)
    if early(s) and len(y):
        ax.plot(xs[-1:], y[-1:], "x", color=line.get_color(), markersize=7, markeredgewidth=1.5)

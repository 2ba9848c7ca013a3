"""The figure kit: headless (Agg) figures with labelled axes, one look for every figure of hilsplc.

Contract: figures are built on :class:`matplotlib.figure.Figure` with the Agg canvas (no pyplot, no
display, no global state), at :data:`DPI`; every axis is labelled with its unit, read from the header
of the run's ``scan.csv`` (:func:`units`, :func:`axis_label`); HILS runs are drawn solid, actual
(self-propelled) runs dashed (:data:`LINESTYLE`, :func:`draw`). matplotlib is imported only in the
functions that draw: :func:`matplotlib_missing` says how to install it when it is not there
(``pip install 'hilsplc[plot]'``).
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


DPI = 100

INSTALL_HINT = "pip install 'hilsplc[plot]'"

LINESTYLE = {"hils": "-", "actual": "--"}


def matplotlib_missing() -> str | None:
    """None when matplotlib can be imported; otherwise what to install."""
    if importlib.util.find_spec("matplotlib") is None:
        return f"figures need matplotlib, which is not installed: {INSTALL_HINT}"
    return None


@dataclass(frozen=True)
class Series:
    label: str
    role: str
    group: str
    run: Run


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


def axis_label(series: Sequence[Series] | Sequence[Run], name: str, what: str = "") -> str:
    """``what name [unit]`` with the unit of the runs' records (every unit found, if they differ)."""
    runs = [s.run if isinstance(s, Series) else s for s in series]
    found = sorted({units(r).get(name, "-") for r in runs if name in r.columns} or {"-"})
    head = f"{what} {name}".strip()
    return f"{head} [{', '.join(found)}]"


def new_figure(rows: int, cols: int, width: float = 4.2, height: float = 2.8) -> tuple[Figure, Any]:
    """A figure with a rows x cols array of axes on the Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(width * cols, height * rows), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    return path


def draw(ax: Axes, s: Series, y: np.ndarray, x: np.ndarray | None = None, color: str | None = None) -> None:
    ax.plot(s.run.t if x is None else x, y, label=s.label, color=color, linestyle=LINESTYLE[s.role], linewidth=1.2)

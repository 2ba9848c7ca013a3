"""Plots of a sweep: each metric against the swept parameters, beside ``sweep.csv``.

:func:`plot_sweep` writes ``OUT/sweep-<metric>.png`` for each metric of :data:`METRICS`
(``relative_error`` only for a sweep ``against`` an actual run; a metric no row has is left
out) and returns their paths. The x axis is the first swept key: its values as numbers where
every one starts with a number (``0.990``, ``5 deg/s``), else in sweep order with the values
as labels. One swept key gives one line; with more, one line per combination of the values of
the other keys (the legend names them; it lists at most :data:`MAX_LEGEND` lines). A point
whose run diverged is marked with a red cross; a run without the figure (never steady, not run)
leaves a gap. Matplotlib draws headless (the Agg canvas, no pyplot, no display). Without
matplotlib installed nothing is drawn and the reason is returned as a string
(``pip install 'hilsplc[plot]'``): the sweep itself never depends on it.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hilsplc.analysis.sweep import Axis

METRICS = (("steady_velocity", "steady velocity, mean of the last 10 s [m/s]"),
           ("relative_error", "average relative error against the actual run"),
           ("overshoot", "overshoot (relative)"),
           ("settling_time", "2 % settling time [s]"),
           ("v_max", "max |v| [m/s]"))
MAX_LEGEND = 12
"""Most lines named in a legend."""


def _number(label: str) -> float | None:
    try:
        return float(label.split()[0])
    except (ValueError, IndexError):
        return None


def _value(row: dict[str, Any], metric: str) -> float:
    x = row.get(metric)
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else math.nan


def plot_sweep(out: Path, axes: Sequence[Axis], rows: Sequence[dict[str, Any]], *,
               against: bool = False) -> list[Path] | str:
    """Draw the figures (see the module docstring); the paths written, or why nothing was drawn."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        return "plots skipped: matplotlib is not installed (pip install 'hilsplc[plot]')"
    if not axes or not rows:
        return "plots skipped: no runs"
    first, rest = axes[0], axes[1:]
    numbers = [_number(v) for v in first.values]
    numeric = all(n is not None for n in numbers)
    xs = [n if numeric and n is not None else float(k) for k, n in enumerate(numbers)]
    position = {v: x for v, x in zip(first.values, xs)}
    lines: dict[tuple[str, ...], list[dict[str, Any]]] = {}
    for row in rows:
        lines.setdefault(tuple(str(row.get(a.key)) for a in rest), []).append(row)
    written: list[Path] = []
    for metric, label in METRICS:
        if (metric == "relative_error" and not against) or all(math.isnan(_value(r, metric)) for r in rows):
            continue
        fig = Figure(figsize=(7, 4.5))
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        for k, (others, group) in enumerate(lines.items()):
            px = [position.get(str(r.get(first.key)), math.nan) for r in group]
            py = [_value(r, metric) for r in group]
            name = ", ".join(f"{a.key.split('.')[-1]}={v}" for a, v in zip(rest, others))
            ax.plot(px, py, marker="o", markersize=3, label=name if name and k < MAX_LEGEND else None)
            bad = [(x, y) for x, y, r in zip(px, py, group) if r.get("diverged") is True]
            if bad:
                ax.plot([b[0] for b in bad], [b[1] for b in bad], "x", color="red", markersize=8,
                        label="diverged" if k == 0 or not name else None)
        if not numeric:
            ax.set_xticks(xs, list(first.values), rotation=30)
        ax.set_xlabel(first.key)
        ax.set_ylabel(label)
        ax.set_title(f"{metric} over {len(rows)} runs")
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize="small")
        fig.tight_layout()
        path = out / f"sweep-{metric}.png"
        fig.savefig(path, dpi=100)
        written.append(path)
    return written

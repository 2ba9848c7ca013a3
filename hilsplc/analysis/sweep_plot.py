"""Plots of a sweep: each metric against the swept parameters, beside ``sweep.csv``.

:func:`plot_sweep` writes ``OUT/sweep-<metric>.<format>`` (``png`` unless ``fmt`` says ``pdf`` or
``svg``, at ``dpi``) for each metric of :data:`METRICS` (``relative_error`` only for a sweep
``against`` an actual run; a metric no row has is left out) and returns their paths. The x axis is
the first swept key: its values as numbers where every one starts with a number (``0.990``,
``5 deg/s``), else in sweep order with the values as labels; it is labelled with the parameter's
name and unit (:func:`parameter_label`: from the block's or device's parameter declaration when
``labels`` gives them, e.g. ``damping coefficient d [-]``; else the key's last segment), and the
title says what is plotted against what (``Steady velocity v_ss against d``). Relative errors and
overshoots are drawn in %. One swept key gives one line; with more, one line per combination of
the values of the other keys (the legend below the axes names them; it lists at most
:data:`MAX_LEGEND` lines). A point whose run diverged is marked with a red cross; a run without
the figure (never steady, not run) leaves a gap. The figures are a column wide and lettered by the
figure kit (:mod:`hilsplc.analysis.figure_kit`). Matplotlib draws headless (the Agg canvas, no
pyplot, no display). Without matplotlib installed nothing is drawn and the reason is returned as a
string (``pip install 'hilsplc[plot]'``): the sweep itself never depends on it.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from hilsplc.analysis.sweep import Axis
    from hilsplc.station.spec import Station

METRICS = (("steady_velocity", "steady velocity v_ss", "m/s", 1.0),
           ("relative_error", "relative error against the actual run", "%", 100.0),
           ("overshoot", "overshoot", "%", 100.0),
           ("settling_time", "2 % settling time", "s", 1.0),
           ("max_abs_v", "largest velocity max |v|", "m/s", 1.0))
"""Each metric of a row: its name in the figures, its unit there and the factor from the row's value."""
MAX_LEGEND = 12
"""Most lines named in a legend."""


def parameter_label(key: str, station: Station | None = None) -> str:
    """The axis label of a swept ``key``: ``<what> <name> [<unit>]`` from the declaration of a number
    parameter in the block or device type of ``station`` (``blocks.dynamics.d`` -> ``damping coefficient d
    [-]``: the first phrase of its doc, its unit), else the key's last segment (``seed``, ``form``)."""
    kind, _, rest = key.partition(".")
    instance, _, name = rest.partition(".")
    specs = {"blocks": station.blocks, "devices": station.devices}.get(kind, ()) if station is not None else ()
    for spec in specs:
        if spec.name != instance:
            continue
        for p in spec.type.cls.PARAMS:
            if p.name == name and p.kind in ("float", "int"):
                what = p.doc.split("(")[0].split(";")[0].split(":")[0].split(",")[0].strip()
                unit = "-" if p.unit in ("", "1") else p.unit
                return f"{what} {name} [{unit}]".strip()
    return key.split(".")[-1]


def _symbol(key: str) -> str:
    return key.split(".")[-1]


def _number(label: str) -> float | None:
    try:
        return float(label.split()[0])
    except (ValueError, IndexError):
        return None


def _value(row: dict[str, Any], metric: str) -> float:
    x = row.get(metric)
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else math.nan


def plot_sweep(out: Path, axes: Sequence[Axis], rows: Sequence[dict[str, Any]], *,
               against: bool = False, station: Station | None = None, dpi: int | None = None,
               fmt: str | None = None) -> list[Path] | str:
    """Draw the figures (see the module docstring); the paths written, or why nothing was drawn. ``station``
    (the swept station, its first values) names the parameters' units."""
    try:
        import matplotlib.figure  # noqa: F401  (the kit imports it when drawing: here, to say it is missing)
    except ImportError:
        return "plots skipped: matplotlib is not installed (pip install 'hilsplc[plot]')"
    from hilsplc.analysis.figure_kit import out_path, save
    if not axes or not rows:
        return "plots skipped: no runs"
    return [save(fig, out_path(out, f"sweep-{metric}", fmt), dpi)
            for metric, fig in sweep_figures(axes, rows, against=against, station=station)]


def sweep_figures(axes: Sequence[Axis], rows: Sequence[dict[str, Any]], *, against: bool = False,
                  station: Station | None = None) -> list[tuple[str, Figure]]:
    """The figures of :func:`plot_sweep`, each with its metric, not saved."""
    from hilsplc.analysis.figure_kit import figure_legend, finish, new_figure
    from hilsplc.analysis.figure_kit import title as suptitle
    first, rest = axes[0], axes[1:]
    numbers = [_number(v) for v in first.values]
    numeric = all(n is not None for n in numbers)
    xs = [n if numeric and n is not None else float(k) for k, n in enumerate(numbers)]
    position = {v: x for v, x in zip(first.values, xs)}
    lines: dict[tuple[str, ...], list[dict[str, Any]]] = {}
    for row in rows:
        lines.setdefault(tuple(str(row.get(a.key)) for a in rest), []).append(row)
    drawn: list[tuple[str, Figure]] = []
    for metric, what, unit, factor in METRICS:
        if (metric == "relative_error" and not against) or all(math.isnan(_value(r, metric)) for r in rows):
            continue
        fig, grid = new_figure(1, 1, height=2.6)
        ax = grid[0][0]
        for k, (others, group) in enumerate(lines.items()):
            px = [position.get(str(r.get(first.key)), math.nan) for r in group]
            py = [_value(r, metric) * factor for r in group]
            name = ", ".join(f"{_symbol(a.key)} = {v}" for a, v in zip(rest, others))
            ax.plot(px, py, marker="o", markersize=3, label=name if name and k < MAX_LEGEND else None)
            bad = [(x, y) for x, y, r in zip(px, py, group) if r.get("diverged") is True]
            label = "diverged" if k == 0 or not name else None
            shown = [b for b in bad if not math.isnan(b[1])]
            if shown:
                ax.plot([b[0] for b in shown], [b[1] for b in shown], "x", color="red", markersize=8, label=label)
                label = None
            unvalued = [b[0] for b in bad if math.isnan(b[1])]
            if unvalued:  # a diverged run has no figure: marked at the bottom of the axes, at its x
                ax.plot(unvalued, [0.04] * len(unvalued), "x", color="red", markersize=8, clip_on=False,
                        transform=ax.get_xaxis_transform(), label=label)
        if not numeric:
            ax.set_xticks(xs, list(first.values), rotation=30)
        ax.set_xlabel(parameter_label(first.key, station))
        ax.set_ylabel(f"{what} [{unit}]")
        by = f", a line per {', '.join(_symbol(a.key) for a in rest)}" if rest else ""
        suptitle(fig, f"{what[0].upper()}{what[1:]} against {_symbol(first.key)}{by}")
        ax.grid(True, alpha=0.3)
        handles, labels = ax.get_legend_handles_labels()
        figure_legend(fig, handles, labels)
        drawn.append((metric, finish(fig)))
    return drawn

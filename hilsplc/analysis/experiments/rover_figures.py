"""Figures and numbers of a rover-level HILS run (``rover.body`` + ``rover.virtual_wheels``, docs/rover.md).

Contract: the figure kinds of ``hilsplc experiment rover`` (:mod:`.figures`' ``KINDS``), each
taking the runs to draw (:class:`~.figures.Series`) and a title and returning a
:class:`~matplotlib.figure.Figure` on the Agg canvas (matplotlib imported when drawing, no
pyplot): :func:`wheels` (each wheel's slip, sinkage and drawbar pull over time, a column per
run), :func:`loads` (each wheel's normal load against its position) and :func:`hardware_force`
(the rig's measured force against the model's prediction for its wheel), sized and lettered by the
figure kit (:mod:`hilsplc.analysis.figure_kit`); runs without the signals a kind needs are left
out of it. The ``plot_*`` functions draw the same from recorded runs (:class:`~.compare.Run`) into
a path (PNG, PDF or SVG by its suffix), for ``examples/rover.py``. The hardware wheel's
slip and sinkage are those the model predicts for it (``s_model``) and the rig's vertical scale
(``sinkage``). :func:`load_mismatch`, :func:`wheel_count` and :func:`hardware_wheel` read a run.
A run that lacks a signal a ``plot_*`` figure needs raises :class:`~hilsplc.errors.CompareError`
naming the run directory and the signal.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hilsplc.analysis.runs import Run
from hilsplc.errors import CompareError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from hilsplc.analysis.figure_kit import Series


__all__ = ["hardware_force", "hardware_wheel", "load_mismatch", "loads", "plot_hardware_force", "plot_loads",
           "plot_velocity", "plot_wheels", "wheel_count", "wheels"]


def wheel_count(run: Run) -> int:
    """The rover's number of wheels: how many ``W_i`` signals the run recorded (0 for another run)."""
    n = 0
    while f"W_{n + 1}" in run.columns:
        n += 1
    return n


def hardware_wheel(run: Run) -> int | None:
    """The hardware wheel's number: the one wheel without a ``DP_i`` signal (None if every wheel is virtual)."""
    missing = [i for i in range(1, wheel_count(run) + 1) if f"DP_{i}" not in run.columns]
    return missing[0] if len(missing) == 1 else None


def load_mismatch(run: Run) -> tuple[float, float] | None:
    """``(mean, largest |.|)`` [N] of ``W_err`` (the computed load on the hardware wheel less the rig's
    fixed one) over the run, as ``rover.body``'s ``load_mismatch()``; None without ``W_err``."""
    if "W_err" not in run.columns:
        return None
    err = run.signal("W_err")
    return float(np.mean(err)), float(np.max(np.abs(err)))


def _rovers(series: Sequence[Series], *needs: str) -> list[Series]:
    return [s for s in series if wheel_count(s.run) and all(n in s.run.columns for n in needs)]


def _width(cols: int) -> float:
    from hilsplc.analysis.figure_kit import COLUMN, PAGE
    return COLUMN if cols == 1 else PAGE / cols


def wheels(series: Sequence[Series], title: str = "each wheel") -> Figure:
    """Each wheel's slip, sinkage [mm] and drawbar pull over time, a column per rover run with a hardware wheel
    and its model (the rig's wheel solid, the virtual ones dashed, a colour per wheel); one legend below."""
    from hilsplc.analysis.figure_kit import figure_legend, finish, handles_of, new_figure
    from hilsplc.analysis.figure_kit import title as suptitle
    runs = _rovers(series, "DP_model")
    cols = max(1, len(runs))
    fig, axes = new_figure(3, cols, width=_width(cols), height=1.6)
    for col, s in enumerate(runs):
        run, hw = s.run, hardware_wheel(s.run)
        for i in range(1, wheel_count(run) + 1):
            rig = i == hw
            values = (run.signal("s_model" if rig else f"s_{i}"), run.signal("sinkage" if rig else f"h_{i}") * 1e3,
                      run.signal("F_hat" if rig else f"DP_{i}"))
            for row, y in enumerate(values):
                axes[row][col].plot(run.t, y, "-" if rig else "--", linewidth=1.0, color=f"C{(i - 1) % 10}",
                                    label=f"wheel {i}" + (" (rig)" if rig else ""))
        axes[0][col].set_title(s.label)
        for row, name in enumerate(("slip [-]", "sinkage [mm]", "drawbar pull [N]")):
            axes[row][col].set_ylabel(name if col == 0 else "")
            axes[row][col].grid(alpha=0.3)
            if row < 2:
                axes[row][col].tick_params(labelbottom=False)
        axes[2][col].set_xlabel("t [s]")
    figure_legend(fig, *handles_of(fig))
    suptitle(fig, title)
    return finish(fig)


def loads(series: Sequence[Series], title: str = "normal loads") -> Figure:
    """Each wheel's normal load ``W_i`` against its position ``x_i``, a panel per rover run; one legend below."""
    from hilsplc.analysis.figure_kit import figure_legend, finish, handles_of, new_figure
    from hilsplc.analysis.figure_kit import title as suptitle
    runs = _rovers(series)
    cols = max(1, len(runs))
    fig, axes = new_figure(1, cols, width=_width(cols), height=2.2)
    for col, s in enumerate(runs):
        ax = axes[0][col]
        for i in range(1, wheel_count(s.run) + 1):
            ax.plot(s.run.signal(f"x_{i}"), s.run.signal(f"W_{i}"), linewidth=1.0, color=f"C{(i - 1) % 10}",
                    label=f"wheel {i}")
        ax.set_title(s.label)
        ax.set_xlabel("wheel position x_i [m]")
        ax.set_ylabel("normal load W_i [N]" if col == 0 else "")
        ax.grid(alpha=0.3)
    figure_legend(fig, *handles_of(fig))
    suptitle(fig, title)
    return finish(fig)


def hardware_force(series: Sequence[Series], title: str = "the rig's wheel against the model") -> Figure:
    """The hardware wheel's measured force ``F_hat`` against the model's ``DP_model``, a panel per run; one
    legend below."""
    from hilsplc.analysis.figure_kit import figure_legend, finish, handles_of, new_figure
    from hilsplc.analysis.figure_kit import title as suptitle
    runs = _rovers(series, "DP_model", "F_hat")
    cols = max(1, len(runs))
    fig, axes = new_figure(1, cols, width=_width(cols), height=2.2)
    for col, s in enumerate(runs):
        ax = axes[0][col]
        ax.plot(s.run.t, s.run.signal("F_hat"), linewidth=1.0, color="C0", label="measured F_hat (rig)")
        ax.plot(s.run.t, s.run.signal("DP_model"), "--", linewidth=1.0, color="k",
                label="model at the wheel's W, v, omega")
        ax.set_title(s.label)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("force [N]" if col == 0 else "")
        ax.grid(alpha=0.3)
    figure_legend(fig, *handles_of(fig))
    suptitle(fig, title)
    return finish(fig)


def _series(run: Run, label: str = "") -> list[Series]:
    from hilsplc.analysis.figure_kit import Series
    if not wheel_count(run):
        raise CompareError(f"{run.path}: scan.csv has no W_1: not a run of rover.body")
    return [Series(label or run.station, "hils", "", run)]


def _save(fig: Any, path: Path) -> Path:
    from hilsplc.analysis.figure_kit import save
    path.parent.mkdir(parents=True, exist_ok=True)
    return save(fig, path)


def plot_velocity(runs: Mapping[str, Run], path: Path) -> Path:
    """The rover's velocity ``v`` over time, one line per labelled run, into ``path``."""
    from hilsplc.analysis.figure_kit import finish, legend, new_figure
    fig, axes = new_figure(1, 1)
    for label, run in runs.items():
        axes[0][0].plot(run.t, run.signal("v") * 1e3, linewidth=1.0, label=label)
    axes[0][0].set_xlabel("t [s]")
    axes[0][0].set_ylabel("v [mm/s]")
    axes[0][0].grid(alpha=0.3)
    legend(axes[0][0])
    return _save(finish(fig), path)


def plot_wheels(run: Run, path: Path) -> Path:
    """:func:`wheels` of one run into ``path``."""
    run.signal("DP_model")
    return _save(wheels(_series(run), run.station), path)


def plot_loads(run: Run, path: Path) -> Path:
    """:func:`loads` of one run into ``path``."""
    return _save(loads(_series(run), run.station), path)


def plot_hardware_force(run: Run, path: Path) -> Path:
    """:func:`hardware_force` of one run into ``path``."""
    run.signal("DP_model")
    return _save(hardware_force(_series(run), run.station), path)

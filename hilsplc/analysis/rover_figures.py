"""Figures and numbers of a rover-level HILS run (``rover.body`` + ``rover.virtual_wheels``, docs/rover.md).

Contract: each ``plot_*`` function reads recorded runs (:class:`~.compare.Run`, from
:func:`~.compare.load_run`) and writes one small PNG (matplotlib's Agg backend, imported
lazily; the ``plot`` extra) to the path given, returning it. A run that lacks a signal a figure
needs raises :class:`~hilsplc.errors.CompareError` naming the run directory and the signal.
The hardware wheel's slip and sinkage are those the model predicts for it (``s_model``) and
the rig's vertical scale (``sinkage``). :func:`load_mismatch` and :func:`wheel_count` are the
numbers the figures and ``examples/rover.py`` print.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CompareError
from .compare import Run

__all__ = ["hardware_wheel", "load_mismatch", "plot_hardware_force", "plot_loads", "plot_velocity", "plot_wheels",
           "wheel_count"]

_SIZE = (6.4, 3.6)
_DPI = 80


def _pyplot() -> Any:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def wheel_count(run: Run) -> int:
    """The rover's number of wheels: how many ``W_i`` signals the run recorded (CompareError if none)."""
    n = 0
    while f"W_{n + 1}" in run.columns:
        n += 1
    if n == 0:
        raise CompareError(f"{run.path}: scan.csv has no W_1: not a run of rover.body")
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


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    _pyplot().close(fig)
    return path


def plot_velocity(runs: Mapping[str, Run], path: Path) -> Path:
    """The rover's velocity ``v`` over time, one line per labelled run."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=_SIZE)
    for label, run in runs.items():
        ax.plot(run.t, run.signal("v") * 1e3, label=label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("v [mm/s]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_wheels(run: Run, path: Path) -> Path:
    """Each wheel's slip, sinkage and drawbar pull over time (the hardware wheel: ``s_model``, the rig's
    ``sinkage`` and ``F_hat``)."""
    plt = _pyplot()
    n, hw = wheel_count(run), hardware_wheel(run)
    fig, axes = plt.subplots(3, 1, figsize=(_SIZE[0], 2.0 * _SIZE[1]), sharex=True)
    for i in range(1, n + 1):
        rig = i == hw
        s = run.signal("s_model" if rig else f"s_{i}")
        h = run.signal("sinkage" if rig else f"h_{i}")
        dp = run.signal("F_hat" if rig else f"DP_{i}")
        label = f"wheel {i}" + (" (rig)" if rig else "")
        style = "-" if rig else "--"
        axes[0].plot(run.t, s, style, label=label)
        axes[1].plot(run.t, h * 1e3, style, label=label)
        axes[2].plot(run.t, dp, style, label=label)
    for ax, name in zip(axes, ("slip [-]", "sinkage [mm]", "drawbar pull [N]")):
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=3)
    axes[2].set_xlabel("t [s]")
    return _save(fig, path)


def plot_loads(run: Run, path: Path) -> Path:
    """Each wheel's normal load ``W_i`` against its position ``x_i``."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=_SIZE)
    for i in range(1, wheel_count(run) + 1):
        ax.plot(run.signal(f"x_{i}"), run.signal(f"W_{i}"), label=f"wheel {i}")
    ax.set_xlabel("wheel position x_i [m]")
    ax.set_ylabel("normal load W_i [N]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=3)
    return _save(fig, path)


def plot_hardware_force(run: Run, path: Path) -> Path:
    """The hardware wheel's measured force ``F_hat`` against the model's prediction for it (``DP_model``)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=_SIZE)
    ax.plot(run.t, run.signal("F_hat"), label="measured F_hat (rig)")
    ax.plot(run.t, run.signal("DP_model"), "--", label="model DP at the wheel's W, v, omega")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("force [N]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)

"""A recorded run, read back: its rows, its columns with units and its summary.

Contract: :func:`load_run` reads a run directory (``scan.csv``, ``summary.json``) into a :class:`Run`
or raises :class:`~hilsplc.errors.CompareError` naming the file and what is wrong;
:func:`finished_run` is the run of an experiment's row, or None for one that did not run or
cannot be read. Every analysis tool reads runs through this module.
"""
from __future__ import annotations

import csv
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hilsplc.errors import CompareError


@dataclass(frozen=True)
class Run:
    path: Path
    t: np.ndarray
    columns: dict[str, np.ndarray]
    period: float
    station: str

    def signal(self, name: str) -> np.ndarray:
        try:
            return self.columns[name]
        except KeyError:
            raise CompareError(f"{self.path}: scan.csv has no signal {name!r} "
                               f"(signals: {', '.join(self.columns)})") from None


def load_run(path: str | Path) -> Run:
    """Read ``scan.csv`` and ``summary.json`` of a run directory."""
    p = Path(path)
    csv_path = p / "scan.csv"
    try:
        with open(csv_path, newline="") as f:
            header = next(csv.reader(f))
        data = np.loadtxt(csv_path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, StopIteration) as exc:
        raise CompareError(f"{csv_path}: cannot read the scan record ({exc})") from None
    except ValueError as exc:
        raise CompareError(f"{csv_path}: malformed scan record ({exc})") from None
    if data.shape[0] < 2:
        raise CompareError(f"{csv_path}: fewer than two scans recorded")
    names = [h.split("[", 1)[0] for h in header]
    columns = {n: data[:, i] for i, n in enumerate(names)}
    period, station = float(np.median(np.diff(data[:, 0]))), p.name
    try:
        summary = json.loads((p / "summary.json").read_text())
        period, station = float(summary.get("period", period)), summary.get("station", station)
    except (OSError, ValueError):
        pass
    return Run(p, data[:, 0], columns, period, station)


def finished_run(directory: Path, row: Mapping[str, Any] | None) -> Any:
    """The run's record (a :class:`~hilsplc.analysis.compare.Run`), or None if it did not run or cannot be read."""
    from hilsplc.analysis.runs import load_run
    if row is None or row.get("ended") in ("not run", "error"):
        return None
    try:
        return load_run(directory)
    except CompareError:
        return None

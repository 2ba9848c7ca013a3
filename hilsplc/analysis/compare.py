"""Comparing a HILS run with a self-propelled ("actual") run: the rows of the paper's Table 2.

**Steady state** of a run's velocity signal (default ``v``) is found as follows:

1. the reference velocity ``v_ref`` is the mean over the last ``ref_fraction`` of the
   run (default the last 20 % of its rows);
2. steady state starts at the earliest time ``t_s`` after which the velocity stays
   within ``tol`` (default 10 %) of ``v_ref`` until the end of the run;
3. the steady window is ``[t_s, t_end]``; ``window=(a, b)`` overrides it for both runs.

The rows printed:

* **average velocity at steady state**: the mean of ``v`` over each run's steady window;
* **average relative error**: over the time both runs are steady (the overlap of the
  windows), the HILS velocity and the actual velocity interpolated to the HILS scan
  times, ``mean(|v_hils - v_act| / |v_act|)``;
* **maximum driving force at t = dt**: the largest ``F_hat`` over the rows with
  ``t <= dt`` (dt = the run's scan period): the force the wheel feels at the first
  scan of motion.
"""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import CompareError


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


@dataclass(frozen=True)
class Steady:
    start: float
    end: float
    reference: float
    mean: float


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


def steady_state(t: np.ndarray, v: np.ndarray, *, tol: float = 0.1, ref_fraction: float = 0.2) -> Steady:
    """Detect the steady window of ``v(t)`` (see the module docstring)."""
    n = len(v)
    k = max(1, int(round(n * ref_fraction)))
    ref = float(np.mean(v[n - k:]))
    band = tol * abs(ref) if ref != 0 else tol
    outside = np.nonzero(np.abs(v - ref) > band)[0]
    i0 = int(outside[-1]) + 1 if len(outside) else 0
    if i0 >= n:
        i0 = n - 1
    return Steady(float(t[i0]), float(t[-1]), ref, float(np.mean(v[i0:])))


def _window_mean(t: np.ndarray, v: np.ndarray, a: float, b: float) -> float:
    sel = (t >= a) & (t <= b)
    if not sel.any():
        raise CompareError(f"no scans in the window [{a}, {b}] s")
    return float(np.mean(v[sel]))


@dataclass(frozen=True)
class Comparison:
    hils: Run
    actual: Run
    signal: str
    steady_hils: Steady
    steady_actual: Steady
    v_hils: float
    v_actual: float
    relative_error: float
    overlap: tuple[float, float]
    f_max_hils: float
    f_max_actual: float

    def table(self) -> str:
        """The rows of the paper's Table 2, as text."""
        def ms(x: float) -> str:
            return f"{x:.3e} m/s"
        sh, sa = self.steady_hils, self.steady_actual
        lines = [
            f"{'':42s}{'Actual':>16s}{'HILS':>16s}",
            f"{'Average velocity at steady state':42s}{ms(self.v_actual):>16s}{ms(self.v_hils):>16s}",
            f"{'Average of relative error':42s}{'':>16s}{self.relative_error * 100:>14.2f} %",
            f"{'Maximum driving force at t = dt':42s}{self.f_max_actual:>14.2f} N{self.f_max_hils:>14.2f} N",
            "",
            f"steady state ({self.signal}): actual from t = {sa.start:.1f} s, HILS from t = {sh.start:.1f} s; "
            f"error over t = {self.overlap[0]:.1f}..{self.overlap[1]:.1f} s",
            f"runs: actual = {self.actual.path}, HILS = {self.hils.path}",
        ]
        return "\n".join(lines)

    def as_dict(self) -> dict[str, object]:
        return {
            "signal": self.signal,
            "actual": {"run": str(self.actual.path), "steady_start": self.steady_actual.start,
                       "average_velocity": self.v_actual, "max_force_at_dt": self.f_max_actual},
            "hils": {"run": str(self.hils.path), "steady_start": self.steady_hils.start,
                     "average_velocity": self.v_hils, "max_force_at_dt": self.f_max_hils},
            "average_relative_error": self.relative_error,
            "error_window": list(self.overlap),
        }


def compare(hils: Run, actual: Run, *, signal: str = "v", force: str = "F_hat", tol: float = 0.1,
            ref_fraction: float = 0.2, window: tuple[float, float] | None = None) -> Comparison:
    """Compute the Table 2 rows for a HILS run and an actual run."""
    vh, va = hils.signal(signal), actual.signal(signal)
    sh = steady_state(hils.t, vh, tol=tol, ref_fraction=ref_fraction)
    sa = steady_state(actual.t, va, tol=tol, ref_fraction=ref_fraction)
    if window is not None:
        a, b = window
        sh = Steady(a, b, sh.reference, _window_mean(hils.t, vh, a, b))
        sa = Steady(a, b, sa.reference, _window_mean(actual.t, va, a, b))
    lo, hi = max(sh.start, sa.start), min(sh.end, sa.end)
    if hi < lo:
        raise CompareError(f"the runs are never steady at the same time (HILS from {sh.start:.2f} s to "
                           f"{sh.end:.2f} s, actual from {sa.start:.2f} s to {sa.end:.2f} s); "
                           "lengthen the runs or give --window A:B")
    sel = (hils.t >= lo) & (hils.t <= hi)
    va_at = np.interp(hils.t[sel], actual.t, va)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.abs(vh[sel] - va_at) / np.abs(va_at)
    rel = rel[np.isfinite(rel)]
    if not len(rel):
        raise CompareError("the actual velocity is zero over the whole steady window: no relative error")

    def f_at_dt(run: Run) -> float:
        f = run.signal(force)
        sel = run.t <= run.period * (1 + 1e-9)
        return float(np.max(f[sel]))

    return Comparison(hils, actual, signal, sh, sa, sh.mean, sa.mean, float(np.mean(rel)), (lo, hi),
                      f_at_dt(hils), f_at_dt(actual))

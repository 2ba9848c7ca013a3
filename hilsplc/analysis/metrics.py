"""Metrics of a recorded run that mean what they say: steady state, transient, the bar passage.

Every figure is computed over a window fixed in advance and stated here, so that it does not
move with where a detector decides that steady state starts.

**Steady state** (:func:`steady_state`, also what ``hilsplc compare`` uses): the reference
``v_ref`` is the mean of the signal over the last ``ref_fraction`` of the rows (default 20 %);
the steady window starts at the earliest scan after which the signal stays within ``tol``
(relative to ``|v_ref|``, absolute when ``v_ref == 0``; default 10 %) of ``v_ref`` until the
end. It is **reached** only when that window holds at least ``min_samples`` scans (default
10); otherwise the run never reaches steady state and the window has no mean (``None``):
no figure is ever reported over a window of one or a few samples.

**Transient metrics** (:func:`transient_metrics`), with ``v_ss`` the steady velocity:

* ``steady_velocity`` ``v_ss``: the mean of the signal over the last ``window`` seconds of
  the run (default :data:`STEADY_WINDOW`, 10 s: the rows with ``t >= t_end - window``),
  independent of the steady-state detector; ``None`` when the run is not longer than the
  window or the window holds fewer than ``min_samples`` scans;
* ``overshoot``: ``max(0, (v_peak - v_ss) / |v_ss|)`` with ``v_peak`` the extreme of the
  signal in the direction of ``v_ss`` (its maximum when ``v_ss > 0``); ``None`` when
  ``v_ss`` is ``None`` or zero; ``peak_time``: the time of ``v_peak`` [s];
* ``settling_time``: the time [s, on the record's clock] of the first scan after which the
  signal stays within ``band`` (default :data:`SETTLING_BAND`, 2 %) of ``|v_ss|`` until the
  end of the run; ``None`` when ``v_ss`` is ``None`` or zero, or the signal is not within the
  band for the last ``min_samples`` scans (default 10);
* ``final_sinkage``: the mean of the ``sinkage`` signal over the same last ``window`` [m];
  ``None`` when the run has no ``sinkage`` signal;
* ``steady_reached``: :func:`steady_state` with its defaults reached steady state;
* ``diverged``: whether the loop diverged, by what divergence is (a non-finite velocity, the
  guard's fault, a velocity beyond a physical bound, a growing oscillation envelope:
  :func:`hilsplc.analysis.divergence.divergence`), never by the size of a first-scan transient;
  ``None`` when the run is too short to say; ``diverged_why``: the reason in words.

**The bar passage** (:func:`bar_metrics`, Exp. 3): with the bar's front edge at ``bar_x``
along the travel, the wheel of radius ``reach`` cannot touch it before its centre is at
``x = bar_x - reach``, and it has left it once ``x >= bar_x + width + reach``. The passage
is the time from the first scan at ``x >= bar_x - reach`` (``t_in``) to the first scan at
``x >= bar_x + width + reach`` (``t_out``, the end of the run if never). ``v_before`` is the
mean of the signal over the ``before`` seconds before ``t_in`` (default
:data:`BEFORE_BAR`, 2 s; ``None``, and no dip or surge, when that holds fewer than
``min_samples`` scans). ``dip = v_before - min v`` over the passage, at ``dip_time``;
``surge = max v - v_before`` over the passage after the dip, at ``surge_time`` (both in
m/s, positive for a drop and a rise); ``dip_relative`` and ``surge_relative`` divide them by
``|v_before|``. The bar's position, width and the wheel radius come from the run's resolved
station (an ``hils.obstacle`` block, or a ``sim.testbed`` with ``obstacle_x``) unless given.

:func:`metrics_table` prints rows of these as text (``hilsplc metrics``).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from hilsplc.analysis.divergence import divergence
from hilsplc.errors import CompareError

if TYPE_CHECKING:
    from hilsplc.analysis.runs import Run

STEADY_WINDOW = 10.0
"""Seconds at the end of a run over which the steady velocity and the final sinkage are averaged."""
SETTLING_BAND = 0.02
"""Relative band around the steady velocity that the settling time is measured to."""
BEFORE_BAR = 2.0
"""Seconds before the wheel can reach the bar over which the velocity before the bar is averaged."""
MIN_SAMPLES = 10
"""Fewest scans a window must hold for a figure to be computed over it."""

Metrics = dict[str, float | bool | str | None]


@dataclass(frozen=True)
class SteadyWindow:
    """The steady window ``[start, end]`` of a signal, its reference and its mean (see the module docstring).

    ``reached`` is False when the signal never stays ``min_samples`` scans within the band at the
    end: then ``start`` is the time of the last scan (the signal was outside the band just before)
    and ``mean`` is None."""

    start: float
    end: float
    reference: float
    mean: float | None
    samples: int
    reached: bool


def steady_state(t: np.ndarray, v: np.ndarray, *, tol: float = 0.1, ref_fraction: float = 0.2,
                 min_samples: int = MIN_SAMPLES) -> SteadyWindow | None:
    """The steady window of ``v(t)`` (module docstring); None for a record with no finite reference."""
    t, v = np.asarray(t, dtype=float), np.asarray(v, dtype=float)
    n = len(v)
    if n == 0:
        return None
    k = max(1, int(round(n * ref_fraction)))
    ref = float(np.mean(v[n - k:]))
    if not math.isfinite(ref):
        return None
    band = tol * abs(ref) if ref != 0 else tol
    with np.errstate(invalid="ignore"):
        outside = np.nonzero(~(np.abs(v - ref) <= band))[0]
    i0 = int(outside[-1]) + 1 if len(outside) else 0
    samples = n - i0
    if samples < max(1, min_samples):
        return SteadyWindow(float(t[min(i0, n - 1)]), float(t[-1]), ref, None, samples, False)
    return SteadyWindow(float(t[i0]), float(t[-1]), ref, float(np.mean(v[i0:])), samples, True)


def _tail(t: np.ndarray, window: float, min_samples: int) -> np.ndarray | None:
    """The rows of the last ``window`` seconds, or None when the run is not longer or they are too few."""
    if not len(t) or t[-1] - t[0] <= window:
        return None
    sel = t >= t[-1] - window
    return sel if int(np.count_nonzero(sel)) >= min_samples else None


def transient_metrics(run: Run, signal: str = "v", window: float = STEADY_WINDOW, *, band: float = SETTLING_BAND,
                      sinkage: str = "sinkage", min_samples: int = MIN_SAMPLES) -> Metrics:
    """Steady velocity, overshoot, peak time, settling time, final sinkage of one run (module docstring)."""
    t, v = run.t, run.signal(signal)
    out: Metrics = {"steady_velocity": None, "overshoot": None, "peak_time": None, "settling_time": None,
                    "final_sinkage": None, "steady_reached": False, "diverged": None, "diverged_why": None}
    ss = steady_state(t, v, min_samples=min_samples)
    out["steady_reached"] = bool(ss is not None and ss.reached)
    tail = _tail(t, window, min_samples)
    verdict = divergence(run, signal)
    out["diverged"], out["diverged_why"] = verdict.diverged, verdict.why
    if tail is None:
        return out
    if sinkage in run.columns:
        out["final_sinkage"] = float(np.mean(run.columns[sinkage][tail]))
    v_ss = float(np.mean(v[tail]))
    if not math.isfinite(v_ss):
        return out
    out["steady_velocity"] = v_ss
    if v_ss == 0.0:
        return out
    sign = 1.0 if v_ss > 0 else -1.0
    finite = np.where(np.isfinite(v), sign * v, -np.inf)
    i_peak = int(np.argmax(finite))
    out["peak_time"] = float(t[i_peak])
    out["overshoot"] = max(0.0, (float(finite[i_peak]) - abs(v_ss)) / abs(v_ss))
    with np.errstate(invalid="ignore"):
        outside = np.nonzero(~(np.abs(v - v_ss) <= band * abs(v_ss)))[0]
    i_settle = int(outside[-1]) + 1 if len(outside) else 0
    if len(v) - i_settle >= min_samples:
        out["settling_time"] = float(t[i_settle])
    return out


@dataclass(frozen=True)
class Bar:
    """Where a bar stands along the travel [m]: its front edge, its width, the wheel radius."""

    x: float
    width: float
    reach: float


def _si(value: Any) -> float | None:
    """A resolved station value (numbers are in SI units there) as a float; None for anything else."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value)


def station_bar(run: Run) -> Bar | None:
    """The bar of a run's resolved station (``summary.json``): an ``hils.obstacle`` block or a testbed's bar.

    CompareError naming ``summary.json`` when it, or the sections of its resolved station, are malformed."""
    from hilsplc.analysis.runs import read_summary

    where = run.path / "summary.json"
    summary = run.summary or read_summary(where)
    station = summary.get("resolved_station") or {}
    if not isinstance(station, dict):
        raise CompareError(f"{where}: resolved_station must be an object, not a {type(station).__name__}")
    for section, kind, keys in (("blocks", "hils.obstacle", ("x0", "width", "r")),
                                ("devices", "sim.testbed", ("obstacle_x", "obstacle_width", "r"))):
        specs = station.get(section) or {}
        if not isinstance(specs, dict):
            raise CompareError(f"{where}: resolved_station.{section} must be an object, not a {type(specs).__name__}")
        for spec in specs.values():
            if isinstance(spec, dict) and spec.get("type") == kind and spec.get(keys[0]) is not None:
                x, width, r = (_si(spec.get(k)) for k in keys)
                if x is not None:
                    return Bar(x, width or 0.0, r if r is not None else 0.1)
    return None


def bar_metrics(run: Run, signal: str = "v", bar_x: float | None = None, *, width: float | None = None,
                reach: float | None = None, before: float = BEFORE_BAR, position: str = "x",
                min_samples: int = MIN_SAMPLES) -> Metrics:
    """The dip and the surge of the velocity at the bar, with their times (module docstring).

    Raises CompareError naming the run when it has no position signal or no bar is known."""
    bar = station_bar(run)
    if bar_x is None:
        if bar is None:
            raise CompareError(f"{run.path}: the run's station has no bar (an hils.obstacle block or a sim.testbed "
                               "with obstacle_x): give bar_x")
        bar_x = bar.x
    width = width if width is not None else (bar.width if bar is not None else 0.0)
    reach = reach if reach is not None else (bar.reach if bar is not None else 0.1)
    t, v, x = run.t, run.signal(signal), run.signal(position)
    out: Metrics = {"bar_x": bar_x, "t_in": None, "t_out": None, "v_before": None, "dip": None, "dip_time": None,
                    "dip_relative": None, "surge": None, "surge_time": None, "surge_relative": None}
    reached = np.nonzero(x >= bar_x - reach)[0]
    if not len(reached):
        return out
    i_in = int(reached[0])
    left = np.nonzero(x >= bar_x + width + reach)[0]
    i_out = int(left[0]) if len(left) else len(t) - 1
    out["t_in"], out["t_out"] = float(t[i_in]), float(t[i_out])
    pre = (t >= t[i_in] - before) & (t < t[i_in])
    seg = v[i_in:i_out + 1]
    if int(np.count_nonzero(pre)) < min_samples or i_out <= i_in or not np.all(np.isfinite(v[pre])):
        return out
    v_before = float(np.mean(v[pre]))
    out["v_before"] = v_before
    if not np.all(np.isfinite(seg)):  # a diverged run: no dip or surge to speak of
        return out
    i_dip = i_in + int(np.argmin(seg))
    i_surge = i_dip + int(np.argmax(v[i_dip:i_out + 1]))
    dip, surge = v_before - float(v[i_dip]), float(v[i_surge]) - v_before
    out.update(dip=dip, dip_time=float(t[i_dip]), surge=surge, surge_time=float(t[i_surge]))
    if v_before != 0.0:
        out.update(dip_relative=dip / abs(v_before), surge_relative=surge / abs(v_before))
    return out


_COLUMNS = (  # key, heading, format of a float
    ("steady_velocity", "v_ss [m/s]", "{:.4e}"),
    ("overshoot", "overshoot", "{:.2%}"),
    ("peak_time", "t_peak [s]", "{:.1f}"),
    ("settling_time", "t_settle [s]", "{:.1f}"),
    ("final_sinkage", "sinkage [mm]", "{:.2f}"),
    ("steady_reached", "steady", "{}"),
    ("diverged", "diverged", "{}"),
    ("dip", "dip [m/s]", "{:.3e}"),
    ("dip_time", "t_dip [s]", "{:.1f}"),
    ("surge", "surge [m/s]", "{:.3e}"),
    ("surge_time", "t_surge [s]", "{:.1f}"),
)


def _cell(key: str, fmt: str, value: object) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if key == "final_sinkage" and isinstance(value, float):
        value *= 1e3
    return fmt.format(value)


def metrics_table(rows: Sequence[Mapping[str, object]]) -> str:
    """The rows (each with ``run`` and the keys of the metrics above) as a text table; ``-`` for None.

    Columns whose key no row has are left out (the bar's without a bar)."""
    cols = [c for c in _COLUMNS if any(c[0] in r for r in rows)]
    width = max([len("run")] + [len(str(r.get("run", ""))) for r in rows])
    lines = [f"{'run':<{width}s}" + "".join(f"{h:>14s}" for _, h, _ in cols)]
    for r in rows:
        cells = "".join(f"{_cell(k, f, r.get(k)):>14s}" for k, _, f in cols)
        lines.append(f"{str(r.get('run', '')):<{width}s}{cells}")
    return "\n".join(lines)

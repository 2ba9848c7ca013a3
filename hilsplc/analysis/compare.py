"""Comparing a HILS run with a self-propelled ("actual") run: the rows of the paper's Table 2.

**Steady state** of a run's velocity signal (default ``v``) is that of
:func:`hilsplc.analysis.metrics.steady_state`:

1. the reference velocity ``v_ref`` is the mean over the last ``ref_fraction`` of the
   run (default the last 20 % of its rows);
2. steady state starts at the earliest time ``t_s`` after which the velocity stays
   within ``tol`` (default 10 %) of ``v_ref`` until the end of the run;
3. the steady window is ``[t_s, t_end]``; it is *reached* only when it holds at least
   ``min_samples`` scans (default 10); ``window=(a, b)`` overrides it for both runs (and
   must hold ``min_samples`` scans of each).

The rows printed:

* **average velocity at steady state**: the mean of ``v`` over each run's steady window;
* **average relative error**: over the time both runs are steady (the overlap of the
  windows, at least ``min_samples`` HILS scans), the HILS velocity and the actual velocity
  interpolated to the HILS scan times, ``mean(|v_hils - v_act| / |v_act|)``. Where the
  actual velocity is zero at a scan of that window the relative error is undefined, and
  the **average absolute error** ``mean(|v_hils - v_act|)`` [m/s] is reported instead
  (it is always in the JSON);
* **maximum driving force at t = dt**: the largest ``F_hat`` over the rows with
  ``t <= dt`` (dt = the run's scan period): the force the wheel feels at the first
  scan of motion.

A run that never reaches steady state, or runs that are never steady together long enough,
are not errors: the comparison says so (``steady_reached`` false, a warning in
``warnings``), reports no steady velocity or error figure for them, and keeps the rows that
do not depend on it. Only a run directory that cannot be read, or a ``window`` with too
few scans, raises CompareError.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hilsplc.analysis.metrics import MIN_SAMPLES, SteadyWindow, steady_state
from hilsplc.analysis.runs import Run, load_run
from hilsplc.errors import CompareError

__all__ = ["Comparison", "Run", "SteadyWindow", "compare", "load_run", "steady_state"]






def _window_steady(run: Run, v: np.ndarray, window: tuple[float, float], reference: float,
                   min_samples: int) -> SteadyWindow:
    a, b = window
    sel = (run.t >= a) & (run.t <= b)
    n = int(np.count_nonzero(sel))
    if n < max(1, min_samples):
        raise CompareError(f"{run.path}: the window [{a:g}, {b:g}] s holds {n} scans of scan.csv "
                           f"(need at least {min_samples}); widen --window")
    return SteadyWindow(a, b, reference, float(np.mean(v[sel])), n, True)


def _never_steady(name: str, run: Run, ss: SteadyWindow | None, tol: float, min_samples: int) -> str:
    if ss is None:
        return f"the {name} run {run.path} never reaches steady state (its velocity is not finite at the end)"
    return (f"the {name} run {run.path} never reaches steady state: its velocity is within {tol:.0%} of its "
            f"final mean ({ss.reference:.4e} m/s) only over its last {ss.samples} scan(s), from t = {ss.start:.1f} s "
            f"(steady state needs {min_samples})")


@dataclass(frozen=True)
class Comparison:
    """The Table 2 rows of two runs; ``None`` where a figure is not defined (see the module docstring)."""

    hils: Run
    actual: Run
    signal: str
    steady_hils: SteadyWindow | None
    steady_actual: SteadyWindow | None
    v_hils: float | None
    v_actual: float | None
    relative_error: float | None
    absolute_error: float | None
    overlap: tuple[float, float] | None
    f_max_hils: float
    f_max_actual: float
    warnings: tuple[str, ...] = ()

    @property
    def steady_reached(self) -> bool:
        """Both runs reach steady state, together, long enough for the error figures."""
        return self.v_hils is not None and self.v_actual is not None and self.overlap is not None

    def table(self) -> str:
        """The rows of the paper's Table 2, as text."""
        def ms(x: float | None) -> str:
            return "not steady" if x is None else f"{x:.3e} m/s"
        if self.relative_error is not None:
            error = f"{'Average of relative error':42s}{'':>16s}{self.relative_error * 100:>14.2f} %"
        elif self.absolute_error is not None:
            error = f"{'Average of absolute error':42s}{'':>16s}{self.absolute_error:>12.3e} m/s"
        else:
            error = f"{'Average of relative error':42s}{'':>16s}{'-':>16s}"
        sh, sa = self.steady_hils, self.steady_actual

        def since(s: SteadyWindow | None) -> str:
            return f"from t = {s.start:.1f} s" if s is not None and s.reached else "never"
        lines = [
            f"{'':42s}{'Actual':>16s}{'HILS':>16s}",
            f"{'Average velocity at steady state':42s}{ms(self.v_actual):>16s}{ms(self.v_hils):>16s}",
            error,
            f"{'Maximum driving force at t = dt':42s}{self.f_max_actual:>14.2f} N{self.f_max_hils:>14.2f} N",
            "",
            f"steady state ({self.signal}): actual {since(sa)}, HILS {since(sh)}; error over "
            + (f"t = {self.overlap[0]:.1f}..{self.overlap[1]:.1f} s" if self.overlap else "no common steady window"),
            f"runs: actual = {self.actual.path}, HILS = {self.hils.path}",
        ]
        if not self.steady_reached:
            lines.append("NOT STEADY: the figures that need steady state are not reported (see the warnings)")
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)

    def values(self) -> dict[str, object]:
        """The figures a limit can name (:mod:`hilsplc.analysis.limits`): ``v_hils``, ``v_actual``,
        ``relative_error``, ``absolute_error``, ``f_max_hils``, ``f_max_actual``, ``steady_reached``."""
        return {"v_hils": self.v_hils, "v_actual": self.v_actual, "relative_error": self.relative_error,
                "absolute_error": self.absolute_error, "f_max_hils": self.f_max_hils,
                "f_max_actual": self.f_max_actual, "steady_reached": self.steady_reached}

    def as_dict(self) -> dict[str, object]:
        def side(run: Run, ss: SteadyWindow | None, v: float | None, f: float) -> dict[str, object]:
            start = ss.start if ss is not None and ss.reached else None
            return {"run": str(run.path), "steady_reached": start is not None, "steady_start": start,
                    "average_velocity": v, "max_force_at_dt": f}
        return {
            "signal": self.signal,
            "steady_reached": self.steady_reached,
            "actual": side(self.actual, self.steady_actual, self.v_actual, self.f_max_actual),
            "hils": side(self.hils, self.steady_hils, self.v_hils, self.f_max_hils),
            "average_relative_error": self.relative_error,
            "average_absolute_error": self.absolute_error,
            "error_window": None if self.overlap is None else list(self.overlap),
            "warnings": list(self.warnings),
        }


def compare(hils: Run, actual: Run, *, signal: str = "v", force: str = "F_hat", tol: float = 0.1,
            ref_fraction: float = 0.2, window: tuple[float, float] | None = None,
            min_samples: int = MIN_SAMPLES) -> Comparison:
    """Compute the Table 2 rows for a HILS run and an actual run (see the module docstring)."""
    vh, va = hils.signal(signal), actual.signal(signal)
    sh = steady_state(hils.t, vh, tol=tol, ref_fraction=ref_fraction, min_samples=min_samples)
    sa = steady_state(actual.t, va, tol=tol, ref_fraction=ref_fraction, min_samples=min_samples)
    if window is not None:
        sh = _window_steady(hils, vh, window, sh.reference if sh else float("nan"), min_samples)
        sa = _window_steady(actual, va, window, sa.reference if sa else float("nan"), min_samples)
    sides = (("HILS", hils, sh), ("actual", actual, sa))
    warnings = [_never_steady(name, run, ss, tol, min_samples) for name, run, ss in sides
                if ss is None or not ss.reached]

    def f_at_dt(run: Run) -> float:
        f = run.signal(force)
        sel = run.t <= run.period * (1 + 1e-9)
        return float(np.max(f[sel]))

    rel = absolute = overlap = None
    if sh is not None and sa is not None and sh.reached and sa.reached:
        lo, hi = max(sh.start, sa.start), min(sh.end, sa.end)
        sel = (hils.t >= lo) & (hils.t <= hi)
        n = int(np.count_nonzero(sel))
        if n < max(1, min_samples):
            warnings.append(f"the runs are steady together over {n} HILS scan(s) (HILS from {sh.start:.2f} s to "
                            f"{sh.end:.2f} s, actual from {sa.start:.2f} s to {sa.end:.2f} s; need {min_samples}): "
                            "no error figure; lengthen the runs or give --window A:B")
        else:
            overlap = (lo, hi)
            va_at = np.interp(hils.t[sel], actual.t, va)
            diff = np.abs(vh[sel] - va_at)
            absolute = float(np.mean(diff))
            zero = int(np.count_nonzero(va_at == 0.0))
            if zero:
                warnings.append(f"the actual velocity is zero at {zero} of the {n} scans of the error window: the "
                                "relative error is undefined; the average absolute error is reported")
            else:
                rel = float(np.mean(diff / np.abs(va_at)))
    return Comparison(hils, actual, signal, sh, sa, sh.mean if sh else None, sa.mean if sa else None, rel, absolute,
                      overlap, f_at_dt(hils), f_at_dt(actual), tuple(warnings))

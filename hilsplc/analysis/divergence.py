"""Whether a recorded run diverged, defined by what divergence is, and why.

A loop that is unstable shows in its record in one of four ways, checked in this order
(:func:`divergence`; the first that holds is the reason given):

1. **not finite**: a velocity that is nan or inf;
2. **the guard's fault**: the run ended by a fault of an ``hils.divergence_guard`` block, or of a
   block that reports the loop diverged (the dynamics' "... diverged" fault), as ``summary.json``
   records it (``fault.component`` and ``reason``);
3. **beyond a physical bound**: ``max |v| > bound``. The bound is given, or the run's own: the
   wheel cannot drive the carriage faster than its rim in steady travel (``v <= r omega`` at
   slip >= 0), so a velocity above :data:`RIM_FACTOR` times the largest rim speed
   ``r max |omega|`` of the run (``r`` of the station's ``sim.testbed``, ``omega`` the record's
   signal) is no transient of a loop that converges; without ``omega`` or ``r`` the bound is the
   ``max_abs`` of the station's divergence guard, and without that there is none;
4. **a growing oscillation envelope**: the peak-to-peak of ``v`` over the last window
   (``L = min(window, span / 4)`` seconds, default window :data:`ENVELOPE_WINDOW`) exceeds
   :data:`GROWTH` times that over the window before it, and it is more than
   :data:`ENVELOPE_FLOOR` of the velocity scale (the rim speed, else ``max |v|``), so that
   noise on a run at rest is no envelope.

A run none of these holds for did **not** diverge, however large its first scans' transient
(an overshoot of several times a small steady velocity is a transient, not divergence). When
none holds and the record is too short for two windows of :data:`MIN_SAMPLES` scans and no bound
is known, the answer is ``None`` (too short to say).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from hilsplc.analysis.runs import Run

RIM_FACTOR = 3.0
"""A velocity above this many times the wheel's largest rim speed r |omega| is beyond a physical bound."""
GROWTH = 2.0
"""The last window's peak-to-peak over the window before's, above which the envelope grows."""
ENVELOPE_WINDOW = 10.0
"""Seconds of each of the two windows whose envelopes are compared (at most a quarter of the run each)."""
ENVELOPE_FLOOR = 0.01
"""Fraction of the velocity scale below which a growing peak-to-peak is noise, not an envelope."""
MIN_SAMPLES = 10
"""Fewest scans each window must hold for the envelope to be compared."""

GUARD_TYPES = ("hils.divergence_guard",)


@dataclass(frozen=True)
class Divergence:
    """The verdict (None: too short to say) and why, in words naming the figure that decided it."""

    diverged: bool | None
    why: str

    def as_dict(self) -> dict[str, Any]:
        return {"diverged": self.diverged, "why": self.why}


def _station(run: Run) -> Mapping[str, Any]:
    station = (run.summary or {}).get("resolved_station") or {}
    return station if isinstance(station, Mapping) else {}


def _specs(run: Run, section: str) -> dict[str, Mapping[str, Any]]:
    specs = _station(run).get(section) or {}
    return {k: s for k, s in specs.items() if isinstance(s, Mapping)} if isinstance(specs, Mapping) else {}


def guard_fault(run: Run) -> str | None:
    """The guard's fault that ended the run, in words; None when the run did not end so."""
    summary = run.summary or {}
    if summary.get("ended") != "fault":
        return None
    reason = str(summary.get("reason") or "")
    fault = summary.get("fault")
    component = str(fault.get("component") or "") if isinstance(fault, Mapping) else ""
    block = component.partition(".")[2] if component.startswith("blocks.") else ""
    spec = _specs(run, "blocks").get(block, {})
    if spec.get("type") in GUARD_TYPES or "diverged" in reason:
        return f"the run ended by {component or 'a'} fault: {reason}"
    return None


def rim_speed(run: Run, signal: str = "omega") -> float | None:
    """The wheel's largest rim speed ``r max |omega|`` [m/s] of the run; None without ``omega`` or ``r``."""
    if signal not in run.columns:
        return None
    radii = [s.get("r") for s in _specs(run, "devices").values() if s.get("type") == "sim.testbed"]
    r = next((float(x) for x in radii if isinstance(x, (int, float)) and not isinstance(x, bool)), None)
    omega = np.asarray(run.columns[signal], dtype=float)
    omega = omega[np.isfinite(omega)]
    if r is None or not len(omega):
        return None
    speed = r * float(np.max(np.abs(omega)))
    return speed if speed > 0 else None


def physical_bound(run: Run) -> tuple[float, str] | None:
    """The bound on |v| (module docstring, 3.) and where it comes from; None when the run gives none."""
    rim = rim_speed(run)
    if rim is not None:
        return RIM_FACTOR * rim, f"{RIM_FACTOR:g} x the rim speed r |omega| {rim:.4g} m/s"
    for name, spec in _specs(run, "blocks").items():
        if spec.get("type") in GUARD_TYPES and isinstance(spec.get("max_abs"), (int, float)):
            return float(spec["max_abs"]), f"blocks.{name}.max_abs"
    return None


def envelope_growth(t: np.ndarray, v: np.ndarray, window: float = ENVELOPE_WINDOW,
                    min_samples: int = MIN_SAMPLES) -> tuple[float, float] | None:
    """Peak-to-peak of ``v`` over the window before the last and over the last; None when too short."""
    if len(t) < 2:
        return None
    length = min(window, (float(t[-1]) - float(t[0])) / 4.0)
    last = t > t[-1] - length
    before = (t > t[-1] - 2 * length) & ~last
    if min(int(np.count_nonzero(last)), int(np.count_nonzero(before))) < min_samples:
        return None
    return float(np.ptp(v[before])), float(np.ptp(v[last]))


def divergence(run: Run, signal: str = "v", *, bound: float | None = None,
               window: float = ENVELOPE_WINDOW) -> Divergence:
    """Whether ``run`` diverged and why (module docstring)."""
    t, v = run.t, np.asarray(run.signal(signal), dtype=float)
    bad = np.nonzero(~np.isfinite(v))[0]
    if len(bad):
        return Divergence(True, f"{signal} is not finite at t = {float(t[bad[0]]):.1f} s")
    fault = guard_fault(run)
    if fault is not None:
        return Divergence(True, fault)
    peak = float(np.max(np.abs(v))) if len(v) else 0.0
    known = (bound, f"the bound {bound:g}") if bound is not None else physical_bound(run)
    if known is not None and peak > known[0]:
        i = int(np.argmax(np.abs(v)))
        return Divergence(True, f"max |{signal}| {peak:.4g} at t = {float(t[i]):.1f} s is beyond {known[1]} "
                                f"({known[0]:.4g})")
    growth = envelope_growth(t, v, window)
    if growth is not None:
        rim = rim_speed(run)
        scale = rim if rim is not None else peak
        before, last = growth
        if last > GROWTH * before and last > ENVELOPE_FLOOR * scale:
            ratio = last / before if before > 0 else math.inf
            return Divergence(True, f"the oscillation envelope of {signal} grows: peak-to-peak {last:.3g} over the "
                                    f"last window against {before:.3g} before it ({ratio:.3g} x)")
        return Divergence(False, f"finite, within {known[1] if known else 'no known bound'}, envelope "
                                 f"{last:.3g} against {before:.3g} before")
    if known is not None:
        return Divergence(False, f"finite and within {known[1]} (too short to compare envelopes)")
    return Divergence(None, "too short a run to compare envelopes, and no bound known")

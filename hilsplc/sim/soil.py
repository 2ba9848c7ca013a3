"""The soil as the scan loop and the analysis read it: steady drawbar pull, sinkage and torque over slip.

Contract: :func:`slip_curve` is the one way to get the soil model for a wheel geometry, a
soil and a vertical load: a :class:`SlipCurve` solved once by
:func:`~.terramechanics.steady_state` over :func:`default_slips` (about 16 ms, cached) and
read per scan by pure-Python linear interpolation (about half a microsecond). The model's
parameter types and :func:`~.terramechanics.slip_ratio` are re-exported here so that a user
of the soil (``sim.testbed``, ``hilsplc.analysis``) needs this module only. The equations are
in :mod:`.terramechanics` (see ``shared/notes/physics.md`` section 3).

:func:`soil_force` (and the fast closure :func:`make_soil_at` that ``sim.testbed`` calls every
sub-step) is the soil's force for *any* carriage velocity ``v`` and rim speed ``r*omega``, both
signs. It is odd under mirroring both (``F(-v, -r omega) = -F(v, r omega)``, the sinkage even)
and continuous everywhere but at rest (where the quasi-static model has no direction). In the
frame where the wheel turns forwards (``r omega >= 0``; the mirrored frame otherwise, and the
travel's frame for a locked wheel):

* ``v >= 0``: Wong-Reece on the curve, driving slip ``(r omega - v) / (r omega)`` when
  ``r omega >= v``, braking slip ``(r omega - v) / v`` otherwise (``-1``: locked);
* ``v < 0``: the wheel turns forwards while the carriage moves backwards (driving slip above 1,
  or in the travel's frame a wheel turning against its travel, beyond locked). The rim slides
  backwards over the whole contact at ``r omega - v``, so the shear is saturated as at full slip
  (spinning, ``s = 1``) and locked (``s = -1``), which have the same contact angles (both at
  ``|s| = 1``). What changes across the quadrant is the leading edge of the contact: the rotation's
  side while the wheel spins in place (``v = 0``), the travel's side for a locked wheel dragged
  backwards (``omega = 0``). Wong-Reece, a model of steady travel, has nothing in between; the model
  blends the two limits by the share of the travel in the sliding speed,
  ``w = -v / (r omega - v)`` in (0, 1): ``F = (1 - w) DP(1) - w DP(-1)`` (the sinkage alike).
  At ``v = -r omega`` (``w = 1/2``) that is the mean of +24.9 N and +68.7 N on the Exp. 1 wheel
  instead of the jump between them of the former mirroring on the sign of ``v + r omega``.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Callable, Sequence
from functools import lru_cache

import numpy as np

from hilsplc.sim.terramechanics import DEFAULT_NODES, SoilParams, WheelGeometry, slip_ratio, steady_state

__all__ = ["SlipCurve", "SoilAt", "SoilParams", "WheelGeometry", "default_slips", "make_soil_at", "slip_curve",
           "slip_ratio", "soil_force"]

SoilAt = Callable[[float, float], tuple[float, float, float]]
"""``(v, r_omega) -> (slip, DP, steady sinkage)``: see :func:`make_soil_at`."""


def default_slips() -> tuple[float, ...]:
    """Default slip grid: 125 points on [-1, 1], step 0.005 for |s| <= 0.1, 0.01 to 0.2, 0.025 beyond.

    Dense near 0 where DP(s) bends most (the shear saturates and kappa(|s|), theta_m(|s|)
    kink at s = 0, which is a node).
    """
    pos = ([0.005 * i for i in range(0, 21)] + [0.1 + 0.01 * i for i in range(1, 11)]
           + [0.2 + 0.025 * i for i in range(1, 33)])
    pos = [round(x, 10) for x in pos]
    return tuple([-x for x in reversed(pos[1:])] + pos)


def _axis(values: Sequence[float], name: str) -> tuple[float, ...]:
    axis = tuple(float(x) for x in values)
    if len(axis) < 2 or any(not b > a for a, b in zip(axis, axis[1:])):
        raise ValueError(f"{name} must hold at least 2 strictly increasing values, got {axis}")
    return axis


class SlipCurve:
    """Steady (DP, h, T) versus slip at one load ``W`` [N]; 1-D pure-Python interpolation.

    About half a microsecond per lookup. Slips outside the grid are clamped; NaN gives NaN.
    """

    def __init__(self, load: float, slips: Sequence[float], dp: Sequence[float],
                 h: Sequence[float], t: Sequence[float]) -> None:
        self._load = float(load)
        self._slips = _axis(slips, "slips")
        self._xs = list(self._slips)
        self._dp_list, self._h_list, self._t_list = (
            [float(x) for x in np.asarray(v, dtype=float).ravel()] for v in (dp, h, t))
        n = len(self._xs)
        if not len(self._dp_list) == len(self._h_list) == len(self._t_list) == n:
            raise ValueError(f"SlipCurve: dp, h, t must each have {n} values")
        self._inv_dx = [1.0 / (b - a) for a, b in zip(self._xs, self._xs[1:])]

    @classmethod
    def build(cls, geom: WheelGeometry, soil: SoilParams, W: float,
              slips: Sequence[float] | None = None, *, nodes: int = DEFAULT_NODES) -> SlipCurve:
        """Solve (h, DP, T) at load ``W`` > 0 [N] on ``slips`` (default :func:`default_slips`).

        Raises ValueError if W cannot be carried at some slip.
        """
        slips = _axis(default_slips() if slips is None else slips, "slips")
        if slips[0] < -1.0 or slips[-1] > 1.0:
            raise ValueError(f"slips must lie in [-1, 1], got {slips[0]}..{slips[-1]}")
        h, dp, t = steady_state(geom, soil, np.array(slips), float(W), nodes=nodes)
        return cls(W, slips, dp, h, t)

    @property
    def load(self) -> float:
        """The vertical load W [N] of this curve."""
        return self._load

    @property
    def slips(self) -> tuple[float, ...]:
        """Slip grid [-], strictly increasing."""
        return self._slips

    @property
    def dp(self) -> np.ndarray:
        """Drawbar pull [N] at the slip nodes (a fresh array)."""
        return np.array(self._dp_list)

    @property
    def h(self) -> np.ndarray:
        """Sinkage [m] at the slip nodes (a fresh array)."""
        return np.array(self._h_list)

    @property
    def t(self) -> np.ndarray:
        """Torque [N m] at the slip nodes (a fresh array)."""
        return np.array(self._t_list)

    def _linear(self, values: list[float], s: float) -> float:
        if s != s:
            return math.nan
        xs = self._xs
        i = bisect_right(xs, s) - 1
        if i < 0:
            return values[0]
        if i >= len(xs) - 1:
            return values[-1]
        v0 = values[i]
        return v0 + (values[i + 1] - v0) * (s - xs[i]) * self._inv_dx[i]

    def drawbar_pull(self, s: float) -> float:
        """Drawbar pull DP [N] at slip ``s`` (linear, clamped to the grid)."""
        return self._linear(self._dp_list, s)

    def sinkage(self, s: float) -> float:
        """Steady sinkage h [m] at slip ``s`` (linear, clamped to the grid)."""
        return self._linear(self._h_list, s)

    def torque(self, s: float) -> float:
        """Torque T [N m] at slip ``s`` (linear, clamped to the grid)."""
        return self._linear(self._t_list, s)

    def slope(self, s: float) -> float:
        """dDP/ds [N]: finite difference across the slip cell holding ``s`` (right cell at a node)."""
        if s != s:
            return math.nan
        xs = self._xs
        i = min(max(bisect_right(xs, s) - 1, 0), len(xs) - 2)
        return (self._dp_list[i + 1] - self._dp_list[i]) * self._inv_dx[i]

    def slip_at(self, dp: float) -> float:
        """Smallest grid-interpolated slip where DP reaches ``dp`` [N] (e.g. the
        self-propelled slip, where DP equals the resisting force).

        Scans the nodes for the first crossing and interpolates linearly in it; raises
        ValueError if ``dp`` is outside the curve's range. Not for the scan loop (O(n)).
        """
        d = self._dp_list
        if d[0] >= dp:
            if d[0] == dp:
                return self._xs[0]
            raise ValueError(f"DP = {dp} N is below the curve (min at s={self._xs[0]}: {d[0]:.4g} N)")
        for i in range(len(d) - 1):
            if d[i] < dp <= d[i + 1]:
                return self._xs[i] + (dp - d[i]) / (d[i + 1] - d[i]) * (self._xs[i + 1] - self._xs[i])
        raise ValueError(f"DP = {dp} N is never reached at load {self._load} N (max {max(d):.4g} N)")


@lru_cache(maxsize=16)
def slip_curve(geom: WheelGeometry, soil: SoilParams, W: float) -> SlipCurve:
    """The slip curve of ``geom`` on ``soil`` under the vertical load ``W`` [N] over
    :func:`default_slips`, built once per (geometry, soil, load) and shared (a curve is
    read-only). Raises ValueError as :meth:`SlipCurve.build` does."""
    return SlipCurve.build(geom, soil, W)


def make_soil_at(curve: SlipCurve) -> SoilAt:
    """The soil model of the module docstring as a fast closure over ``curve``:
    ``soil_at(v, r_omega) -> (s, DP, h_ss)`` for any signs of ``v`` and ``r_omega`` [m/s].

    ``s`` is :func:`slip_ratio`'s unified slip (a descriptor: it jumps from 1 to -1 at
    ``v = -r omega`` where the wheel turns against the travel; the force does not). One bisection
    over the slip grid, pure Python (the scan loop's hot path). Not for both at rest (the caller
    handles rest: there is no direction); ``(0, 0)`` gives slip 0 and the curve at s = 0.
    """
    xs = list(curve.slips)
    dps = [float(x) for x in curve.dp]
    hs = [float(x) for x in curve.h]
    inv = [1.0 / (b - a) for a, b in zip(xs, xs[1:])]
    last = len(xs) - 2
    lo, hi = xs[0], xs[-1]
    dp_spin, h_spin = curve.drawbar_pull(1.0), curve.sinkage(1.0)
    dp_lock, h_lock = curve.drawbar_pull(-1.0), curve.sinkage(-1.0)

    def soil_at(v: float, r_omega: float) -> tuple[float, float, float]:
        sign = 1.0
        if r_omega < 0.0 or (r_omega == 0.0 and v < 0.0):
            v, r_omega, sign = -v, -r_omega, -1.0
        if v < 0.0:  # turning forwards against a backward travel (module docstring)
            w = v / (v - r_omega)
            return (1.0 if r_omega > -v else -1.0), sign * ((1.0 - w) * dp_spin - w * dp_lock), \
                (1.0 - w) * h_spin + w * h_lock
        if r_omega >= v:
            s = (r_omega - v) / r_omega if r_omega > 0.0 else 0.0
        else:
            s = (r_omega - v) / v
        if s < lo:
            s = lo
        elif s > hi:
            s = hi
        i = bisect_right(xs, s) - 1
        if i > last:
            i = last
        f = (s - xs[i]) * inv[i]
        d0, h0 = dps[i], hs[i]
        return s, sign * (d0 + (dps[i + 1] - d0) * f), h0 + (hs[i + 1] - h0) * f

    return soil_at


def soil_force(curve: SlipCurve, v: float, r_omega: float) -> tuple[float, float, float]:
    """``(s, DP [N], h_ss [m])`` of the module docstring's model at carriage velocity ``v`` and rim
    speed ``r_omega`` [m/s] (any signs; not both zero). A one-off call; the scan loop keeps the
    closure of :func:`make_soil_at`."""
    return make_soil_at(curve)(v, r_omega)

"""The terrain under a rover: slope angle and elevation along the travel coordinate x.

Contract: a :class:`Terrain` is built once (at station build) from knots ``(x_k, slope_k)``
[m, rad]: the slope angle is piecewise linear between the knots and held beyond them (no
knots, or one: a constant slope). The elevation ``z(x) = Int tan(slope) dx`` (``z(x_0) = 0``)
is integrated at build on a uniform grid of at most :data:`GRID_POINTS` points over the knots'
span (trapezoids on the exact slope, at least 1 mm apart) and read per scan by index and
linear interpolation: :meth:`Terrain.slope` and :meth:`Terrain.elevation` are pure Python,
allocate nothing but their float, and use no bisection on a grid (one on the knots only).

``x`` is horizontal; a rover's pitch between two contact points is
``atan2(z(x_f) - z(x_r), x_f - x_r)`` (:meth:`Terrain.pitch`).
"""
from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence

GRID_POINTS = 20001
"""Largest number of elevation grid points (the span / 20000, at least 1 mm)."""


class Terrain:
    """Slope and elevation over x from slope knots; see the module docstring."""

    __slots__ = ("_xs", "_th", "_k", "_x0", "_dx", "_inv_dx", "_z", "_n")

    def __init__(self, knots: Sequence[tuple[float, float]]):
        pts = [(float(x), float(th)) for x, th in knots]
        if any(not b[0] > a[0] for a, b in zip(pts, pts[1:])):
            raise ValueError(f"terrain knots must have strictly increasing x, got {[p[0] for p in pts]}")
        if any(not abs(th) < math.radians(60.0) for _, th in pts):
            raise ValueError("terrain slopes must lie within +-60 deg")
        if not pts:
            pts = [(0.0, 0.0)]
        self._xs = [p[0] for p in pts]
        self._th = [p[1] for p in pts]
        self._k = [(b[1] - a[1]) / (b[0] - a[0]) for a, b in zip(pts, pts[1:])]
        span = self._xs[-1] - self._xs[0]
        n = 2 if span <= 0.0 else max(2, min(GRID_POINTS, int(span / 1e-3) + 1))
        self._x0 = self._xs[0]
        self._dx = span / (n - 1) if span > 0.0 else 1.0
        self._inv_dx = 1.0 / self._dx
        z = [0.0] * n
        prev = math.tan(self.slope(self._x0))
        for i in range(1, n):
            cur = math.tan(self.slope(self._x0 + i * self._dx))
            z[i] = z[i - 1] + 0.5 * (prev + cur) * self._dx
            prev = cur
        self._z = z
        self._n = n

    def slope(self, x: float) -> float:
        """Slope angle [rad] at ``x`` [m] (positive: uphill in +x)."""
        xs = self._xs
        i = bisect_right(xs, x) - 1
        if i < 0:
            return self._th[0]
        if i >= len(self._k):
            return self._th[-1]
        return self._th[i] + self._k[i] * (x - xs[i])

    def elevation(self, x: float) -> float:
        """Elevation z [m] at ``x`` [m] (0 at the first knot; straight lines beyond the knots' span)."""
        u = (x - self._x0) * self._inv_dx
        z = self._z
        if u <= 0.0:
            return math.tan(self._th[0]) * (x - self._x0)
        last = self._n - 1
        if u >= last:
            return z[last] + math.tan(self._th[-1]) * (x - self._x0 - last * self._dx)
        i = int(u)
        return z[i] + (z[i + 1] - z[i]) * (u - i)

    def pitch(self, x_front: float, x_rear: float) -> float:
        """The pitch [rad] of a rigid chassis resting on the terrain at ``x_front`` and ``x_rear``
        (the slope there when they coincide)."""
        if x_front == x_rear:
            return self.slope(x_front)
        return math.atan2(self.elevation(x_front) - self.elevation(x_rear), x_front - x_rear)

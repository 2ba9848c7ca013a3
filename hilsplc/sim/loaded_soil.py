"""The soil of a rover's virtual wheels: Wong-Reece slip curves over a grid of loads, by soil patch.

Contract: :class:`LoadedSoil` holds, for one wheel geometry and one soil, the public soil model
of :mod:`hilsplc.sim.soil` (the simulated testbed's: :func:`~hilsplc.sim.soil.slip_curve` and
:func:`~hilsplc.sim.soil.make_soil_at`) at each load of a grid ``W_0 < ... < W_m``, built once.
:meth:`LoadedSoil.at` gives ``(slip, DP, steady sinkage)`` at any load ``W``: the model at the two
grid loads around ``W``, interpolated linearly in ``W`` (extrapolated from the last cell above
``W_m``; below ``W_0`` both DP and the sinkage are scaled by ``W / W_0``, to 0 for a lifted
wheel). Two closure calls and one bisection on the grid: no table is built per call.

:func:`gradeability` is the steepest slope equally loaded wheels climb, straight from the model;
:func:`velocity_stiffness` the soil's ``-dDP/dv`` at a wheel's steady slip under a pull (``rover.body``'s
``c_v`` is its sum over the wheels).
:func:`soil_params` reads a station's soil mapping (the keys and defaults of ``sim.testbed``'s
soil parameters) into a :class:`~hilsplc.sim.soil.SoilParams`.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Mapping, Sequence
from typing import Any

from hilsplc.sim.soil import SoilAt, SoilParams, WheelGeometry, make_soil_at, slip_curve

SOIL_KEYS = ("c", "phi", "n", "k_c", "k_phi", "rho", "K", "a0", "a1", "kappa")
"""Keys of a soil mapping (units as ``sim.testbed``'s parameters: Pa, deg, 1, 1, 1, kg/m^3, m, 1, 1)."""

def soil_params(spec: Mapping[str, Any]) -> SoilParams:
    """A :class:`SoilParams` from a mapping of :data:`SOIL_KEYS` (missing keys: Toyoura sand).

    ValueError naming the key for an unknown key or a value that is not a number."""
    kwargs: dict[str, Any] = {}
    names = {"phi": "phi_deg"}
    for key, value in spec.items():
        if key not in SOIL_KEYS:
            raise ValueError(f"{key}: unknown soil key (expected one of {', '.join(SOIL_KEYS)})")
        if key == "kappa":
            if not isinstance(value, (list, tuple)) or len(value) != 3 or not all(_number(x) for x in value):
                raise ValueError(f"kappa: expected three numbers [k2, k1, k0], got {value!r}")
            kwargs["kappa"] = tuple(float(x) for x in value)
        elif not _number(value):
            raise ValueError(f"{key}: expected a number, got {value!r}")
        else:
            kwargs[names.get(key, key)] = float(value)
    return SoilParams(**kwargs)

def _number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)

class LoadedSoil:
    """One soil under one wheel geometry at every load of a grid; see the module docstring."""

    __slots__ = ("loads", "_w", "_inv", "_at", "_last", "_w0", "_inv_w0")

    def __init__(self, geom: WheelGeometry, soil: SoilParams, loads: Sequence[float]):
        w = [float(x) for x in loads]
        if len(w) < 2 or any(not b > a for a, b in zip(w, w[1:])) or not w[0] > 0.0:
            raise ValueError(f"the load grid must hold at least 2 increasing loads above 0 N, got {w}")
        self.loads = tuple(w)
        self._w = w
        self._inv = [1.0 / (b - a) for a, b in zip(w, w[1:])]
        self._at: list[SoilAt] = [make_soil_at(slip_curve(geom, soil, x)) for x in w]
        self._last = len(w) - 2
        self._w0 = w[0]
        self._inv_w0 = 1.0 / w[0]

    def at(self, v: float, r_omega: float, W: float) -> tuple[float, float, float]:
        """``(slip, DP [N], steady sinkage [m])`` at carriage velocity ``v``, rim speed ``r_omega`` [m/s]
        and load ``W`` [N] (not both speeds zero: the caller handles rest)."""
        if W <= 0.0:
            return self._at[0](v, r_omega)[0], 0.0, 0.0
        if W < self._w0:
            s, dp, h = self._at[0](v, r_omega)
            k = W * self._inv_w0
            return s, dp * k, h * k
        i = bisect_right(self._w, W) - 1
        if i > self._last:
            i = self._last
        f = (W - self._w[i]) * self._inv[i]
        s, d0, h0 = self._at[i](v, r_omega)
        if f == 0.0:
            return s, d0, h0
        _, d1, h1 = self._at[i + 1](v, r_omega)
        return s, d0 + (d1 - d0) * f, h0 + (h1 - h0) * f


def gradeability(geom: WheelGeometry, soil: SoilParams, mass: float, n: int, g: float = 9.80665) -> float:
    """The steepest slope [deg] ``n`` equally loaded wheels climb at steady state: where their
    largest steady drawbar pull at ``W = mass g cos(slope) / n`` equals ``mass g sin(slope)``
    (bisection to 1e-6 deg on the model of :func:`~hilsplc.sim.soil.slip_curve`; not for the scan)."""

    def excess(deg: float) -> float:
        th = math.radians(deg)
        curve = slip_curve(geom, soil, mass * g * math.cos(th) / n)
        return n * float(curve.dp.max()) - mass * g * math.sin(th)

    lo, hi = 0.0, 60.0
    if excess(lo) <= 0.0:
        return 0.0
    while hi - lo > 1e-6:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if excess(mid) > 0.0 else (lo, mid)
    return 0.5 * (lo + hi)


def velocity_stiffness(geom: WheelGeometry, soil: SoilParams, W: float, r_omega: float,
                       pull: float) -> tuple[float, float]:
    """``(slip, c)``: the driving slip at which one wheel under ``W`` [N] pulls ``pull`` [N] (bisection on the
    slip curve) and its velocity stiffness ``c = -dDP/dv = dDP/ds / (r omega)`` [N s/m] there (``v = r omega
    (1 - s)``). ValueError when the wheel cannot pull that much."""
    curve = slip_curve(geom, soil, W)
    lo, hi = 0.0, 1.0
    if not curve.drawbar_pull(lo) <= pull <= curve.drawbar_pull(hi):
        raise ValueError(f"a wheel under {W:g} N pulls {curve.drawbar_pull(lo):.3g}..{curve.drawbar_pull(hi):.3g} N "
                         f"between slips 0 and 1, not {pull:g} N")
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if curve.drawbar_pull(mid) < pull else (lo, mid)
    s = 0.5 * (lo + hi)
    return s, curve.slope(s) / r_omega

"""A rigid bar across the track (paper Exp. 3): the quasi-static resistance F_obs of a rigid wheel climbing its edge.

Contract: :class:`BarProfile` is the model shared by the ``hils.obstacle`` block (a virtual
bar) and ``sim.testbed`` (a physical bar on the simulated rig): ``force(x, h)`` per scan or
sub-step, pure Python, no allocation; state only the contact lock (``reset`` clears it).

Geometry (``docs/blocks-loads.md`` has a figure and the derivation). ``x`` is the wheel
centre's position along the travel, the bar's front edge is at ``x0`` (the centre is above
the edge at ``x = x0``), ``d = x0 - x``. The bar is ``height`` tall with ``buried`` of it in
the sand, so it stands ``e = height - buried`` above the surface; the wheel (radius ``r``)
runs sunk by ``h``. The step it must climb is::

    H = e + h,     cos(alpha_0) = (r - H) / r,     contact from d_c = sqrt(r^2 - (r - H)^2)

While the rim touches the edge (``0 <= d <= d_c``) the centre-to-edge line makes the angle
``alpha`` with the vertical: ``sin(alpha) = d / r``. Quasi-statically, with the edge carrying
the share ``W_e`` of the vertical load ``W`` and an edge friction coefficient ``mu``
(``phi = atan(mu)``: the driven wheel's grip on the edge), the edge needs the horizontal push::

    F_obs = W_e * max(0, tan(alpha - phi)) = W_e * max(0, (d - mu c) / (c + mu d)),  c = sqrt(r^2 - d^2)

Load transfer (``load_transfer: true``): the edge forces the centre up by
``lift = c - (r - H)`` (0 at first contact, H over the edge); the soil keeps carrying the rest
until the wheel is out of its rut, ``W_e = W min(1, lift / h)`` (``W_e = W`` when ``h = 0`` or
``load_transfer: false``). So F_obs rises from 0 as the wheel meets the edge, peaks, and is 0
from the moment the centre is above the edge. On top of the bar (``-width <= d < 0``) it is
0. Past the rear edge, with ``descent: true``, the mirror image (frictionless) pushes the
wheel forward, ``F_obs = -W_e tan(alpha)`` (negative); with ``descent: false`` (default)
F_obs is a resistance, always >= 0. F_obs is capped at ``F_max`` (a wall: ``H -> r``).

The sinkage ``h`` given to :meth:`BarProfile.force` is clamped to ``[0, r - e]`` and frozen at
the first call in contact until the wheel leaves the contact zone, since while the wheel
climbs a measured sinkage no longer says how deep the rut is.
"""
from __future__ import annotations

import math


class BarProfile:
    """The resistance of one rigid bar over the wheel-centre position.

    Shared by ``hils.obstacle`` and ``sim.testbed``."""

    __slots__ = ("x0", "e", "w", "r", "W", "mu", "transfer", "descent", "f_max", "_h_max", "_far",
                 "_locked", "_h", "_dc")

    def __init__(self, x0: float, exposed: float, width: float, r: float, W: float, mu: float = 0.0,
                 transfer: bool = True, descent: bool = False, f_max: float = 1000.0):
        if not 0.0 <= exposed < r:
            raise ValueError(f"the bar stands {exposed:g} m above the surface: it must be below the "
                             f"wheel radius {r:g} m to be climbed")
        self.x0, self.e, self.w, self.r, self.W = x0, exposed, width, r, W
        self.mu, self.transfer, self.descent, self.f_max = mu, transfer, descent, f_max
        self._h_max = r - exposed  # H = e + h <= r
        self._far = -width - r  # beyond any contact zone behind the bar
        self.reset()

    def reset(self) -> None:
        self._locked = False
        self._h = 0.0
        self._dc = 0.0

    def contact_start(self, h: float) -> float:
        """d_c: the distance before the edge at which the rim first touches it, for sinkage ``h``."""
        c = self._h_max - min(max(h, 0.0), self._h_max)  # r - H
        return math.sqrt(self.r * self.r - c * c)

    def force(self, x: float, h: float) -> float:
        """F_obs [N] for the wheel centre at ``x`` [m] and the current sinkage ``h`` [m]."""
        d = self.x0 - x
        r = self.r
        if d > r or d < self._far:
            self._locked = False
            return 0.0
        if self._locked:
            h = self._h
            dc = self._dc
            if d > dc or d < -self.w - dc:
                self._locked = False
                return 0.0
        else:
            if h < 0.0:
                h = 0.0
            elif h > self._h_max:
                h = self._h_max
            c = self._h_max - h
            dc = math.sqrt(r * r - c * c)
            if d > dc or d < -self.w - dc:
                return 0.0
            self._locked = True
            self._h = h
            self._dc = dc
        if d >= 0.0:
            u = d
            sign = 1.0
            mu = self.mu
        elif d >= -self.w:
            return 0.0
        elif self.descent:
            u = -self.w - d
            sign = -1.0
            mu = 0.0
        else:
            return 0.0
        c = r * r - u * u
        c = math.sqrt(c) if c > 0.0 else 0.0
        num = u - mu * c
        if num <= 0.0:
            return 0.0
        share = 1.0
        if self.transfer and h > 0.0:
            share = (c - self._h_max + h) / h
            if share >= 1.0:
                share = 1.0
            elif share <= 0.0:
                return 0.0
        den = c + mu * u
        f = self.f_max if den * self.f_max <= self.W * share * num else self.W * share * num / den
        return sign * f

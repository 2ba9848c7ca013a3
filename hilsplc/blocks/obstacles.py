"""A virtual rigid bar (paper Exp. 3): the quasi-static resistance F_obs of a rigid wheel climbing a rigid edge.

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

The sinkage ``h`` is read from the signal ``sinkage`` (``sinkage_from: signal``) or taken from
the parameter ``sinkage`` (``sinkage_from: param``), clamped to ``[0, r - e]``; it is frozen at
the first scan of contact until the wheel leaves the contact zone, since while the wheel
climbs a measured sinkage no longer says how deep the rut is.
"""
from __future__ import annotations

import math
from typing import ClassVar

from ..component import Block, Ports
from ..errors import StationError
from ..params import Param


class BarProfile:
    """The resistance of one rigid bar over the wheel-centre position (shared with ``sim.testbed``)."""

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


class Obstacle(Block):
    """Virtual rigid bar: obstacle resistance F_obs over carriage position from the wheel-edge contact geometry (W tan(alpha - phi))."""

    TYPE = "hils.obstacle"
    PARAMS: ClassVar[tuple[Param, ...]] = (
        Param("x0", unit="m", doc="carriage position x at which the wheel centre is above the bar's front edge"),
        Param("height", unit="m", default=0.03, minimum=0.0, exclusive_minimum=True,
              doc="height of the bar (the paper's: 30 mm)"),
        Param("buried", unit="m", default=0.0, minimum=0.0,
              doc="depth of the bar below the sand surface (half buried: 15 mm)"),
        Param("width", unit="m", default=0.03, minimum=0.0, doc="width of the bar along the travel"),
        Param("r", unit="m", minimum=0.0, exclusive_minimum=True, doc="wheel radius"),
        Param("W", unit="N", minimum=0.0, exclusive_minimum=True, doc="vertical load on the wheel"),
        Param("sinkage_from", "choice", default="signal", choices=("signal", "param"),
              doc="signal: read the sinkage signal (vertical scale); param: use the sinkage parameter"),
        Param("sinkage", unit="m", default=0.0, minimum=0.0, doc="wheel sinkage, with sinkage_from: param"),
        Param("mu", unit="1", default=0.0, minimum=0.0, maximum=10.0,
              doc="friction coefficient of the driven wheel on the edge (a calibration parameter)"),
        Param("load_transfer", "bool", default=True,
              doc="the edge takes the load as the wheel rises out of its rut (false: all of W at contact)"),
        Param("descent", "bool", default=False,
              doc="past the rear edge, push the wheel forward (negative F_obs); false: F_obs >= 0"),
        Param("F_max", unit="N", default=1000.0, minimum=0.0, exclusive_minimum=True,
              doc="cap of F_obs (a step as high as the wheel radius is a wall)"),
    )
    WRITES = {"F_obs": "N"}

    def __init__(self, name, params, ctx):  # type: ignore[no-untyped-def]
        super().__init__(name, params, ctx)
        p = params
        prefix = f"blocks.{name}"
        exposed = p["height"] - p["buried"]
        if exposed < 0.0:
            raise StationError(f"buried ({p['buried']:g} m) must not exceed height ({p['height']:g} m)",
                               key=f"{prefix}.buried")
        if not exposed < p["r"]:
            raise StationError(f"the bar stands {exposed:g} m above the surface, not below the wheel radius "
                               f"{p['r']:g} m: the wheel cannot climb it", key=f"{prefix}.height")
        if p["sinkage_from"] == "param" and not exposed + p["sinkage"] < p["r"]:
            raise StationError(f"step height {exposed:g} m + sinkage {p['sinkage']:g} m is not below the wheel "
                               f"radius {p['r']:g} m: the wheel cannot climb it", key=f"{prefix}.sinkage")
        self.bar = BarProfile(p["x0"], exposed, p["width"], p["r"], p["W"], p["mu"], p["load_transfer"],
                              p["descent"], p["F_max"])

    def ports(self) -> Ports:
        reads = {"x": "m"}
        if self.params["sinkage_from"] == "signal":
            reads["sinkage"] = "m"
        return Ports(reads=reads, writes={"F_obs": "N"})

    def on_bind(self) -> None:
        self._i = self.slot["F_obs"]
        self._ix = self.slot["x"]
        self._ih = self.slot.get("sinkage", -1)
        self._h = self.params["sinkage"]
        self._force = self.bar.force

    def reset(self) -> None:
        self.bar.reset()
        self.image[self._i] = 0.0

    def update(self, t: float) -> None:
        img = self.image
        self.image[self._i] = self._force(img[self._ix], img[self._ih] if self._ih >= 0 else self._h)


BLOCKS = [Obstacle]

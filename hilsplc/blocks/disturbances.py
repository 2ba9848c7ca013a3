"""External disturbance forces F_dist: impulse, step, sine, band-limited noise.

F_dist is added to F_t by the dynamics' ``forces``.

The disturbance is triggered at the first scan with ``t >= at`` (``trigger: time``) or
``x >= at`` (``trigger: position``, reads ``x``); ``t0`` is that scan's time and
``tau = t - t0``. It lasts ``duration`` seconds (none: to the end of the run) and is 0
outside. A positive value pushes the vehicle forward (+x). With ``dt`` the scan period:

``impulse`` (area A [N s], width w [s], default w = dt): a rectangular pulse of height A/w
on ``[t0, t0 + w)``, sampled as the mean of the pulse over each scan's hold interval::

    F_dist(tau) = (A / w) * |[tau, tau + dt) & [0, w)| / dt

so the area ``sum(F_dist) dt`` is A at any period; when ``w <= dt`` the whole impulse is
one scan of ``A / dt``. ``step``: ``F``. ``sine``: ``amplitude sin(2 pi frequency tau + phase)``.

``noise``: zero-mean Gaussian white noise ``e_k ~ N(0, 1)`` (one draw per active scan, from a
generator seeded by the run's seed and the instance name, so runs repeat) through a
low-pass of ``order`` 1 or 2 with -3 dB frequency ``cutoff`` f_c::

    order 1:  y_k = a y_{k-1} + g e_k,                   a = exp(-2 pi f_c dt),  g = std sqrt(1 - a^2)
    order 2:  y_k = 2 a y_{k-1} - a^2 y_{k-2} + g e_k,   a = exp(-2 pi f_p dt),  f_p = f_c / sqrt(sqrt(2) - 1),
              g = std sqrt((1 - a^2)^3 / (1 + a^2))       (two equal real poles)

``g`` makes the stationary standard deviation exactly ``std`` at any period, and the filter
starts in its stationary state (no settling transient). The bandwidth is that of the
continuous filter for ``f_c`` well below the Nyquist frequency ``1 / (2 dt)``; above it the
output is white at the scan rate.
"""
from __future__ import annotations

import math
import random
import zlib
from collections.abc import Mapping
from typing import Any, ClassVar

from hilsplc.blocks.loads import check_abscissa, chosen, to_unit
from hilsplc.contract.component import Block, Context, Ports
from hilsplc.contract.params import Param
from hilsplc.errors import StationError

SHAPES = ("impulse", "step", "sine", "noise")
_NEEDS = {"impulse": ("area",), "step": ("F",), "sine": ("amplitude", "frequency"), "noise": ("std", "cutoff")}
_OPTIONAL = {"impulse": ("width",), "sine": ("phase",), "noise": ("order",)}
_TWO_POLE = 1.0 / math.sqrt(math.sqrt(2.0) - 1.0)  # f_p / f_c of two equal real poles (-3 dB at f_c)


def rng_for(seed: int, name: str) -> random.Random:
    """The generator of an instance: from the run's seed and the instance name (zlib.crc32)."""
    return random.Random((seed << 32) ^ zlib.crc32(name.encode()))


class Disturbance(Block):
    """External disturbance F_dist: impulse (area, width), step, sine or band-limited noise.

    Triggered by time or position (see the module docstring)."""

    TYPE = "hils.disturbance"
    PARAMS: ClassVar[tuple[Param, ...]] = (
        Param("shape", "choice", choices=SHAPES, doc="impulse | step | sine | noise"),
        Param("trigger", "choice", default="time", choices=("time", "position"),
              doc="time: first scan with t >= at; position: first scan with x >= at (reads x)"),
        Param("at", "any", default=0.0, check=check_abscissa, doc="trigger time [s] or position [m]"),
        Param("duration", unit="s", default=None, nullable=True, minimum=0.0, exclusive_minimum=True,
              doc="how long the step, sine or noise lasts after the trigger (none: to the end)"),
        Param("area", unit="N*s", default=None, nullable=True,
              doc="impulse: area (signed)"),
        Param("width", unit="s", default=None, nullable=True, minimum=0.0, exclusive_minimum=True,
              doc="impulse: width of the rectangular pulse (none: one scan period)"),
        Param("F", unit="N", default=None, nullable=True, doc="step: the force"),
        Param("amplitude", unit="N", default=None, nullable=True, doc="sine: amplitude"),
        Param("frequency", unit="Hz", default=None, nullable=True, minimum=0.0, exclusive_minimum=True,
              doc="sine: frequency"),
        Param("phase", unit="deg", default=None, nullable=True, doc="sine: phase at the trigger (default 0)"),
        Param("std", unit="N", default=None, nullable=True, minimum=0.0, doc="noise: standard deviation of the output"),
        Param("cutoff", unit="Hz", default=None, nullable=True, minimum=0.0, exclusive_minimum=True,
              doc="noise: -3 dB frequency of the low-pass"),
        Param("order", "int", default=None, nullable=True, minimum=1, maximum=2,
              doc="noise: order of the low-pass, 1 or 2 (default 1)"),
    )

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Context):
        super().__init__(name, params, ctx)
        p = params
        prefix, shape = chosen(p, name, "shape", _NEEDS, _OPTIONAL)
        if shape == "impulse" and p["duration"] is not None:
            raise StationError("an impulse lasts its 'width', not a 'duration'", key=f"{prefix}.duration")
        unit = "s" if p["trigger"] == "time" else "m"
        self._at = to_unit(p["at"], unit, f"{prefix}.at", "at")
        self._shape = SHAPES.index(shape)
        dt = ctx.period
        self._dt = dt
        self._dur = math.inf if p["duration"] is None else p["duration"]
        if shape == "impulse":
            w = dt if p["width"] is None else p["width"]
            self._w = w
            self._height = float(p["area"]) / w / dt  # times the overlap [s] gives the scan's mean
            self._dur = w
        elif shape == "step":
            self._f = p["F"]
        elif shape == "sine":
            self._amp = p["amplitude"]
            self._omega = 2.0 * math.pi * p["frequency"]
            self._phase = math.radians(p["phase"] or 0.0)
        else:
            self._std = p["std"]
            order = p["order"] or 1
            fp = p["cutoff"] * (_TWO_POLE if order == 2 else 1.0)
            a = math.exp(-2.0 * math.pi * fp * dt)
            if order == 1:
                self._a1, self._a2 = a, 0.0
                self._g = self._std * math.sqrt(1.0 - a * a)
            else:
                self._a1, self._a2 = 2.0 * a, -a * a
                self._g = self._std * math.sqrt((1.0 - a * a) ** 3 / (1.0 + a * a))
            self._order = order
            self._pole = a

    def ports(self) -> Ports:
        reads = {"x": "m"} if self.params["trigger"] == "position" else {}
        return Ports(reads=reads, writes={"F_dist": "N"})

    def on_bind(self) -> None:
        self._i = self.slot["F_dist"]
        self._ix = self.slot.get("x", -1)

    def reset(self) -> None:
        self._fired = False
        self._t0 = 0.0
        self.image[self._i] = 0.0
        if self._shape == 3:
            rng = rng_for(self.ctx.seed, self.name)
            self._gauss = rng.gauss
            self._y1, self._y2 = self._stationary_state(rng)

    def _stationary_state(self, rng: random.Random) -> tuple[float, float]:
        """(y_{-1}, y_{-2}) drawn from the filter's stationary distribution."""
        s = self._std
        if self._order == 1:
            return s * rng.gauss(0.0, 1.0), 0.0
        a = self._pole
        rho = 2.0 * a / (1.0 + a * a)  # lag-one correlation of the two-pole process
        y2 = s * rng.gauss(0.0, 1.0)
        y1 = rho * y2 + s * math.sqrt(max(0.0, 1.0 - rho * rho)) * rng.gauss(0.0, 1.0)
        return y1, y2

    def update(self, t: float) -> None:
        img = self.image
        if not self._fired:
            if (img[self._ix] if self._ix >= 0 else t) < self._at:
                img[self._i] = 0.0
                return
            self._fired = True
            self._t0 = t
        tau = t - self._t0
        if tau >= self._dur:
            img[self._i] = 0.0
            return
        shape = self._shape
        if shape == 0:
            hi = tau + self._dt
            if hi > self._w:
                hi = self._w
            img[self._i] = self._height * (hi - tau)
        elif shape == 1:
            img[self._i] = self._f
        elif shape == 2:
            img[self._i] = self._amp * math.sin(self._omega * tau + self._phase)
        else:
            y = self._a1 * self._y1 + self._a2 * self._y2 + self._g * self._gauss(0.0, 1.0)
            self._y2 = self._y1
            self._y1 = y
            img[self._i] = y


BLOCKS = [Disturbance]

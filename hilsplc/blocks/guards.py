"""Limits and guards: bounds and rate limits on a signal, and a divergence guard on the velocity.

``hils.limit`` on any signal ``x`` (with ``dt`` the scan period)::

    clamp:  y_k = clamp(clamp(x_k, y_{k-1} - rate dt, y_{k-1} + rate dt), min, max)
    fault:  FaultError when x_k < min, x_k > max or |x_k - x_{k-1}| > rate dt

Before the first scan ``y_{k-1}`` (``x_{k-1}``) is ``initial``; when that is null the first
scan is bounded but not rate-limited.

``hils.divergence_guard`` faults when ``|v| > max_abs``, or when ``v`` oscillates: it counts
*reversals* of the signal's direction with a hysteresis of ``amplitude`` (a reversal is
counted when the signal, after moving one way, comes back by at least ``amplitude`` from
its extreme; noise smaller than ``amplitude`` never counts, whatever the scan period) and
faults when ``reversals`` of them fall within ``window`` seconds. With ``growth`` set, only
a growing oscillation faults: the newest swing must be at least ``growth`` times the oldest
of those counted. The reversal times and swings live in preallocated ring buffers of
``reversals`` entries, so a scan allocates nothing.

Every fault names the signal, the value, the bound and the scan time. Both blocks also
fault on a value that is not finite (nan or inf).
"""
from __future__ import annotations

import math
from typing import Any, ClassVar

from hilsplc.blocks.derived import check_signal_name
from hilsplc.contract import units
from hilsplc.contract.component import Block, Ports
from hilsplc.contract.params import Param
from hilsplc.errors import FaultError, StationError

ACTIONS = ("clamp", "fault")


def _known_unit(value: str) -> str | None:
    return units.check_unit(value)


def _quantity(params: Any, key: str, unit: str, where: str) -> float | None:
    """A number, or a "<number> <unit>" string converted to ``unit``; None stays None."""
    value = params[key]
    if value is None:
        return None
    try:
        return units.value_in(value, unit)
    except units.UnitError as exc:
        raise StationError(str(exc), key=f"{where}.{key}") from None


class Limit(Block):
    """Bounds [min, max] and a rate limit on a signal: clamp it into an output signal, or fault the run."""

    TYPE = "hils.limit"
    GUARD = True
    PARAMS: ClassVar[tuple[Param, ...]] = (
        Param("signal", "str", check=check_signal_name, doc="the signal to limit"),
        Param("unit", "str", check=_known_unit, doc="its unit (as the signal's writer declares it, e.g. m/s)"),
        Param("min", "any", default=None, nullable=True, doc="lower bound, in unit (null: none)"),
        Param("max", "any", default=None, nullable=True, doc="upper bound, in unit (null: none)"),
        Param("rate", default=None, nullable=True, minimum=0.0, exclusive_minimum=True,
              doc="largest change per second, in unit per s (a bare number; null: none)"),
        Param("action", "choice", default="clamp", choices=ACTIONS,
              doc="clamp: write the limited copy to output; fault: stop the run"),
        Param("output", "str", default=None, nullable=True, check=check_signal_name,
              doc="clamp: the output signal (default <signal>_lim); fault: none"),
        Param("initial", "any", default=None, nullable=True,
              doc="the value before the first scan, for the rate limit (null: the first scan is not rate-limited)"),
    )

    def __init__(self, name: str, params: Any, ctx: Any):
        super().__init__(name, params, ctx)
        p = params
        where = f"blocks.{name}"
        unit = p["unit"]
        lo = _quantity(p, "min", unit, where)
        hi = _quantity(p, "max", unit, where)
        init = _quantity(p, "initial", unit, where)
        if lo is None and hi is None and p["rate"] is None:
            raise StationError("a limit needs min, max or rate", key=where)
        if lo is not None and hi is not None and lo > hi:
            raise StationError(f"min ({lo:g} {unit}) is above max ({hi:g} {unit})", key=f"{where}.min")
        self._clamp = p["action"] == "clamp"
        if self._clamp:
            self._out = p["output"] or f"{p['signal']}_lim"
            if self._out == p["signal"]:
                raise StationError("output must be another signal than the limited one", key=f"{where}.output")
        else:
            if p["output"] is not None:
                raise StationError("action fault writes no output: remove output (or use action clamp)",
                                   key=f"{where}.output")
            self._out = None
        self._lo = -math.inf if lo is None else lo
        self._hi = math.inf if hi is None else hi
        self._rate = math.inf if p["rate"] is None else p["rate"]
        self._initial = math.nan if init is None else init
        self._sig, self._unit = p["signal"], unit

    def ports(self) -> Ports:
        p = self.params
        writes = {self._out: p["unit"]} if self._out is not None else {}
        return Ports(reads={p["signal"]: p["unit"]}, writes=writes)

    def on_bind(self) -> None:
        self._i = self.slot[self.params["signal"]]
        self._o = self.slot[self._out] if self._out is not None else -1
        dt = self.ctx.period
        self._step = self._rate * dt  # inf without a rate limit
        self._step_fault = self._step * (1.0 + 1e-9)  # no fault on rounding at the exact limit
        self._dt = dt

    def reset(self) -> None:
        self._prev = self._initial
        if self._o >= 0:
            x = self.image[self._i]
            if x - x == 0.0:  # finite
                self.image[self._o] = self._hi if x > self._hi else (self._lo if x < self._lo else x)
            else:
                self.image[self._o] = 0.0

    def update(self, t: float) -> None:
        img = self.image
        x = img[self._i]
        if x - x != 0.0:  # nan or inf
            raise FaultError(f"{self._sig} is not finite ({x}) at t = {t:g} s", component=f"blocks.{self.name}")
        p = self._prev
        if self._clamp:
            step = self._step
            if x > p + step:
                x = p + step
            elif x < p - step:
                x = p - step
            if x > self._hi:
                x = self._hi
            elif x < self._lo:
                x = self._lo
            self._prev = x
            img[self._o] = x
            return
        if x > self._hi or x < self._lo:
            self._bound_fault(x, t)
        if x - p > self._step_fault or p - x > self._step_fault:
            self._rate_fault(x, p, t)
        self._prev = x

    def _bound_fault(self, x: float, t: float) -> None:
        u = self._unit
        which = f"above max {self._hi:g} {u}" if x > self._hi else f"below min {self._lo:g} {u}"
        raise FaultError(f"{self._sig} = {x:.6g} {u} {which} at t = {t:g} s", component=f"blocks.{self.name}")

    def _rate_fault(self, x: float, p: float, t: float) -> None:
        u = self._unit
        dx = x - p
        raise FaultError(f"{self._sig} changed by {dx:+.6g} {u} in one scan ({dx / self._dt:+.6g} {u}/s), "
                         f"beyond rate {self._rate:g} {u}/s, at t = {t:g} s (from {p:.6g} to {x:.6g} {u})",
                         component=f"blocks.{self.name}")


class DivergenceGuard(Block):
    """Faults the run when the velocity [m/s] exceeds max_abs or oscillates: reversals within a sliding window."""

    TYPE = "hils.divergence_guard"
    GUARD = True
    PARAMS: ClassVar[tuple[Param, ...]] = (
        Param("signal", "str", default="v", check=check_signal_name, doc="the velocity signal [m/s] to watch"),
        Param("max_abs", unit="m/s", default=0.1, nullable=True, minimum=0.0, exclusive_minimum=True,
              doc="fault when |signal| exceeds this (null: no bound)"),
        Param("window", unit="s", default=2.0, minimum=0.0, exclusive_minimum=True,
              doc="sliding window of the oscillation test"),
        Param("reversals", "int", default=4, minimum=0,
              doc="fault when this many reversals fall within the window (0: no oscillation test)"),
        Param("amplitude", unit="m/s", default=0.005, minimum=0.0, exclusive_minimum=True,
              doc="hysteresis: a reversal counts only after a move back of at least this much"),
        Param("growth", unit="1", default=None, nullable=True, minimum=1.0,
              doc="with it, only a growing oscillation faults: newest swing >= growth * oldest in the window"),
        Param("start", unit="s", default=0.0, minimum=0.0, doc="the guard watches from this time on"),
    )

    def __init__(self, name: str, params: Any, ctx: Any):
        super().__init__(name, params, ctx)
        p = params
        where = f"blocks.{name}"
        n = p["reversals"]
        if p["max_abs"] is None and n == 0:
            raise StationError("the guard checks nothing: give max_abs or reversals >= 1", key=f"{where}.reversals")
        if n > 0 and (n - 1) * ctx.period > p["window"] * (1.0 + 1e-9):
            raise StationError(f"{n} reversals need at least {n - 1} scan periods ({(n - 1) * ctx.period:g} s); "
                               f"a window of {p['window']:g} s can never see them at a period of "
                               f"{ctx.period:g} s: make window longer or reversals fewer", key=f"{where}.window")
        self._n = n
        self._sig = p["signal"]

    def ports(self) -> Ports:
        return Ports(reads={self.params["signal"]: "m/s"})

    def on_bind(self) -> None:
        p = self.params
        self._i = self.slot[p["signal"]]
        self._max = math.inf if p["max_abs"] is None else p["max_abs"]
        self._amp = p["amplitude"] if self._n > 0 else math.inf  # inf: no reversal is ever counted
        self._win = p["window"] * (1.0 + 1e-9) + 1e-12
        self._growth = p["growth"]
        self._start = p["start"]
        n = max(self._n, 1)
        self._times = [0.0] * n  # ring buffer: times of the last n reversals
        self._swings = [0.0] * n  # and the swing that each closed
        self._rn = n

    def reset(self) -> None:
        self._dir = 0  # 0: not yet known, +1 rising, -1 falling
        self._hi = -math.inf  # extremes while the direction is unknown
        self._lo = math.inf
        self._ext = 0.0  # extreme of the current leg
        self._turn = 0.0  # value at the last turning point
        self._k = 0  # next ring-buffer slot
        self._count = 0  # reversals so far
        for j in range(self._rn):
            self._times[j] = 0.0
            self._swings[j] = 0.0

    @property
    def reversal_count(self) -> int:
        """Reversals counted since reset."""
        return self._count

    def update(self, t: float) -> None:
        x = self.image[self._i]
        if x - x != 0.0:
            raise FaultError(f"{self._sig} is not finite ({x}) at t = {t:g} s", component=f"blocks.{self.name}")
        if t < self._start:
            return
        if x > self._max or x < -self._max:
            raise FaultError(f"|{self._sig}| = {abs(x):.6g} m/s exceeds max_abs {self._max:g} m/s at t = {t:g} s "
                             f"(diverging)", component=f"blocks.{self.name}")
        d = self._dir
        if d > 0:
            if x > self._ext:
                self._ext = x
            elif self._ext - x >= self._amp:
                self._reversal(x, t)
        elif d < 0:
            if x < self._ext:
                self._ext = x
            elif x - self._ext >= self._amp:
                self._reversal(x, t)
        else:
            if x > self._hi:
                self._hi = x
            if x < self._lo:
                self._lo = x
            if x - self._lo >= self._amp:
                self._dir, self._ext, self._turn = 1, x, self._lo
            elif self._hi - x >= self._amp:
                self._dir, self._ext, self._turn = -1, x, self._hi

    def _reversal(self, x: float, t: float) -> None:
        ext = self._ext
        swing = ext - self._turn
        if swing < 0.0:
            swing = -swing
        self._turn = ext
        self._ext = x
        self._dir = -self._dir
        k = self._k
        self._times[k] = t
        self._swings[k] = swing
        k += 1
        if k == self._rn:
            k = 0
        self._k = k
        self._count += 1
        if self._count < self._n:
            return
        t_old = self._times[k]  # the oldest of the last n reversals
        if t - t_old > self._win:
            return
        growth = self._growth
        s_old = self._swings[k]
        if growth is not None and not swing >= growth * s_old:
            return
        grew = f", swings grew from {s_old:.4g} to {swing:.4g} m/s" if growth is not None else \
            f", last swing {swing:.4g} m/s"
        raise FaultError(f"{self._sig} oscillates: {self._n} reversals of at least {self._amp:g} m/s within "
                         f"{t - t_old:.6g} s (window {self.params['window']:g} s){grew}, at t = {t:g} s "
                         f"({self._sig} = {x:.6g} m/s)", component=f"blocks.{self.name}")


BLOCKS = [Limit, DivergenceGuard]

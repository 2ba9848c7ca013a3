"""Command profiles: the wheel's angular velocity and the carriage's velocity as functions of time.

Both blocks compute the same piecewise-linear profile of scan time ``t`` (so the result
does not depend on the scan period, only on where the scans sample it)::

    y(t) = 0                                     t < delay
         = A (t - delay) / T_up                  delay <= t < delay + T_up    (start ramp)
         = A                                     delay + T_up <= t < brake    (hold)
         = y_b (1 - (t - brake) / T_b)           brake <= t < brake + T_b     (brake ramp)
         = 0                                     t >= brake + T_b

``A`` is the hold value, ``T_up`` the start-ramp time (``ramp``, or ``|A| / rate``),
``y_b`` the profile's value at ``brake`` (``A``, or less when braking starts during the
start ramp) and ``T_b`` the brake-ramp time: ``brake_ramp`` is the time from ``A`` down to
zero (so ``T_b = brake_ramp |y_b| / |A|``), or ``T_b = |y_b| / brake_rate``. A ramp of 0 is
a step. The paper sees strong vibration after a step brake: ``brake_ramp`` softens it.
"""
from __future__ import annotations

import math
from typing import Any, ClassVar

from hilsplc.contract.component import Block
from hilsplc.contract.params import Param
from hilsplc.errors import StationError


def _timing_params(rate_unit: str | None, rate_doc: str) -> tuple[Param, ...]:
    return (
        Param("delay", unit="s", default=0.0, minimum=0.0, doc="start delay: the profile is 0 before it"),
        Param("ramp", unit="s", default=0.0, minimum=0.0,
              doc="start-ramp time from 0 to the hold value (0: a step; or give rate)"),
        Param("rate", unit=rate_unit, default=None, nullable=True, minimum=0.0, exclusive_minimum=True,
              doc=f"start-ramp rate {rate_doc} (instead of ramp)"),
        Param("brake", unit="s", default=None, nullable=True, minimum=0.0,
              doc="time at which braking to zero starts (null: never)"),
        Param("brake_ramp", unit="s", default=0.0, minimum=0.0,
              doc="brake-ramp time from the hold value to 0 (0: a step; or give brake_rate)"),
        Param("brake_rate", unit=rate_unit, default=None, nullable=True, minimum=0.0, exclusive_minimum=True,
              doc=f"brake-ramp rate {rate_doc} (instead of brake_ramp)"),
    )


class _Profile(Block):
    """Common part of the profile blocks: ``_amplitude`` and ``_port`` set by the subclass."""

    _PORT: ClassVar[str] = ""
    _SCALE: ClassVar[float] = 1.0  # parameter unit -> signal unit

    def __init__(self, name: str, params: Any, ctx: Any):
        super().__init__(name, params, ctx)
        p = params
        key = f"blocks.{name}"
        if p["rate"] is not None and p["ramp"] != 0.0:
            raise StationError("give ramp or rate, not both", key=f"{key}.rate")
        if p["brake_rate"] is not None and p["brake_ramp"] != 0.0:
            raise StationError("give brake_ramp or brake_rate, not both", key=f"{key}.brake_rate")
        if p["brake"] is not None and p["brake"] < p["delay"]:
            raise StationError(f"brake ({p['brake']} s) must not come before delay ({p['delay']} s)",
                               key=f"{key}.brake")
        a = self._amplitude() * self._SCALE
        mag = abs(a)
        t0 = p["delay"]
        if p["rate"] is not None:
            t_up = mag / (p["rate"] * self._SCALE)
        else:
            t_up = p["ramp"]
        tb = math.inf if p["brake"] is None else p["brake"]
        self._a, self._t0, self._t1, self._tb = a, t0, t0 + t_up, tb
        yb = self._up(tb) if tb < math.inf else a
        if mag == 0.0:
            t_b = 0.0
        elif p["brake_rate"] is not None:
            t_b = abs(yb) / (p["brake_rate"] * self._SCALE)
        else:
            t_b = p["brake_ramp"] * abs(yb) / mag
        self._yb, self._t2 = yb, tb + t_b

    def _amplitude(self) -> float:
        raise NotImplementedError

    def _up(self, t: float) -> float:
        if t < self._t0:
            return 0.0
        if t < self._t1:
            return self._a * (t - self._t0) / (self._t1 - self._t0)
        return self._a

    def on_bind(self) -> None:
        self._i = self.slot[self._PORT]

    def reset(self) -> None:
        self.image[self._i] = 0.0

    def update(self, t: float) -> None:
        if t >= self._tb:
            if t >= self._t2:
                y = 0.0
            else:
                y = self._yb * (1.0 - (t - self._tb) / (self._t2 - self._tb))
        elif t < self._t0:
            y = 0.0
        elif t < self._t1:
            y = self._a * (t - self._t0) / (self._t1 - self._t0)
        else:
            y = self._a
        self.image[self._i] = y


class WheelProfile(_Profile):
    """Wheel command profile: delay, start ramp, hold at omega [deg/s], brake ramp to zero; writes omega_cmd [rad/s]."""

    TYPE = "hils.wheel_profile"
    PARAMS: ClassVar[tuple[Param, ...]] = (
        Param("omega", unit="deg/s", doc="hold value of the wheel angular velocity"),
    ) + _timing_params(None, "[deg/s per s, a bare number]")
    WRITES = {"omega_cmd": "rad/s"}
    _PORT = "omega_cmd"
    _SCALE = math.pi / 180.0

    def _amplitude(self) -> float:
        return float(self.params["omega"])


class CarriageProfile(_Profile):
    """Carriage velocity profile for open-loop tests: delay, start ramp, hold at v, brake ramp; writes v_cmd [m/s]."""

    TYPE = "hils.carriage_profile"
    PARAMS: ClassVar[tuple[Param, ...]] = (
        Param("v", unit="m/s", doc="hold value of the carriage velocity"),
    ) + _timing_params("m/s^2", "[m/s^2]")
    WRITES = {"v_cmd": "m/s"}
    _PORT = "v_cmd"

    def _amplitude(self) -> float:
        return float(self.params["v"])


BLOCKS = [WheelProfile, CarriageProfile]

"""Source blocks of the paper's experiments: the virtual traction load and the wheel-speed command."""
from __future__ import annotations

import math
from typing import ClassVar

from hilsplc.contract.component import Block
from hilsplc.contract.params import Param


class ConstantLoad(Block):
    """Virtual traction load F_vir (paper Eq. 6), constant from t = start [s]."""

    TYPE = "hils.constant_load"
    PARAMS: ClassVar[tuple[Param, ...]] = (
        Param("F_vir", unit="N", default=0.0, tunable=True, doc="virtual traction load"),
        Param("start", unit="s", default=0.0, minimum=0.0, doc="time from which the load applies"),
    )
    WRITES = {"F_vir": "N"}

    def on_bind(self) -> None:
        self._i = self.slot["F_vir"]
        self._f = self.params["F_vir"]
        self._start = self.params["start"]

    def on_tune(self, name: str, value: float) -> None:
        self._f = value  # F_vir, the only tunable parameter

    def reset(self) -> None:
        self.image[self._i] = self._f if self._start <= 0.0 else 0.0

    def update(self, t: float) -> None:
        self.image[self._i] = self._f if t >= self._start else 0.0


class WheelCommand(Block):
    """Wheel angular-velocity command: constant omega [deg/s] from t = start, zero before (and after stop)."""

    TYPE = "hils.wheel_command"
    PARAMS: ClassVar[tuple[Param, ...]] = (
        Param("omega", unit="deg/s", tunable=True, doc="commanded wheel angular velocity"),
        Param("start", unit="s", default=0.0, minimum=0.0, doc="time at which the wheel starts"),
        Param("stop", unit="s", default=None, nullable=True, minimum=0.0,
              doc="time at which the command returns to zero (none: never)"),
    )
    WRITES = {"omega_cmd": "rad/s"}

    def on_bind(self) -> None:
        self._i = self.slot["omega_cmd"]
        self._w = math.radians(self.params["omega"])
        self._start = self.params["start"]
        stop = self.params["stop"]
        self._stop = math.inf if stop is None else stop

    def on_tune(self, name: str, value: float) -> None:
        self._w = math.radians(value)  # omega, the only tunable parameter

    def reset(self) -> None:
        self.image[self._i] = 0.0

    def update(self, t: float) -> None:
        self.image[self._i] = self._w if self._start <= t < self._stop else 0.0

BLOCKS = [ConstantLoad, WheelCommand]

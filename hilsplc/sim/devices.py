"""The simulated devices of the single-wheel testbed.

Each refers to a :class:`~hilsplc.sim.testbed.Testbed` instance by name (parameter
``testbed``, default ``testbed``) and advances it to the scan time before reading.
They stand in for the real rig's devices one for one:

=====================  ==========================================  ====================
type                   stands in for                               ports
=====================  ==========================================  ====================
``sim.force_sensor``   the force-torque sensor (drawbar pull)      writes ``F_hat`` [N]
``sim.carriage``       the translational actuator and ball screw   reads ``v_cmd``, writes ``v_c``
``sim.wheel_motor``    the in-wheel drive                          reads ``omega_cmd``, writes ``omega``
``sim.scale``          a linear scale (horizontal or vertical)     writes ``x`` [m]
``sim.load_actuator``  a vertical load actuator on the wheel       reads ``W_cmd`` [N]
=====================  ==========================================  ====================
"""
from __future__ import annotations

import random
import zlib
from collections.abc import Mapping
from typing import Any, ClassVar

from hilsplc.contract.component import Context, Device, Ports, Status
from hilsplc.contract.params import Param
from hilsplc.errors import NotConfirmedError, StationError
from hilsplc.sim.testbed import Testbed

_TESTBED = Param("testbed", "str", default="testbed", doc="name of the sim.testbed device")


class _SimDevice(Device):
    SIMULATED = True
    bed: Testbed

    def link(self) -> None:
        self.bed = self.resource("testbed", Testbed)

    def _rng(self) -> random.Random:
        return random.Random((self.ctx.seed << 32) ^ zlib.crc32(self.name.encode()))

    _SAFE_COMMAND: ClassVar[str] = ""
    """The testbed command this device drives, set to 0 by ``safe()`` ("" for an input only)."""

    def on_safe(self) -> None:
        """The driven testbed command to 0; an output device without its testbed has sent nothing (NOT confirmed)."""
        bed = getattr(self, "bed", None)
        if self._SAFE_COMMAND:
            if bed is None:
                raise NotConfirmedError(self.name, f"{self._SAFE_COMMAND} was not set to 0: no testbed linked")
            setattr(bed, self._SAFE_COMMAND, 0.0)
        self.safe_applied = True


class ForceSensor(_SimDevice):
    """Simulated force sensor: the drawbar pull of the wheel, lagged, with optional Gaussian noise."""

    TYPE = "sim.force_sensor"
    PARAMS = (_TESTBED,
              Param("noise", unit="N", default=0.0, minimum=0.0, doc="standard deviation of the noise"),
              Param("offset", unit="N", default=0.0, doc="constant offset (an untared sensor)"))
    WRITES = {"F_hat": "N"}

    def on_bind(self) -> None:
        self._i = self.slot["F_hat"]

    def on_activate(self) -> None:
        self._gauss = self._rng().gauss
        self._noise = self.params["noise"]
        self._offset = self.params["offset"]

    def read(self, t: float) -> Status:
        bed = self.bed
        bed.advance_to(t)
        f = bed.f_meas + self._offset
        if self._noise:
            f += self._gauss(0.0, self._noise)
        self.image[self._i] = f
        return Status.OK


class Carriage(_SimDevice):
    """Simulated carriage: follows v_cmd through a servo lag (mode servo, HILS) or moves by itself (mode free).

    In mode free it moves by its own dynamics (the testbed's)."""

    TYPE = "sim.carriage"
    _SAFE_COMMAND = "v_cmd"
    PARAMS = (_TESTBED,
              Param("mode", "choice", default="servo", choices=Testbed.MODES,
                    doc="servo: ball screw attached, follows v_cmd (HILS); free: self-propelled"),
              Param("v_max", unit="m/s", default=0.2, minimum=0.0, exclusive_minimum=True,
                    doc="largest velocity command accepted (clamped)"))

    _PORTS: ClassVar[Mapping[str, Ports]] = {
        "servo": Ports(reads={"v_cmd": "m/s"}, writes={"v_c": "m/s"}),  # follows the HILS's command
        "free": Ports(writes={"v_c": "m/s"}),                           # self-propelled: reads nothing
    }

    def ports(self) -> Ports:
        return self._PORTS[self.params["mode"]]

    def on_bind(self) -> None:
        self._i_v = self.slot["v_c"]
        self._i_cmd = self.slot.get("v_cmd", -1)
        self._vmax = self.params["v_max"]

    def on_configure(self) -> None:
        self.bed.attach_carriage(self.params["mode"])

    def read(self, t: float) -> Status:
        self.bed.advance_to(t)
        self.image[self._i_v] = self.bed.v
        return Status.OK

    def write(self, t: float) -> Status:
        if self._i_cmd >= 0:
            v = self.image[self._i_cmd]
            vmax = self._vmax
            self.bed.v_cmd = vmax if v > vmax else (-vmax if v < -vmax else v)
        return Status.OK


class WheelMotor(_SimDevice):
    """Simulated in-wheel motor: omega follows omega_cmd with the testbed's motor lag."""

    TYPE = "sim.wheel_motor"
    _SAFE_COMMAND = "omega_cmd"
    PARAMS = (_TESTBED,)
    READS = {"omega_cmd": "rad/s"}
    WRITES = {"omega": "rad/s"}

    def on_bind(self) -> None:
        self._i_cmd = self.slot["omega_cmd"]
        self._i_w = self.slot["omega"]

    def read(self, t: float) -> Status:
        self.bed.advance_to(t)
        self.image[self._i_w] = self.bed.omega
        return Status.OK

    def write(self, t: float) -> Status:
        self.bed.omega_cmd = self.image[self._i_cmd]
        return Status.OK


class Scale(_SimDevice):
    """Simulated linear scale: carriage position (horizontal) or wheel sinkage (vertical), quantised."""

    TYPE = "sim.scale"
    PARAMS = (_TESTBED,
              Param("axis", "choice", default="horizontal", choices=("horizontal", "vertical")),
              Param("resolution", unit="m", default=1e-6, minimum=0.0, doc="quantisation step (0: none)"))
    WRITES = {"x": "m"}

    def on_bind(self) -> None:
        self._i = self.slot["x"]
        self._vertical = self.params["axis"] == "vertical"
        self._res = self.params["resolution"]

    def read(self, t: float) -> Status:
        bed = self.bed
        bed.advance_to(t)
        value = bed.h if self._vertical else bed.x
        if self._res:
            value = round(value / self._res) * self._res
        self.image[self._i] = value
        return Status.OK


DEFAULT_LOADS = (5.0, 10.0, 20.0, 30.0, 45.0, 60.0, 80.0, 100.0, 130.0)


class LoadActuator(_SimDevice):
    """Simulated vertical load actuator: the soil carries W_cmd (clamped to [W_min, W_max]) instead of the testbed's W.

    Its ``safe()`` returns the load to the testbed's ``W`` (the rig's nominal load)."""

    TYPE = "sim.load_actuator"
    PARAMS = (_TESTBED,
              Param("W_grid", "list", unit="N", default=DEFAULT_LOADS,
                    doc="loads at which the soil model is solved (interpolated between)"),
              Param("W_min", unit="N", default=1.0, minimum=0.0, doc="smallest load applied (clamped)"),
              Param("W_max", unit="N", default=200.0, minimum=0.0, exclusive_minimum=True,
                    doc="largest load applied (clamped)"))
    READS = {"W_cmd": "N"}

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Context):
        super().__init__(name, params, ctx)
        if params["W_min"] > params["W_max"]:
            raise StationError(f"W_min ({params['W_min']:g} N) exceeds W_max ({params['W_max']:g} N)",
                               key=f"devices.{name}.W_min")

    def on_bind(self) -> None:
        self._i = self.slot["W_cmd"]
        self._lo, self._hi = self.params["W_min"], self.params["W_max"]

    def on_configure(self) -> None:
        self.bed.attach_load_actuator(tuple(self.params["W_grid"]))

    def write(self, t: float) -> Status:
        w = self.image[self._i]
        self.bed.set_load(self._lo if w < self._lo else (self._hi if w > self._hi else w))
        return Status.OK

    def on_safe(self) -> None:
        """The load back to the testbed's W; without a testbed nothing was applied (NOT confirmed)."""
        bed = getattr(self, "bed", None)
        if bed is None:
            raise NotConfirmedError(self.name, "the load was not returned to W: no testbed linked")
        if bed.loaded is not None:  # None: the actuator never attached (its configure failed), the soil carries W
            bed.set_load(float(bed.params["W"]))
        self.safe_applied = True

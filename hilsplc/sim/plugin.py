"""Registers the simulated station's devices (an entry point of hilsplc's own distribution)."""
from __future__ import annotations

from hilsplc.contract.component import Device
from hilsplc.contract.hookspecs import hookimpl
from hilsplc.sim.devices import Carriage, ForceSensor, LoadActuator, Scale, WheelMotor
from hilsplc.sim.testbed import Testbed

HILSPLC_CONTRACT = ">=1.0,<2"
"""The hilsplc contract versions (``hilsplc.CONTRACT_VERSION``) this plugin supports."""


@hookimpl
def hilsplc_device_types() -> list[type[Device]]:
    return [Testbed, ForceSensor, Carriage, WheelMotor, Scale, LoadActuator]

"""Registers the simulated station's devices (an entry point of hilsplc's own distribution)."""
from __future__ import annotations

from ..component import Device
from ..hookspecs import hookimpl
from .devices import Carriage, ForceSensor, LoadActuator, Scale, WheelMotor
from .testbed import Testbed

HILSPLC_CONTRACT = ">=1.0,<2"
"""The hilsplc contract versions (``hilsplc.CONTRACT_VERSION``) this plugin supports."""


@hookimpl
def hilsplc_device_types() -> list[type[Device]]:
    return [Testbed, ForceSensor, Carriage, WheelMotor, Scale, LoadActuator]

"""Registers the simulated station's devices (an entry point of hilsplc's own distribution)."""
from __future__ import annotations

from ..hookspecs import hookimpl
from .devices import Carriage, ForceSensor, Scale, WheelMotor
from .testbed import Testbed


@hookimpl
def hilsplc_device_types():  # type: ignore[no-untyped-def]
    return [Testbed, ForceSensor, Carriage, WheelMotor, Scale]

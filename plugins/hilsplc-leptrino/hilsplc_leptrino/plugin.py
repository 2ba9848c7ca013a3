"""The hilsplc plugin module of this distribution (entry point ``leptrino``).

Registers one device type, ``leptrino.ft_sensor`` (:class:`~hilsplc_leptrino.sensor.LeptrinoFTSensor`).
"""
from __future__ import annotations

from hilsplc import Device, hookimpl

from .sensor import LeptrinoFTSensor


@hookimpl
def hilsplc_device_types() -> list[type[Device]]:
    """The device classes of this plugin."""
    return [LeptrinoFTSensor]

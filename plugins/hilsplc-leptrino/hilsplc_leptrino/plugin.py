"""The hilsplc plugin module of this distribution (entry point ``leptrino``).

Registers one device type, ``leptrino.ft_sensor`` (:class:`~hilsplc_leptrino.sensor.LeptrinoFTSensor`).
"""
from __future__ import annotations

from hilsplc import Device, hookimpl

from .sensor import LeptrinoFTSensor

HILSPLC_CONTRACT = ">=1.0,<2"
"""The hilsplc contract versions (``hilsplc.CONTRACT_VERSION``) this plugin supports."""


@hookimpl
def hilsplc_device_types() -> list[type[Device]]:
    """The device classes of this plugin."""
    return [LeptrinoFTSensor]

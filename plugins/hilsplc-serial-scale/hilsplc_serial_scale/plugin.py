"""The hilsplc plugin module of this distribution (entry point ``serial_scale``).

Registers one device type, ``serial.scale`` (:class:`~hilsplc_serial_scale.scale.SerialScale`).
"""
from __future__ import annotations

from hilsplc import Device, hookimpl

from .scale import SerialScale

HILSPLC_CONTRACT = ">=1.0,<2"
"""The hilsplc contract versions (``hilsplc.CONTRACT_VERSION``) this plugin supports."""


@hookimpl
def hilsplc_device_types() -> list[type[Device]]:
    """The device classes of this plugin."""
    return [SerialScale]

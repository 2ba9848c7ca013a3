"""The hilsplc plugin module of this distribution (entry point ``serial_scale``).

Registers one device type, ``serial.scale`` (:class:`~hilsplc_serial_scale.scale.SerialScale`).
"""
from __future__ import annotations

from hilsplc import Device, hookimpl

from .scale import SerialScale


@hookimpl
def hilsplc_device_types() -> list[type[Device]]:
    """The device classes of this plugin."""
    return [SerialScale]

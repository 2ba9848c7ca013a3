"""Registers ``can.bus`` (entry point ``can_bus`` of group ``hilsplc``)."""
from __future__ import annotations

from hilsplc import Device, hookimpl

from .bus import CanBus

HILSPLC_CONTRACT = ">=1.0,<2"
"""The hilsplc contract versions (``hilsplc.CONTRACT_VERSION``) this plugin supports."""


@hookimpl
def hilsplc_device_types() -> list[type[Device]]:
    return [CanBus]

"""Registers ``odrive.axis`` (entry point ``odrive`` of group ``hilsplc``)."""
from __future__ import annotations

from hilsplc import Device, hookimpl

from .axis import ODriveAxis


@hookimpl
def hilsplc_device_types() -> list[type[Device]]:
    return [ODriveAxis]

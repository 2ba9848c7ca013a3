"""Registers ``dbc.device`` (entry point ``can_dbc`` of group ``hilsplc``)."""
from __future__ import annotations

from hilsplc import Device, hookimpl

from .device import DbcDevice


@hookimpl
def hilsplc_device_types() -> list[type[Device]]:
    return [DbcDevice]

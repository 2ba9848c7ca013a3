"""Registers ``modbus.client`` and ``modbus.device`` (entry point ``modbus`` of group ``hilsplc``)."""
from __future__ import annotations

from hilsplc import Device, hookimpl

from .device import ModbusDevice
from .link import ModbusClient

HILSPLC_CONTRACT = ">=1.0,<2"
"""The hilsplc contract versions (``hilsplc.CONTRACT_VERSION``) this plugin supports."""


@hookimpl
def hilsplc_device_types() -> list[type[Device]]:
    return [ModbusClient, ModbusDevice]

"""hilsplc plugin: generic Modbus devices (``modbus.device``) described by a register map in the station file,
on a shared RTU or TCP link (``modbus.client``) that polls them in its own thread."""
from __future__ import annotations

from .device import ModbusDevice
from .link import ModbusClient

__all__ = ["ModbusClient", "ModbusDevice"]

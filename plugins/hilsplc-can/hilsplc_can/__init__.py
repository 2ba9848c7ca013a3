"""hilsplc plugin: a CAN bus as a shared resource (``can.bus``) for a station's CAN devices."""
from __future__ import annotations

from .bus import CanBus, Sender
from .device import BUS_PARAM, CanDevice

__all__ = ["BUS_PARAM", "CanBus", "CanDevice", "Sender"]

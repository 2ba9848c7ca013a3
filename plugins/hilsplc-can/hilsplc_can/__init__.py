"""hilsplc plugin: a CAN bus as a shared resource (``can.bus``) for a station's CAN devices."""
from __future__ import annotations

from .bus import CanBus, Sender

__all__ = ["CanBus", "Sender"]

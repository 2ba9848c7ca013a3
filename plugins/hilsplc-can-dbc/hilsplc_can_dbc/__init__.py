"""hilsplc plugin: generic CAN devices described by a DBC file (``dbc.device``), on a station's ``can.bus``."""
from __future__ import annotations

from .device import DbcDevice

__all__ = ["DbcDevice"]

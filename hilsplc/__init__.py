"""hilsplc: Hardware-In-the-Loop Simulation of wheeled rover mobility on soft soil,
on a PLC-style scan cycle.

Public surface for station users and plugin authors; everything else is internal.
"""
from __future__ import annotations

from .clock import Clock, RealtimeClock, VirtualClock
from .component import Block, Component, Context, Device, Ports, Status
from .errors import (DeviceError, FaultError, HilsError, Location, PluginError, StationError,
                     WiringError)
from .hookspecs import hookimpl
from .params import REQUIRED, Param

__version__ = "0.1.0"

__all__ = [
    "Block", "Clock", "Component", "Context", "Device", "DeviceError", "FaultError", "HilsError",
    "Location", "Param", "PluginError", "Ports", "REQUIRED", "RealtimeClock", "StationError", "Status",
    "VirtualClock", "WiringError", "__version__", "hookimpl",
]

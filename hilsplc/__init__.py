"""hilsplc: Hardware-In-the-Loop Simulation of wheeled rover mobility on soft soil,
on a PLC-style scan cycle.

Public surface for station users and plugin authors; everything else is internal.
"""
from __future__ import annotations

from .clock import Clock, RealtimeClock, VirtualClock
from .component import Block, Component, Context, Device, Ports, Status
from .errors import (
    CompareError,
    DeviceError,
    FaultError,
    HilsError,
    Location,
    PluginError,
    RecordError,
    StabilityError,
    StationError,
    UnitError,
    UsageError,
    WiringError,
)
from .hookspecs import hookimpl
from .params import REQUIRED, Param

__version__ = "0.1.0"

__all__ = [
    "Block", "Clock", "CompareError", "Component", "Context", "Device", "DeviceError", "FaultError",
    "HilsError", "Location", "Param", "PluginError", "Ports", "REQUIRED", "RealtimeClock", "RecordError",
    "StabilityError", "StationError", "Status", "UnitError", "UsageError", "VirtualClock", "WiringError",
    "__version__", "hookimpl",
]

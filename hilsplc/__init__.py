"""hilsplc: Hardware-In-the-Loop Simulation of wheeled rover mobility on soft soil,
on a PLC-style scan cycle.

Public surface for station users and plugin authors; everything else is internal.
The names are imported when first used (PEP 562), so that ``import hilsplc.entry`` can
install the stop-signal handlers before anything heavy is imported.
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_WHERE = {
    "Clock": "clock", "RealtimeClock": "clock", "VirtualClock": "clock",
    "Block": "component", "Component": "component", "Context": "component", "Device": "component",
    "Ports": "component", "Status": "component",
    "CompareError": "errors", "DeviceError": "errors", "FaultError": "errors", "HilsError": "errors",
    "Location": "errors", "PluginError": "errors", "RecordError": "errors", "StabilityError": "errors",
    "StationError": "errors", "UnitError": "errors", "UsageError": "errors", "WiringError": "errors",
    "CONTRACT_VERSION": "hookspecs", "hookimpl": "hookspecs",
    "REQUIRED": "params", "Param": "params",
}

__all__ = [
    "CONTRACT_VERSION",
    "Block", "Clock", "CompareError", "Component", "Context", "Device", "DeviceError", "FaultError",
    "HilsError", "Location", "Param", "PluginError", "Ports", "REQUIRED", "RealtimeClock", "RecordError",
    "StabilityError", "StationError", "Status", "UnitError", "UsageError", "VirtualClock", "WiringError",
    "__version__", "hookimpl",
]

if TYPE_CHECKING:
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
    from .hookspecs import CONTRACT_VERSION, hookimpl
    from .params import REQUIRED, Param


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'hilsplc' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__

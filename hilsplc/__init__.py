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
    "Clock": "contract.clock", "RealtimeClock": "contract.clock", "VirtualClock": "contract.clock",
    "Block": "contract.component", "Component": "contract.component", "Context": "contract.component",
    "Device": "contract.component", "Ports": "contract.component", "Status": "contract.component",
    "CompareError": "errors", "DeviceError": "errors", "FaultError": "errors", "HilsError": "errors",
    "Location": "errors", "NotConfirmedError": "errors", "PluginError": "errors", "RecordError": "errors",
    "StabilityError": "errors",
    "StationError": "errors", "UnitError": "errors", "UsageError": "errors", "WiringError": "errors",
    "CONTRACT_VERSION": "contract.hookspecs", "hookimpl": "contract.hookspecs",
    "REQUIRED": "contract.params", "Param": "contract.params",
    "Session": "session", "run": "session", "station_path": "session", "RunResult": "scan.executive",
    "load_registry": "station.registry", "Registry": "station.registry",
}

__all__ = [
    "Block", "CONTRACT_VERSION", "Clock", "CompareError", "Component", "Context", "Device", "DeviceError",
    "FaultError", "HilsError", "Location", "NotConfirmedError", "Param", "PluginError", "Ports", "REQUIRED",
    "RealtimeClock",
    "RecordError", "Registry", "RunResult", "Session", "StabilityError", "StationError", "Status", "UnitError",
    "UsageError", "VirtualClock", "WiringError", "hookimpl", "load_registry", "run", "station_path", "units",
    "__version__",
]

if TYPE_CHECKING:
    from .contract import units
    from .contract.clock import Clock, RealtimeClock, VirtualClock
    from .contract.component import Block, Component, Context, Device, Ports, Status
    from .contract.hookspecs import CONTRACT_VERSION, hookimpl
    from .contract.params import REQUIRED, Param
    from .errors import (
        CompareError,
        DeviceError,
        FaultError,
        HilsError,
        Location,
        NotConfirmedError,
        PluginError,
        RecordError,
        StabilityError,
        StationError,
        UnitError,
        UsageError,
        WiringError,
    )
    from .scan.executive import RunResult
    from .session import Session, run, station_path
    from .station.registry import Registry, load_registry


_MODULES = {"units": "contract.units"}
"""Public modules reachable as attributes (``from hilsplc import units``)."""


def __getattr__(name: str) -> Any:
    if name in _MODULES:
        value = importlib.import_module(f".{_MODULES[name]}", __name__)
        globals()[name] = value
        return value
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'hilsplc' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__

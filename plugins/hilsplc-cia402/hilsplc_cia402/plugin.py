"""The hilsplc plugin module of this distribution (entry point ``cia402``): registers ``cia402.drive``."""
from __future__ import annotations

from hilsplc import Device, hookimpl

from .drive import Cia402Drive


@hookimpl
def hilsplc_device_types() -> list[type[Device]]:
    """The device classes of this plugin."""
    return [Cia402Drive]

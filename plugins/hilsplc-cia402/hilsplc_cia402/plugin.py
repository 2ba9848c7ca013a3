"""The hilsplc plugin module of this distribution (entry point ``cia402``): registers ``cia402.drive``."""
from __future__ import annotations

from hilsplc import Device, hookimpl

from .drive import Cia402Drive

HILSPLC_CONTRACT = ">=1.0,<2"
"""The hilsplc contract versions (``hilsplc.CONTRACT_VERSION``) this plugin supports."""


@hookimpl
def hilsplc_device_types() -> list[type[Device]]:
    """The device classes of this plugin."""
    return [Cia402Drive]

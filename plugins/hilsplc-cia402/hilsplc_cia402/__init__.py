"""hilsplc plugin: CANopen CiA 402 velocity drives (``cia402.drive``) on a shared ``can.bus``, with an emulator."""
from __future__ import annotations

from .drive import Cia402Drive

__all__ = ["Cia402Drive"]

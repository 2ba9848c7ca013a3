"""hilsplc plugin: an ODrive axis over CAN simple (``odrive.axis``), with an emulator."""
from __future__ import annotations

from .axis import ODriveAxis

__all__ = ["ODriveAxis"]

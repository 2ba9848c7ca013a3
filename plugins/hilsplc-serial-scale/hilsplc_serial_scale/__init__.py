"""hilsplc-serial-scale: a generic serial linear scale reader (device type ``serial.scale``).

The plugin registers :class:`SerialScale` through the ``hilsplc`` entry-point group
(see :mod:`hilsplc_serial_scale.plugin`); :mod:`hilsplc_serial_scale.emulator` provides
a scale on a pseudo-terminal for tests and for trying a station without the hardware.
"""
from __future__ import annotations

from .scale import DEFAULT_PATTERN, SerialScale

__version__ = "0.1.0"

__all__ = ["DEFAULT_PATTERN", "SerialScale", "__version__"]

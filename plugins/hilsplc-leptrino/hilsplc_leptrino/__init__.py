"""hilsplc-leptrino: the Leptrino 6-axis force-torque sensor (device type ``leptrino.ft_sensor``).

The plugin registers :class:`LeptrinoFTSensor` through the ``hilsplc`` entry-point group
(:mod:`hilsplc_leptrino.plugin`). :mod:`hilsplc_leptrino.protocol` frames and decodes the
wire protocol, :mod:`hilsplc_leptrino.messages` holds the commands and reply layouts, and
:mod:`hilsplc_leptrino.emulator` provides a sensor on a pseudo-terminal.
"""
from __future__ import annotations

from .sensor import LeptrinoFTSensor

__version__ = "0.1.0"

__all__ = ["LeptrinoFTSensor", "__version__"]

"""``CanDevice``: the base of a device on a station's ``can.bus`` (``cia402.drive``, ``odrive.axis``, ``dbc.device``).

Contract: a subclass lists :data:`BUS_PARAM` in its ``PARAMS`` (the ``bus`` parameter, default
``can0``: the name of a ``can.bus`` device declared before it). ``link()`` resolves it with
:meth:`hilsplc.Component.resource` (a StationError naming the device and the parameter when it is
not a ``can.bus``) into :attr:`CanDevice.can`, and takes the device's place in the bus's per-scan
transmit queue, :attr:`CanDevice.tx` (a :class:`~hilsplc_can.Sender`: ``write()`` queues, the
bus's ``end_of_scan`` sends). A subclass that overrides ``link()`` calls ``super().link()``.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from hilsplc import Context, Device, Param

from .bus import CanBus, Sender

BUS_PARAM = Param("bus", "str", default="can0", doc="the station's can.bus device (declared before this one)")
"""The ``bus`` parameter of every CAN device."""


class CanDevice(Device):
    """A device on a station's ``can.bus``; see the module docstring."""

    tx: Sender
    """This device's place in the bus's per-scan transmit queue (set by ``link()``)."""

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Context):
        super().__init__(name, params, ctx)
        self.can: CanBus | None = None

    def link(self) -> None:
        self.can = self.resource("bus", CanBus)
        self.tx = self.can.sender(self.name)

"""``CanDevice``: the base of a device on a station's ``can.bus`` (``cia402.drive``, ``odrive.axis``, ``dbc.device``).

Contract: a subclass lists :data:`BUS_PARAM` in its ``PARAMS`` (the ``bus`` parameter, default
``can0``: the name of a ``can.bus`` device declared before it). ``link()`` resolves it with
:meth:`hilsplc.Component.resource` (a StationError naming the device and the parameter when it is
not a ``can.bus``) into :attr:`CanDevice.can`, and takes the device's place in the bus's per-scan
transmit queue, :attr:`CanDevice.tx` (a :class:`~hilsplc_can.Sender`: ``write()`` queues, the
bus's ``end_of_scan`` sends). A subclass that overrides ``link()`` calls ``super().link()``.

A subclass lists the CAN ids its node uses in ``claims()`` (see :class:`hilsplc.ports.Claim`), each made
with :meth:`CanDevice.id_claim`: ``hilsplc check`` then refuses a station where two devices of one bus
use one id (two drives with one node id, an ODrive whose command ids are a CANopen node's PDOs, two
DBC devices that send one message).
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from hilsplc import Context, Device, Param
from hilsplc.ports import Claim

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

    def id_claim(self, can_id: int, what: str, *, extended: bool = False, shared: str | None = None) -> Claim:
        """The claim of CAN id ``can_id`` on this device's bus (``what``: whose it is, "TPDO1 of CANopen node
        2"); ``shared``: a tag of ids shared by design among the devices that give it (see
        :class:`hilsplc.ports.Claim`)."""
        bus = self.params["bus"]
        text = f"CAN id 0x{can_id:08X}" if extended else f"CAN id 0x{can_id:03X}"
        return Claim(("can-id", bus, can_id, extended), f"{text} ({what}) on bus {bus}", shared)

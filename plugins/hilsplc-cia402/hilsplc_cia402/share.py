"""What the ``cia402.drive`` devices of one ``can.bus`` share: a canopen Network, the SYNC, hilsplc's heartbeat.

Contract
--------
* :func:`share_of` returns the one :class:`BusShare` of a configured ``hilsplc_can.CanBus``,
  creating it on first use (a weak mapping keyed by the bus object: one per bus, however many
  drives). Creating it builds a ``canopen.Network`` on the bus's python-can bus (canopen opens
  no bus and starts no notifier of its own: its ``listeners`` join the bus's notifier) and
  registers :meth:`BusShare.end_of_scan` once with ``CanBus.at_end_of_scan``.
* ``end_of_scan`` runs once per scan after every output device has written (the drives' RPDOs):
  it sends ONE SYNC (0x080) and counts it in ``syncs`` (a drive goes STALE when its TPDO is
  ``max_missed_syncs`` SYNCs old), then hilsplc's heartbeat (0x700 + ``MASTER_NODE_ID``,
  state OPERATIONAL) when ``heartbeat_interval`` has passed. The heartbeat is what the drives'
  consumer heartbeat (0x1016) watches: it is fed by the scan loop, so it stops when the loop
  stops (a SIGKILL, a hang).
* Between a drive's ``activate()`` and the first scan a python-can periodic task keeps the
  heartbeat going (:meth:`bridge_heartbeat`); the first ``end_of_scan`` stops it, and so does
  :meth:`stop_bridge` (a drive's ``safe()``).
"""
from __future__ import annotations

import time
import weakref
from typing import Any

import can
import canopen

from hilsplc import Status
from hilsplc_can import CanBus

from .cia402 import MASTER_NODE_ID, NMT_OPERATIONAL, SYNC_ID

_SHARES: weakref.WeakKeyDictionary[CanBus, BusShare] = weakref.WeakKeyDictionary()


def share_of(canbus: CanBus) -> BusShare:
    """The one :class:`BusShare` of ``canbus`` (configured), created on first use."""
    share = _SHARES.get(canbus)
    if share is None:
        share = _SHARES[canbus] = BusShare(canbus)
    return share


class BusShare:
    """One canopen Network, one SYNC per scan and hilsplc's heartbeat for a bus; see the module docstring."""

    def __init__(self, canbus: CanBus):
        assert canbus.bus is not None, "the can.bus is not configured"
        self.canbus = canbus
        self.network = canopen.Network(canbus.bus)
        for listener in self.network.listeners:
            canbus.add_listener(listener)
        self.syncs = 0
        self.heartbeat_interval: float | None = None
        self._last_heartbeat = float("-inf")
        self._sync = can.Message(arbitration_id=SYNC_ID, data=b"", is_extended_id=False)
        self._heartbeat = can.Message(arbitration_id=0x700 + MASTER_NODE_ID, data=bytes([NMT_OPERATIONAL]),
                                      is_extended_id=False)
        self._bridge: Any = None
        canbus.at_end_of_scan(self.end_of_scan)

    def want_heartbeat(self, interval: float) -> None:
        """Send hilsplc's heartbeat at least every ``interval`` seconds (the smallest asked wins)."""
        if self.heartbeat_interval is None or interval < self.heartbeat_interval:
            self.heartbeat_interval = interval

    def send_heartbeat(self) -> None:
        self._last_heartbeat = time.monotonic()
        self.canbus.send(self._heartbeat)

    def send_heartbeat_confirmed(self) -> str:
        """One heartbeat now, its send confirmed (:meth:`hilsplc_can.CanBus.send_confirmed`): "" or why not.
        A drive's ``activate()`` sends it after writing 0x1016, to arm the consumer heartbeat before the enable."""
        self._last_heartbeat = time.monotonic()
        return self.canbus.send_confirmed(self._heartbeat)

    def bridge_heartbeat(self) -> None:
        """Keep the heartbeat going from a periodic task until the first scan."""
        if self._bridge is None and self.heartbeat_interval is not None and self.canbus.bus is not None:
            self.send_heartbeat()
            try:
                self._bridge = self.canbus.bus.send_periodic(self._heartbeat, self.heartbeat_interval)
            except (can.CanError, OSError, NotImplementedError):
                self._bridge = None

    def stop_bridge(self) -> None:
        bridge, self._bridge = self._bridge, None
        if bridge is not None:
            try:
                bridge.stop()
            except (can.CanError, OSError):
                pass

    def end_of_scan(self, t: float) -> Status:
        """One SYNC, then the heartbeat when due; never raises (sends are the bus's counted warnings)."""
        if self._bridge is not None:
            self.stop_bridge()
        self.canbus.send(self._sync)
        self.syncs += 1
        if self.heartbeat_interval is not None and time.monotonic() - self._last_heartbeat >= self.heartbeat_interval:
            self.send_heartbeat()
        return Status.OK

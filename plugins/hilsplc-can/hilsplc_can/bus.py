"""``can.bus``: one CAN bus, opened once, shared by every CAN device of the station.

The station declares the bus once, before its users, and each CAN device names it in a
parameter (``bus: can0``); the device finds it with ``self.ctx.lookup(name)`` in ``link()``.
The bus is a shared resource (``SHARED_RESOURCE = True``): it has no signals of its own, it
is configured before its users and closed after them (the station order and the reverse
shutdown order guarantee it).

What users get (from ``configure()`` on):

* :attr:`CanBus.bus`, the python-can bus (any interface: ``socketcan`` on a rig, ``virtual``
  in-process, ``slcan`` over a pseudo-terminal, ...), and :attr:`CanBus.notifier`, the one
  python-can ``Notifier`` of the bus: add listeners with :meth:`CanBus.add_listener` (a
  canopen ``Network`` adds its ``listeners``);
* :meth:`CanBus.send`, which never raises on the scan path: a failed send is a counted
  warning (``bus_error``) of the bus, and after ``max_send_errors`` in a row the bus reports
  FAULT from its ``end_of_scan``;
* :meth:`CanBus.at_end_of_scan`: register a callable run in the bus's ``end_of_scan``, once per
  scan after every output device has written, in registration order (a CANopen SYNC after
  the drives' target writes).

Errors: a bus that cannot be opened is a ``DeviceError`` naming the interface and channel;
error frames received are counted warnings (``error_frame``); the notifier thread's own
exception (an adapter unplugged: python-can's read fails within its receive timeout) makes
``end_of_scan`` return FAULT with its reason, naming the interface and channel (the port).

slcan adapters (``interface: slcan``, :mod:`hilsplc_can.slcan`): the bus asks the adapter for its
status flags every ``status_poll`` seconds from the notifier's thread (null: never), never from
the scan thread. Each flag set in a reply is a counted warning named after it (``bus_error``,
``error_passive``, ``data_overrun``, ``error_warning``, ``arbitration_lost``, ``rx_fifo_full``,
``tx_fifo_full``), a frame the adapter refuses (BEL) a warning ``frame_refused``. ``end_of_scan``
returns FAULT, with a reason naming the port and the flags, when ``max_bus_error_polls`` replies
in a row had bus error or error passive set (bus-off: LAWICEL has no flag of its own for it), or
when ``max_send_errors`` commands in a row were refused. These checks are the bus's first
end-of-scan action (registered by ``configure``); they only read what the notifier's thread
recorded. A sustained condition is thus a FAULT at most ``max_bus_error_polls`` x
(``status_poll`` + 0.1 s) after it began, plus one scan.
"""
from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import can

from hilsplc import Context, Device, DeviceError, Param, Status

if TYPE_CHECKING:
    from .slcan import AdapterStatus

log = logging.getLogger("hilsplc.can_bus")


class CanBus(Device):
    """A CAN bus (any python-can interface), shared by the station's CAN devices."""

    TYPE = "can.bus"
    SHARED_RESOURCE = True
    SAFE_TIMEOUT = 2.0
    PARAMS = (
        Param("interface", "str", doc="python-can interface: socketcan, virtual, slcan, pcan, kvaser, ..."),
        Param("channel", "str", doc="the channel: can0, a virtual channel name, the slcan adapter's serial port"),
        Param("bitrate", "int", default=None, nullable=True, minimum=10_000, maximum=1_000_000,
              doc="bit rate [bit/s] (null: the interface's, e.g. socketcan's own setting)"),
        Param("options", "mapping", default={},
              doc="more keyword arguments of can.Bus, e.g. {sleep_after_open: 0} for slcan"),
        Param("max_send_errors", "int", default=5, minimum=1,
              doc="consecutive failed sends (or, on slcan, frames refused by the adapter) after which the bus "
                  "reports FAULT"),
        Param("status_poll", "float", default=0.2, unit="s", nullable=True, minimum=0.01, maximum=60.0,
              doc="slcan only: ask the adapter for its status flags this often (null: never)"),
        Param("max_bus_error_polls", "int", default=3, minimum=1,
              doc="slcan only: consecutive status replies with bus error or error passive after which the bus "
                  "reports FAULT"),
    )

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Context):
        super().__init__(name, params, ctx)
        self.bus: can.BusABC | None = None
        self.notifier: can.Notifier | None = None
        self._end_actions: list[Callable[[float], int]] = []
        self._send_errors = 0
        self._notifier_error: BaseException | None = None
        self._lock = threading.Lock()
        self.frames_sent = 0
        self.error_frames = 0
        self.adapter_status: AdapterStatus | None = None

    # ---- lifecycle -------------------------------------------------------------------------
    def configure(self) -> None:
        p = self.params
        kwargs: dict[str, Any] = dict(p["options"])
        if p["bitrate"] is not None:
            kwargs["bitrate"] = p["bitrate"]
        try:
            if p["interface"] == "slcan":
                from .slcan import AdapterStatus, StatusSlcanBus  # pyserial and python-can's slcan: only when used
                self.adapter_status = AdapterStatus(p["channel"], self.warn)
                self.bus = StatusSlcanBus(p["channel"], status=self.adapter_status, status_poll=p["status_poll"],
                                          **kwargs)
            else:
                self.bus = can.Bus(interface=p["interface"], channel=p["channel"], **kwargs)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise DeviceError(self.name, f"cannot open CAN interface {p['interface']!r} channel "
                                         f"{p['channel']!r}: {type(exc).__name__}: {exc}") from None
        if self._check_adapter not in self._end_actions:
            self.at_end_of_scan(self._check_adapter)
        self.notifier = can.Notifier(self.bus, [self._watch], timeout=0.1)
        self.notifier.add_listener(_ErrorCatcher(self))

    def close(self) -> None:
        if self.notifier is not None:
            try:
                self.notifier.stop(timeout=1.0)
            finally:
                self.notifier = None
        if self.bus is not None:
            try:
                self.bus.shutdown()
            except (can.CanError, OSError) as exc:  # an unplugged adapter: nothing left to close
                log.warning("can.bus %r: shutting the interface down failed: %s", self.name, exc)
            finally:
                self.bus = None

    def info(self) -> Mapping[str, Any]:
        p = self.params
        return {"interface": p["interface"], "channel": p["channel"], "bitrate": p["bitrate"],
                "frames_sent": self.frames_sent, "error_frames": self.error_frames,
                "end_of_scan_actions": len([a for a in self._end_actions if a != self._check_adapter]),  # users'
                **self._status_info()}

    def _status_info(self) -> dict[str, Any]:
        st = self.adapter_status
        if st is None:
            return {}
        return {"status_polls": st.polls, "status_replies": st.replies, "status_flags": st.flags,
                "frames_refused": st.refused}

    def _check_adapter(self, t: float) -> int:
        """The bus's first end-of-scan action: FAULT for a failed adapter or, on slcan, its reported state."""
        exc = self._notifier_error
        if exc is not None:
            cause = f" ({type(exc.__cause__).__name__}: {exc.__cause__})" if exc.__cause__ is not None else ""
            self.fault_reason = (f"the CAN adapter failed ({self.params['interface']} {self.params['channel']!r}): "
                                 f"{type(exc).__name__}: {exc}{cause}")
            return Status.FAULT
        st = self.adapter_status
        if st is not None:
            reason = st.fault_reason(self.params["max_bus_error_polls"], self.params["max_send_errors"])
            if reason is not None:
                self.fault_reason = reason
                return Status.FAULT
        return Status.OK

    # ---- what users get ------------------------------------------------------------------------
    def add_listener(self, listener: Callable[[can.Message], object] | can.Listener) -> None:
        """Call ``listener`` (in the notifier's thread) for every frame received."""
        if self.notifier is None:
            raise DeviceError(self.name, "add_listener() before configure()")
        self.notifier.add_listener(listener)  # type: ignore[arg-type]  # python-can accepts callables

    def remove_listener(self, listener: Callable[[can.Message], object] | can.Listener) -> None:
        if self.notifier is not None:
            try:
                self.notifier.remove_listener(listener)  # type: ignore[arg-type]
            except ValueError:
                pass

    def send(self, msg: can.Message, timeout: float = 0.005) -> bool:
        """Send ``msg`` with a short timeout; True when sent. Never raises: a failure is a warning."""
        bus = self.bus
        if bus is None:
            return False
        try:
            bus.send(msg, timeout=timeout)
        except (can.CanError, OSError) as exc:
            self._send_errors += 1
            self.warn("bus_error", f"send of 0x{msg.arbitration_id:X} failed: {exc}")
            return False
        self._send_errors = 0
        self.frames_sent += 1
        return True

    def at_end_of_scan(self, action: Callable[[float], int]) -> None:
        """Run ``action(t)`` in this bus's ``end_of_scan``, after every output has written."""
        self._end_actions.append(action)

    # ---- per scan --------------------------------------------------------------------------
    def end_of_scan(self, t: float) -> int:
        for action in self._end_actions:
            st = action(t)
            if st:
                return st
        if self._notifier_error is not None:
            self.fault_reason = f"the CAN adapter failed: {type(self._notifier_error).__name__}: {self._notifier_error}"
            return Status.FAULT
        if self._send_errors >= self.params["max_send_errors"]:
            self.fault_reason = f"{self._send_errors} consecutive sends failed (bus off or adapter gone?)"
            return Status.FAULT
        return Status.OK

    def _watch(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            self.error_frames += 1
            self.warn("error_frame", str(msg))


class _ErrorCatcher(can.Listener):
    """Records the notifier thread's exception (an unplugged adapter) for the bus's end_of_scan."""

    def __init__(self, owner: CanBus):
        self.owner = owner

    def on_message_received(self, msg: can.Message) -> None:
        pass

    def on_error(self, exc: Exception) -> None:
        self.owner._notifier_error = exc

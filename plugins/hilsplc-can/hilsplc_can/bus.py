"""``can.bus``: one CAN bus, opened once, shared by every CAN device of the station.

The station declares the bus once, before its users, and each CAN device names it in a
parameter (``bus: can0``); the device finds it with ``self.resource("bus", CanBus)`` in ``link()``
(:class:`hilsplc_can.CanDevice` does both: the parameter and the lookup).
The bus is a shared resource (``SHARED_RESOURCE = True``): it has no signals of its own, it
is configured before its users and closed after them (the station order and the reverse
shutdown order guarantee it).

What users get (from ``configure()`` on):

* :attr:`CanBus.bus`, the python-can bus (any interface: ``socketcan`` on a rig, ``virtual``
  in-process, ``slcan`` over a pseudo-terminal, ...), and :attr:`CanBus.notifier`, the one
  python-can ``Notifier`` of the bus: add listeners with :meth:`CanBus.add_listener` (a
  canopen ``Network`` adds its ``listeners``);
* the per-scan transmit queue, the output image of a PLC: a device gets its :class:`Sender`
  once (:meth:`CanBus.sender`, in ``link()``), and its ``write()`` packs its preallocated
  message(s) in place and ``sender.queue(msg)`` (no allocation, no I/O: about a microsecond).
  The bus's ``end_of_scan`` sends every frame queued in the scan, in queue order, then runs the
  end-of-scan actions (so a CANopen SYNC follows every drive's RPDO of the same scan). A
  message object is sent as it is at the end of the scan: queue it once per scan and do not
  change it before then. Frames queued in a scan that never reaches its end of scan (the run
  faulted in the output phase) are discarded by the bus's ``safe()``, never sent after a stop;
* :meth:`CanBus.send`, sending at once, for everything off the scan path (``safe()``,
  ``safe_open()``, configure and activate traffic, the end-of-scan actions themselves);
* :meth:`CanBus.send_confirmed`, for safe outputs: sends at once and returns only when the send's
  result is known: "" when the frame was sent, else why not. "Sent" is what the interface can
  confirm: on slcan the adapter acknowledged the frame (``z``/``Z``, not BEL; waited for at most
  :data:`CONFIRM_WAIT`), on any other interface python-can's ``send`` returned without error (a
  CAN frame is acknowledged on the bus by its receivers: the controller retries until it is, and
  an unacknowledged one ends in error passive, the bus's ``error_frame``/``bus_error``). A device
  whose safe frame was not confirmed raises :class:`hilsplc.NotConfirmedError` from its ``on_safe``;
* every send, queued or not, has the timeout :attr:`CanBus.send_timeout`: two scan periods, at
  least 20 ms, at most 50 ms. A frame that cannot go out within that has failed; a shorter stall
  has not: on a loaded host the process can be preempted for milliseconds (on slcan the write
  is hilsplc's own, :meth:`hilsplc_can.slcan.StatusSlcanBus._write`: a line the adapter cannot
  take at all fails at once, and no written line is ever reported as failed). A scan that waits
  that long is an overrun anyway, counted by the executive;
* failures: neither path raises. A failed send is a counted warning (``bus_error``) of the bus,
  and after ``max_send_errors`` failed sends in a row (either path) the bus reports FAULT from its
  ``end_of_scan``. ``send`` returns False; a failed queued frame adds one to its sender's
  :attr:`Sender.failed` and sets :attr:`Sender.last_failure` (the frame's id and the error),
  which the device reads in its next ``write()`` (the CAN devices count it as their own
  ``send_failed`` warning: the device whose output was lost is named too);
* :meth:`CanBus.at_end_of_scan`: register a callable run in the bus's ``end_of_scan``, once per
  scan after every queued frame is sent, in registration order (a CANopen SYNC after the
  drives' target writes).

One owner: ``configure`` takes the channel before it opens anything (:func:`hilsplc.ports.lock_channel`:
an slcan adapter's port by its resolved path, with a lock file and a flock of the tty; a socketcan or
other channel by a lock file; a ``virtual`` channel within the process), and ``close`` gives it back. A
channel held by another process (a second run on a running rig) is a
:class:`hilsplc.ports.PortBusyError` naming it and the holder's pid and command line: the adapter is
never touched, so the run that holds it does not notice. :meth:`CanBus.claims` makes ``hilsplc check``
refuse two buses on one channel, or an slcan adapter on a serial device's port.

Errors: a bus that cannot be opened is a ``DeviceError`` naming the interface and channel;
error frames received are counted warnings (``error_frame``); the notifier thread's own
exception (an adapter unplugged: python-can's read fails within its receive timeout) makes
``end_of_scan`` return FAULT with its reason, naming the interface and channel (the port).

slcan adapters (``interface: slcan``, :mod:`hilsplc_can.slcan`): the bus asks the adapter for its
status flags every ``status_poll`` seconds from the notifier's thread (null: never), never from
the scan thread. Each flag set in a reply is a counted warning named after it (``bus_error``,
``error_passive``, ``data_overrun``, ``error_warning``, ``arbitration_lost``, ``rx_fifo_full``,
``tx_fifo_full``), a frame the adapter refuses (BEL) a warning ``frame_refused``, and every line from
the adapter that is no valid LAWICEL line (a garbled frame, non-ASCII bytes, an unknown letter) a
warning ``malformed_frame`` showing the line (escaped): never an exception, the run goes on. ``end_of_scan``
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
from typing import TYPE_CHECKING, Any, cast

import can

from hilsplc import Context, Device, DeviceError, Param, Status
from hilsplc.ports import Claim, PortLock, channel_key, lock_channel

if TYPE_CHECKING:
    from .slcan import AdapterStatus, StatusSlcanBus

log = logging.getLogger("hilsplc.can_bus")

CONFIRM_WAIT = 0.5
"""Seconds :meth:`CanBus.send_confirmed` waits for an slcan adapter's acknowledgement of one frame
(off the scan path: a loaded host answers within milliseconds; an adapter that is gone never does)."""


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
        self._end_actions: list[Callable[[float], Status]] = []
        self._tx_msgs: list[can.Message] = []   # the transmit queue: slots reused scan after scan
        self._tx_from: list[Sender] = []
        self._tx_n = 0
        self.send_timeout = min(max(2.0 * ctx.period, 0.02), 0.05)
        """Timeout [s] of each send: two scan periods, at least 20 ms, at most 50 ms (module docstring)."""
        self.frames_discarded = 0
        self._send_errors = 0
        self._notifier_error: BaseException | None = None
        self._lock = threading.Lock()
        self.frames_sent = 0
        self.error_frames = 0
        self.adapter_status: AdapterStatus | None = None
        self._port_lock: PortLock | None = None
        self._malformed_reported = 0

    # ---- lifecycle -------------------------------------------------------------------------
    def on_configure(self) -> None:
        p = self.params
        kwargs: dict[str, Any] = dict(p["options"])
        if p["bitrate"] is not None:
            kwargs["bitrate"] = p["bitrate"]
        if self._port_lock is None:  # before anything is opened: a port another run holds is never touched
            self._port_lock = lock_channel(p["interface"], p["channel"], self.name)
        try:
            if p["interface"] == "slcan":
                from .slcan import AdapterStatus, StatusSlcanBus  # pyserial and python-can's slcan: only when used
                self.adapter_status = AdapterStatus(p["channel"], self.warn)
                self.bus = StatusSlcanBus(p["channel"], status=self.adapter_status, status_poll=p["status_poll"],
                                          **kwargs)
            else:
                self.bus = can.Bus(interface=p["interface"], channel=p["channel"], **kwargs)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            self._release_port()
            raise DeviceError(self.name, f"cannot open CAN interface {p['interface']!r} channel "
                                         f"{p['channel']!r}: {type(exc).__name__}: {exc}") from None
        if self._check_adapter not in self._end_actions:
            self.at_end_of_scan(self._check_adapter)
        self.notifier = can.Notifier(self.bus, [self._watch], timeout=0.1)
        self.notifier.add_listener(_ErrorCatcher(self))

    def on_close(self) -> None:
        if self.notifier is not None:
            try:
                self.notifier.stop(timeout=1.0)
            finally:
                self.notifier = None
        if self.adapter_status is not None and self.adapter_status.malformed != self._malformed_reported:
            self._report_malformed(self.adapter_status)  # those since the last end of scan
        if self.bus is not None:
            try:
                self.bus.shutdown()
            except (can.CanError, OSError) as exc:  # an unplugged adapter: nothing left to close
                log.warning("can.bus %r: shutting the interface down failed: %s", self.name, exc)
            finally:
                self.bus = None
        self._release_port()

    def _release_port(self) -> None:
        lock, self._port_lock = self._port_lock, None
        if lock is not None:
            lock.release()

    def claims(self) -> list[Claim]:
        """The channel (slcan: the adapter's resolved port, which no serial device may use too)."""
        p = self.params
        key = channel_key(p["interface"], p["channel"])
        what = (f"the slcan adapter's port {p['channel']}" if p["interface"] == "slcan"
                else f"CAN channel {p['channel']!r} ({p['interface']})")
        return [Claim(("port", key) if p["interface"] == "slcan" else ("can-channel", key), what)]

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
                "frames_refused": st.refused, "malformed_lines": st.malformed}

    def _check_adapter(self, t: float) -> Status:
        """The bus's first end-of-scan action: FAULT for a failed adapter or, on slcan, its reported state."""
        exc = self._notifier_error
        if exc is not None:
            cause = f" ({type(exc.__cause__).__name__}: {exc.__cause__})" if exc.__cause__ is not None else ""
            self.fault_reason = (f"the CAN adapter failed ({self.params['interface']} {self.params['channel']!r}): "
                                 f"{type(exc).__name__}: {exc}{cause}")
            return Status.FAULT
        st = self.adapter_status
        if st is not None:
            if st.malformed != self._malformed_reported:
                self._report_malformed(st)
            reason = st.fault_reason(self.params["max_bus_error_polls"], self.params["max_send_errors"])
            if reason is not None:
                self.fault_reason = reason
                return Status.FAULT
        return Status.OK

    def _report_malformed(self, st: AdapterStatus) -> None:
        """Each malformed line since the last report: one ``malformed_frame`` warning (the scan thread's)."""
        n = st.malformed
        for _ in range(n - self._malformed_reported):
            self.warn("malformed_frame", st.last_malformed)
        self._malformed_reported = n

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

    def send(self, msg: can.Message, timeout: float | None = None) -> bool:
        """Send ``msg`` now (``timeout`` [s], default :attr:`send_timeout`); True when sent. Never raises:
        a failure is a warning."""
        return not self._transmit(msg, self.send_timeout if timeout is None else timeout)

    def send_confirmed(self, msg: can.Message, timeout: float | None = None) -> str:
        """Send ``msg`` now and wait until its result is known (module docstring): "" when it was sent and,
        on slcan, acknowledged by the adapter; else why not, naming the frame and the interface. Never raises;
        for ``on_safe()`` and other steps off the scan path (on slcan it waits up to :data:`CONFIRM_WAIT`)."""
        bus = self.bus
        if self.adapter_status is None or bus is None:  # not slcan (or not open): the send's own result
            why = self._transmit(msg, self.send_timeout if timeout is None else timeout)
            return f"{why} ({self._where()})" if why else ""
        try:
            slcan = cast("StatusSlcanBus", bus)  # adapter_status is set for slcan only
            why = slcan.send_confirmed(msg, self.send_timeout if timeout is None else timeout, CONFIRM_WAIT)
        except (can.CanError, OSError) as exc:
            self._send_errors += 1
            why = f"send of 0x{msg.arbitration_id:X} failed: {exc}"
            self.warn("bus_error", why)
            return why
        if why:
            self._send_errors += 1
            return f"0x{msg.arbitration_id:X} not confirmed: {why}"
        self._send_errors = 0
        self.frames_sent += 1
        return ""

    def _where(self) -> str:
        return f"can.bus {self.name!r}: {self.params['interface']} {self.params['channel']!r}"

    def _transmit(self, msg: can.Message, timeout: float) -> str:
        """Send ``msg``; "" when sent, else what failed (counted as a ``bus_error`` warning)."""
        bus = self.bus
        if bus is None:
            return f"0x{msg.arbitration_id:X} not sent: the bus {self.name!r} is not open"
        try:
            bus.send(msg, timeout=timeout)
        except (can.CanError, OSError) as exc:
            self._send_errors += 1
            why = f"send of 0x{msg.arbitration_id:X} failed: {exc}"
            self.warn("bus_error", why)
            return why
        self._send_errors = 0
        self.frames_sent += 1
        return ""

    def sender(self, owner: str) -> Sender:
        """The transmit-queue handle of device ``owner`` (get it once, in ``link()``)."""
        return Sender(self, owner)

    def queue(self, msg: can.Message, sender: Sender) -> None:
        """Queue ``msg`` for this scan's ``end_of_scan`` (devices call ``sender.queue(msg)``)."""
        n = self._tx_n
        if n < len(self._tx_msgs):
            self._tx_msgs[n] = msg
            self._tx_from[n] = sender
        else:
            self._tx_msgs.append(msg)
            self._tx_from.append(sender)
        self._tx_n = n + 1

    @property
    def queued(self) -> list[can.Message]:
        """The frames queued so far in this scan, in order."""
        return self._tx_msgs[:self._tx_n]

    def flush(self) -> int:
        """Send every queued frame in order, each with :attr:`send_timeout`; the number that failed."""
        timeout = self.send_timeout
        n, self._tx_n = self._tx_n, 0
        msgs, senders = self._tx_msgs, self._tx_from
        failed = 0
        for k in range(n):
            why = self._transmit(msgs[k], timeout)
            if why:
                failed += 1
                sender = senders[k]
                sender.failed += 1
                sender.last_failure = why
        return failed

    def on_safe(self) -> None:
        """Discard the frames of a scan that never reached its end (they must not follow a stop)."""
        if self._tx_n:
            log.info("can.bus %r: %d frame(s) queued in the last scan discarded (it did not reach its end)",
                     self.name, self._tx_n)
            self.frames_discarded += self._tx_n
            self._tx_n = 0

    def at_end_of_scan(self, action: Callable[[float], Status]) -> None:
        """Run ``action(t)`` in this bus's ``end_of_scan``, after every output has written."""
        self._end_actions.append(action)

    # ---- per scan --------------------------------------------------------------------------
    def end_of_scan(self, t: float) -> Status:
        """Send the queued frames, run the end-of-scan actions, report a failed adapter or too many failed sends."""
        if self._tx_n:
            self.flush()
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


class Sender:
    """One device's handle on its bus's per-scan transmit queue (:meth:`CanBus.sender`).

    ``queue(msg)`` queues a frame for the bus's ``end_of_scan``; ``failed`` counts this device's
    queued frames whose send failed, ``last_failure`` says which and why (the bus counted each as
    its ``bus_error`` warning too). In its ``write()`` the device checks
    ``if tx.failed != tx.reported: tx.report(self)``: each failure since the last report becomes
    one ``send_failed`` warning of the device.
    """

    __slots__ = ("bus", "owner", "failed", "reported", "last_failure")

    def __init__(self, bus: CanBus, owner: str):
        self.bus = bus
        self.owner = owner
        self.failed = 0
        self.reported = 0
        self.last_failure = ""

    def queue(self, msg: can.Message) -> None:
        """Send ``msg`` at the end of this scan (as it is then), after the frames queued before it."""
        self.bus.queue(msg, self)

    def report(self, device: Device) -> None:
        """Count each failure since the last report as one ``send_failed`` warning of ``device``."""
        for _ in range(self.failed - self.reported):
            device.warn("send_failed", self.last_failure)
        self.reported = self.failed


class _ErrorCatcher(can.Listener):
    """Records the notifier thread's exception (an unplugged adapter) for the bus's end_of_scan."""

    def __init__(self, owner: CanBus):
        self.owner = owner

    def on_message_received(self, msg: can.Message) -> None:
        pass

    def on_error(self, exc: Exception) -> None:
        self.owner._notifier_error = exc

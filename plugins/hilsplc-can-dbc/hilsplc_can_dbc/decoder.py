"""The receive path of a ``dbc.device``: CAN frames -> the newest decoded value of each input port.

:class:`RxDecoder` is a python-can listener (it runs in the bus's Notifier thread). For a frame
of a received message (its id, and standard/extended as the DBC says) it checks the length
against the DBC (a wrong DLC is counted in ``bad_dlc`` and dropped), decodes it with cantools
(scaling, multiplexing: a multiplexed frame updates only the signals of its multiplexer value),
and for each input port the frame carries stores the value in the port's unit (DBC value x factor +
offset, both resolved at build time) with the
``time.monotonic()`` of its arrival. A value outside its DBC range is stored but counted in
``out_of_range``; a frame cantools cannot decode, or a non-finite value, is counted in ``corrupt``
and stores nothing. Other frames (other ids, remote and error frames) are ignored.

It never raises and never blocks. It only writes its own lists and counters (one writer, the
Notifier thread); the device's ``read`` turns counter changes into warnings on the scan thread.
"""
from __future__ import annotations

import math
import time
from collections.abc import Sequence

import can

from .dbc import RxMessage


class RxDecoder:
    """Newest values of the input ports ``ports`` (in that order), fed with frames."""

    def __init__(self, rx: Sequence[RxMessage], ports: Sequence[str]):
        index = {p: k for k, p in enumerate(ports)}
        self.values = [0.0] * len(ports)
        self.stamps = [-math.inf] * len(ports)
        """``time.monotonic()`` of each port's newest value (-inf: none yet)."""
        self.frames = 0
        self.bad_dlc = 0
        self.out_of_range = 0
        self.corrupt = 0
        self.last_problem = ""
        self.seen: set[int] = set()
        """Ids of the received messages that arrived at least once (decodable or not)."""
        # (id, extended) -> (message, length, [(signal name, port index, factor, offset, lo, hi)])
        self._table = {
            (r.message.frame_id, r.message.is_extended_frame): (
                r.message, r.message.length,
                tuple((p.signal.name, index[p.port], p.to_port, p.port_offset, p.lo, p.hi) for p in r.inputs))
            for r in rx}

    def __call__(self, msg: can.Message) -> None:
        self.feed(msg.arbitration_id, msg.is_extended_id, msg.data, msg.is_error_frame or msg.is_remote_frame)

    def feed(self, frame_id: int, extended: bool, data: bytes | bytearray, ignore: bool = False) -> None:
        """Take one frame (see the module docstring); ``ignore`` for remote and error frames."""
        entry = self._table.get((frame_id, extended))
        if entry is None or ignore:
            return
        message, length, sigs = entry
        self.frames += 1
        self.seen.add(frame_id)
        if len(data) != length:
            self.bad_dlc += 1
            self.last_problem = message.name
            return
        try:
            decoded = message.decode(bytes(data), decode_choices=False, scaling=True)
        except Exception:  # cantools raises DecodeError, KeyError (unknown multiplexer value), ValueError
            self.corrupt += 1
            self.last_problem = message.name
            return
        now = time.monotonic()
        values = self.values
        stamps = self.stamps
        for name, k, factor, offset, lo, hi in sigs:
            v = decoded.get(name)  # type: ignore[union-attr]  # decode() of a plain message gives a dict
            if v is None:
                continue  # another multiplexer value
            if not isinstance(v, int | float) or not math.isfinite(v):
                self.corrupt += 1
                self.last_problem = message.name
                continue
            if v < lo or v > hi:
                self.out_of_range += 1
                self.last_problem = f"{message.name}.{name}"
            values[k] = v * factor + offset
            stamps[k] = now

"""python-can's ``slcan`` bus, made to report the adapter's status flags and refusals to ``can.bus``.

python-can 4.6's ``slcanBus`` discards every line from the adapter that is not a frame, so the
LAWICEL status flags (the ``F`` command's ``Fxx`` reply) and a refused command (BEL) never reach
its user. :class:`StatusSlcanBus` is that bus with two additions, both in the thread that
receives (the bus's one ``Notifier``), never in the scan thread:

* every ``status_poll`` seconds (None: never) it writes ``F`` to the adapter; the poll happens
  when the receiving thread next reads, so at most once per ``status_poll`` and at least every
  ``status_poll`` plus the notifier's receive timeout (0.1 s) while the thread runs;
* it reads the adapter's lines itself (:meth:`StatusSlcanBus._read_raw`: whole lines, ended by CR or
  BEL) and hands each to :func:`take_line`, which never raises: an ``Fxx`` line, a BEL and the
  ``z``/``Z``/CR acknowledgements go to :class:`AdapterStatus`; a frame line is parsed strictly by
  :func:`parse_frame` (hex digits only, the id in range, the DLC and the data length agreeing, an
  optional 4-digit timestamp); every other line (a garbled frame such as ``t18211``, bytes that are
  not ASCII, an unknown command letter, a line longer than :data:`MAX_LINE` bytes without a
  terminator) is **malformed**: counted, never an exception. python-can's own parser raises
  ``ValueError`` on a garbled frame, which stops the notifier and so the run.
* it pairs every answer with the command it answers (the adapter answers each command once, in
  order: ``z``/``Z``/CR, ``Fxx``, or BEL), so that :meth:`StatusSlcanBus.send_confirmed` knows
  whether *its* frame was accepted (``z``/``Z``) or refused (BEL): what ``can.bus`` uses for the safe
  outputs (:meth:`hilsplc_can.CanBus.send_confirmed`). An answer of another kind than the oldest
  command waiting (a lost answer) skips the commands before the one it answers: theirs never came.

Writes are serialized by a lock (the scan thread's :meth:`StatusSlcanBus.send` and the poll's
two bytes), and never block past their timeout (:meth:`StatusSlcanBus._write`): python-can's
own write goes through pyserial, which reports a line it did write as a write timeout when the
thread was descheduled for longer than the timeout (it checks the clock after ``os.write``), and
then drains the output with ``tcdrain`` (no timeout at all).
:meth:`StatusSlcanBus.shutdown` closes the serial port even when the adapter is gone
(python-can's own leaves it open when its ``C`` fails).

:class:`AdapterStatus` keeps what was reported (written by the receiving thread, read by the
scan thread; plain ints) and says when it is a fault: :meth:`AdapterStatus.fault_reason`.
An adapter that has never answered ``F`` after :data:`UNANSWERED_POLLS` polls is not polled any
more (one warning ``status_unanswered``): some firmwares do not implement it; until one ``F`` reply
has come, a BEL is taken for the refusal of a poll, not of a frame. Malformed lines are counted in
:attr:`AdapterStatus.malformed` (with the last one, shown as escaped ASCII, in
:attr:`AdapterStatus.last_malformed`) by the receiving thread; the bus turns them into its
``malformed_frame`` warnings in its ``end_of_scan`` (the scan thread), and at close.
"""
from __future__ import annotations

import collections
import os
import select
import threading
import time
from collections.abc import Callable
from typing import Any

import can
from can.exceptions import error_check
from can.interfaces.slcan import slcanBus
from can.util import CAN_FD_DLC

from .slcan_emulator import STATUS_BITS

MAX_LINE = 256
"""Bytes without a CR or BEL after which the adapter's input is dropped as one malformed line (the longest
LAWICEL line, a CAN FD frame with 64 data bytes and a timestamp, has 143)."""
HEX = frozenset(b"0123456789ABCDEFabcdef")
FRAME_KINDS = {ord("t"): (3, False, False, False, False), ord("T"): (8, True, False, False, False),
               ord("r"): (3, False, True, False, False), ord("R"): (8, True, True, False, False),
               ord("d"): (3, False, False, True, False), ord("D"): (8, True, False, True, False),
               ord("b"): (3, False, False, True, True), ord("B"): (8, True, False, True, True)}
"""Frame line letter -> (id digits, extended, remote, FD, bit rate switch)."""
REPLIES = frozenset(b"VvN")
"""Letters of the adapter's replies that carry no frame and no status (version, serial number): ignored."""
BUS_ERROR_FLAGS = 0x80 | 0x20
"""Flags that make a sustained bus-error condition (bus error, error passive): LAWICEL has no bus-off bit."""
UNANSWERED_POLLS = 5
"""Polls without any ``F`` reply after which an adapter that never answered one is not polled any more."""


def flag_names(flags: int) -> list[str]:
    """The names (:data:`~hilsplc_can.slcan_emulator.STATUS_BITS`) of the bits set in ``flags``."""
    return [name for bit, name in STATUS_BITS.items() if flags & bit]


class AdapterStatus:
    """What an slcan adapter reported; ``warn(kind, detail)`` is called for each flag and refusal."""

    def __init__(self, port: str, warn: Callable[[str, str], None]):
        self.port = port
        self._warn = warn
        self.flags = 0                  # the last F reply
        self.replies = 0                # F replies so far
        self.polls = 0                  # F requests so far
        self.error_polls_in_row = 0     # consecutive F replies with a BUS_ERROR_FLAGS bit
        self.refused = 0                # BELs so far
        self.refused_in_row = 0         # BELs since the last acknowledgement
        self.polls_refused = 0          # BELs taken for the refusal of an F poll (no F reply yet)
        self.gave_up = False
        self.malformed = 0              # malformed lines so far
        self.last_malformed = ""        # the last one, for the warning

    def on_flags(self, flags: int) -> None:
        self.flags = flags
        self.replies += 1
        self.error_polls_in_row = self.error_polls_in_row + 1 if flags & BUS_ERROR_FLAGS else 0
        if flags:
            detail = f"slcan adapter on {self.port}: status flags 0x{flags:02X}"
            for name in flag_names(flags):
                self._warn(name, detail)

    def on_refused(self) -> None:
        if self.replies == 0 and self.polls > self.polls_refused:
            self.polls_refused += 1     # an adapter without F refusing a poll, not a frame
            return
        self.refused += 1
        self.refused_in_row += 1
        self._warn("frame_refused", f"slcan adapter on {self.port} refused a command (BEL)")

    def on_accepted(self) -> None:
        self.refused_in_row = 0

    def on_malformed(self, line: bytes, why: str) -> None:
        """A line that is no valid LAWICEL line (``why``): counted, shown safely (escaped ASCII, cut)."""
        cut = "..." if len(line) > 40 else ""  # a bytes repr is printable ASCII whatever the bytes
        self.last_malformed = f"slcan adapter on {self.port}: malformed line {bytes(line[:40])!r}{cut}: {why}"
        self.malformed += 1

    def should_poll(self) -> bool:
        """False once an adapter that never answered ``F`` has had :data:`UNANSWERED_POLLS` polls."""
        if not self.gave_up and self.replies == 0 and self.polls >= UNANSWERED_POLLS:
            self.gave_up = True
            self._warn("status_unanswered", f"slcan adapter on {self.port} never answered F: status not polled")
        return not self.gave_up

    def fault_reason(self, max_error_polls: int, max_refused: int) -> str | None:
        """Why the bus is in FAULT now (sustained bus errors, frames refused), or None."""
        if self.error_polls_in_row >= max_error_polls:
            names = ", ".join(flag_names(self.flags))
            return (f"the slcan adapter on {self.port} reports {names} (status 0x{self.flags:02X}) in "
                    f"{self.error_polls_in_row} status polls in a row: bus off or no other node on the bus?")
        if self.refused_in_row >= max_refused:
            return (f"the slcan adapter on {self.port} refused {self.refused_in_row} commands in a row (BEL): "
                    "its transmit path is failing")
        return None


class Answer:
    """What the adapter answered to one command sent with :meth:`StatusSlcanBus.send_confirmed`."""

    __slots__ = ("kind", "accepted", "done")

    def __init__(self, kind: str):
        self.kind = kind                # the command's first character: t, T, r, R, ...
        self.accepted: bool | None = None
        self.done = threading.Event()

    def settle(self, accepted: bool | None) -> None:
        """``True``: acknowledged; ``False``: refused (BEL); ``None``: its answer never came (skipped)."""
        self.accepted = accepted
        self.done.set()


def _answers(kind: str, answer: str) -> bool:
    """Whether ``answer`` (an answer line's first character) is the one a command of ``kind`` gets."""
    if kind in "tr":
        return answer == "z"
    if kind in "TR":
        return answer == "Z"
    if kind in "FVN":
        return answer == kind
    return answer == "\r"


def _hex(data: bytes) -> bool:
    return all(ch in HEX for ch in data)


def parse_frame(line: bytes) -> can.Message | str:
    """The frame of one adapter line (``t``/``T``/``r``/``R``/``d``/``D``/``b``/``B``, its terminator removed):
    a ``can.Message``, or why the line is malformed (a str). Never raises."""
    spec = FRAME_KINDS.get(line[0]) if line else None
    if spec is None:
        return "not a frame"
    n, extended, remote, fd, brs = spec
    if len(line) < 2 + n:
        return f"too short for a frame ({len(line)} characters)"
    head = line[1:2 + n]
    if not _hex(head):
        return "the id or the DLC is not hexadecimal"
    can_id = int(head[:n], 16)
    if can_id > (0x1FFFFFFF if extended else 0x7FF):
        return f"id 0x{can_id:X} out of range"
    dlc = int(head[n:], 16)
    if not fd and dlc > 8:
        return f"DLC {dlc} over 8"
    size = CAN_FD_DLC[dlc] if fd else dlc
    data = b""
    rest = line[2 + n:]
    if not remote:
        data, rest = rest[:2 * size], rest[2 * size:]
        if len(data) != 2 * size:
            return f"{size} data bytes announced, {len(data) // 2} given"
        if not _hex(data):
            return "the data are not hexadecimal"
    if rest and not (len(rest) == 4 and _hex(rest)):  # an optional timestamp (Z1): 4 hex digits
        return f"{len(rest)} characters after the frame"
    return can.Message(arbitration_id=can_id, is_extended_id=extended, is_remote_frame=remote, is_fd=fd,
                       bitrate_switch=brs, dlc=size, data=bytes.fromhex(data.decode("ascii")) if data else None,
                       timestamp=time.time())


def take_line(line: bytes, status: AdapterStatus, settle: Callable[[str], None] | None = None) -> can.Message | None:
    """One line from the adapter (its CR or BEL terminator included, or none for an over-long one): the
    frame it carries, or None after giving the status lines, acknowledgements and malformed lines to
    ``status``, and each answer to a command (its first character: ``z``, ``Z``, CR, ``F``, ``V``,
    ``N``; BEL for a refusal) to ``settle`` (:meth:`StatusSlcanBus._settle`). Never raises."""
    if not line:
        return None
    end = line[-1]
    if end == 0x07:                              # BEL: a command refused, maybe after garbage
        if len(line) > 1:
            status.on_malformed(line[:-1], "garbage before a BEL")
        if settle is not None:
            settle("\a")
        status.on_refused()
        return None
    if end != 0x0D:
        status.on_malformed(line, f"no CR or BEL in {len(line)} bytes")
        return None
    body = line[:-1]
    if not body:
        if settle is not None:
            settle("\r")
        status.on_accepted()                     # CR: OK
        return None
    kind = body[0]
    if kind in FRAME_KINDS:
        msg = parse_frame(body)
        if isinstance(msg, str):
            status.on_malformed(line, msg)
            return None
        return msg
    if kind in b"zZ":
        if len(body) == 1:
            if settle is not None:
                settle(chr(kind))
            status.on_accepted()
        else:
            status.on_malformed(line, "characters after an acknowledgement")
        return None
    if kind == ord("F"):
        if len(body) == 3 and _hex(body[1:]):
            status.on_flags(int(body[1:], 16))
            if settle is not None:  # after the flags: a send_confirmed waiting for this reply reads them
                settle("F")
        else:
            status.on_malformed(line, "a status reply needs two hex digits")
        return None
    if kind in REPLIES and body.isascii() and body.isalnum():
        if settle is not None and chr(kind) in "VN":
            settle(chr(kind))
        return None
    status.on_malformed(line, "not a LAWICEL line")
    return None


class StatusSlcanBus(slcanBus):
    """python-can's slcan bus that polls and reports the adapter's status; see the module docstring."""

    def __init__(self, channel: str, *, status: AdapterStatus, status_poll: float | None, **kwargs: Any):
        self.status = status
        self.status_poll = status_poll
        self._write_lock = threading.Lock()
        self._next_poll = time.monotonic()
        # the commands written whose answer has not come yet, oldest first: the command's first
        # character (a str of one character: no allocation per frame) or, for send_confirmed, its Answer
        self._waiting: collections.deque[str | Answer] = collections.deque(maxlen=4096)
        self._answer: Answer | None = None
        super().__init__(channel, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        with self._write_lock:
            super().send(msg, timeout)

    def send_confirmed(self, msg: can.Message, timeout: float | None, wait: float) -> str:
        """Send ``msg`` and wait at most ``wait`` [s] for the adapter's answer to it: "" when it acknowledged
        the frame (``z``/``Z``), else why not (refused with BEL, no answer). A failed write raises as ``send``."""
        answer = Answer("T" if msg.is_extended_id else "t")
        with self._write_lock:
            self._answer = answer
            try:
                super().send(msg, timeout)
            finally:
                self._answer = None
        if not answer.done.wait(wait):
            return f"the slcan adapter on {self.status.port} did not acknowledge it within {wait:g} s"
        if answer.accepted is None:
            return f"the slcan adapter on {self.status.port} never answered it"
        if not answer.accepted:
            return f"the slcan adapter on {self.status.port} refused it (BEL)"
        return self._bus_state(wait)

    def _bus_state(self, wait: float) -> str:
        """After an acknowledged frame: "" unless a fresh ``F`` reply shows bus error or error passive (the
        frame is then queued in the adapter, not known to reach the bus: bus-off). An adapter that does not
        answer ``F`` (never has) is taken at its acknowledgement."""
        st = self.status
        if st.replies == 0:
            return ""
        poll = Answer("F")
        with self._write_lock:
            self._answer = poll
            try:
                self._write("F")
            finally:
                self._answer = None
        st.polls += 1
        if not poll.done.wait(wait) or not poll.accepted:
            return f"the slcan adapter on {st.port} acknowledged it, then did not answer a status request (F)"
        if st.flags & BUS_ERROR_FLAGS:
            return (f"the slcan adapter on {st.port} acknowledged it but reports {', '.join(flag_names(st.flags))} "
                    f"(status 0x{st.flags:02X}): bus off, the frame is not known to have reached the bus")
        return ""

    def _settle(self, answer: str) -> None:
        """Pair one answer of the adapter (its first character; BEL: a refusal) with its command."""
        waiting = self._waiting
        refused = answer == "\a"
        while waiting:
            head = waiting.popleft()
            kind = head if isinstance(head, str) else head.kind
            if refused or _answers(kind, answer):
                if not isinstance(head, str):
                    head.settle(not refused)
                return
            if not isinstance(head, str):  # an answer of another command came first: this one's was lost
                head.settle(None)

    def _write(self, string: str) -> None:
        """Write one line to the adapter: the whole line or a ``CanOperationError``, within the timeout.

        The serial port is non-blocking (pyserial opens it so): one ``os.write`` takes the whole
        line when the adapter's input has room, which is the normal case; a partial write waits
        for room for the rest at most the port's write timeout (what ``send`` was given; None:
        1 s), and a port without room at all fails at once. Nothing is drained: the line is in
        the kernel's queue to the adapter, which is all a send promises."""
        port = self.serialPortOrig
        fd = getattr(port, "fd", None)
        answer = self._answer
        self._waiting.append(answer if answer is not None else (string[:1] or "\r"))  # before: the answer is fast
        if fd is None:  # not a POSIX port: python-can's own write
            super()._write(string)
            return
        data = string.encode() + self.LINE_TERMINATOR
        limit = port.write_timeout if port.write_timeout is not None else 1.0
        deadline = time.monotonic() + limit
        view = memoryview(data)
        try:
            while view:
                try:
                    n = os.write(fd, view)
                except BlockingIOError:
                    n = 0
                    if len(view) == len(data):
                        if self._waiting:  # nothing was written: no answer will come (the write lock is held)
                            self._waiting.pop()
                        raise can.CanOperationError(f"the slcan adapter on {port.port} is not taking data "
                                                    "(its input is full)") from None
                view = view[n:]
                if view:
                    left = deadline - time.monotonic()
                    if left <= 0 or not select.select([], [fd], [], left)[1]:
                        raise can.CanOperationError(f"the slcan adapter on {port.port} took {len(data) - len(view)} "
                                                    f"of {len(data)} bytes within {limit:g} s")
        except OSError as exc:  # EIO: the adapter is gone
            raise can.CanOperationError(f"could not write to the slcan adapter on {port.port}: {exc}") from exc

    def _poll(self) -> None:
        now = time.monotonic()
        if self.status_poll is None or now < self._next_poll or not self.status.should_poll():
            return
        self._next_poll = now + self.status_poll
        with self._write_lock:
            self._write("F")
        self.status.polls += 1

    def _read_raw(self, timeout: float | None) -> bytes | None:
        """The adapter's next line, its CR or BEL included (an over-long one: :data:`MAX_LINE` bytes without
        any); None when no whole line came within ``timeout``. Reads what the port has, not byte by byte
        (python-can's reader does). An I/O error (the adapter unplugged) is a ``CanOperationError``."""
        buf = self._buffer
        port = self.serialPortOrig
        deadline = None if timeout is None else time.monotonic() + timeout
        with error_check("Could not read from serial device"):
            while True:
                cr, bel = buf.find(0x0D), buf.find(0x07)
                end = bel if cr < 0 or 0 <= bel < cr else cr
                if end >= 0:
                    line = bytes(buf[:end + 1])
                    del buf[:end + 1]
                    return line
                if len(buf) >= MAX_LINE:
                    line = bytes(buf)
                    buf.clear()
                    return line
                chunk = port.read(max(1, min(port.in_waiting, MAX_LINE)))  # at most the port's timeout (1 ms)
                if chunk:
                    buf.extend(chunk)
                elif deadline is not None and time.monotonic() >= deadline:
                    return None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        """The next frame: the adapter's lines go through :func:`take_line` (never raises for a bad line)."""
        self._poll()
        if self._queue.qsize():  # lines python-can's get_version()/get_serial_number() put aside
            return take_line(self._queue.get_nowait().encode("ascii", "replace") + b"\r", self.status,
                             self._settle), False
        line = self._read_raw(timeout)
        if line is None:
            return None, False
        return take_line(line, self.status, self._settle), False

    def shutdown(self) -> None:
        try:
            super().shutdown()
        finally:
            if self.serialPortOrig.is_open:
                self.serialPortOrig.close()

"""A fake LAWICEL (slcan) adapter on a pseudo-terminal, bridged to a python-can ``virtual`` channel, with faults.

The one fake adapter of every CAN emulator (CiA 402 drive, ODrive, DBC node): python-can's
``slcan`` interface opened on :attr:`SlcanAdapter.port` talks to whatever is on the ``virtual``
``channel`` in this process.

Contract
--------
* ``SlcanAdapter(channel)`` opens a pty (raw), joins ``channel`` and starts two daemon threads
  (host -> bus, bus -> host); :meth:`close` stops them (bounded joins) and closes everything; it
  is a context manager. :attr:`port` is the path of the pty's slave (a real tty).
* Commands from the host, one per CR: ``t``/``T``/``r``/``R`` frames are sent on the channel and
  answered ``z\\r`` (standard) / ``Z\\r`` (extended); ``O``/``L`` open the channel (bus frames are
  forwarded to the host only while open), ``C`` closes it; ``F`` answers ``Fxx\\r`` (the status
  flags, two hex digits), ``V`` ``V1013\\r``, ``N`` ``NEMU1\\r``; ``S``, ``s``, ``Z``, ``M``, ``m``
  and the empty line answer CR; anything else, or a malformed frame, BEL (0x07).
  Bus frames go to the host as ``tiiiL..``/``TiiiiiiiiL..``/``riiiL``/``RiiiiiiiiL``; error frames
  are not forwarded (LAWICEL has no error frames: errors are the ``F`` flags). The adapter never
  blocks on a host that does not read: a line that does not fit in the pty is dropped
  (``lines_dropped``) and the next ``F`` reply has the data-overrun flag (0x08), as a full FIFO.
* Fault modes, each callable from any thread at any time:

  - :meth:`set_status_flags` ``(flags)``: what ``F`` answers from now on (a persisting condition,
    not cleared by reading; ``0`` ends it). Bits: :data:`STATUS_BITS`.
  - :meth:`bus_off`: the controller is bus-off: no frame is forwarded either way (frames from the
    host are still acknowledged, as queued), and ``F`` also reports bus error and error passive
    (:data:`BUS_OFF_FLAGS`); :meth:`recover` undoes it.
  - :meth:`drop_tx` ``(on=True)``: every frame from the host is refused with BEL and not sent.
  - :meth:`unplug`: the pty's master is closed, as when a USB adapter is pulled: the host's reads
    and writes fail (EIO) from then on; the adapter stays unplugged until :meth:`close`.
  - :meth:`inject` ``(data)``: these bytes go to the host as they are, between two whole lines
    (a garbled line such as ``b"t18211\\r"``, noise, non-ASCII bytes).

* :func:`adapter_command` applies one of these from a text line (``bus_off``, ``recover``,
  ``drop_tx on|off``, ``flags 0xA0``, ``unplug``, ``inject 7431383231310d``: hex bytes): the
  emulators' ``python -m`` stdin commands.
"""
from __future__ import annotations

import contextlib
import os
import select
import threading
import time
import tty
from typing import Any

import can

STATUS_BITS = {0x01: "rx_fifo_full", 0x02: "tx_fifo_full", 0x04: "error_warning", 0x08: "data_overrun",
               0x20: "error_passive", 0x40: "arbitration_lost", 0x80: "bus_error"}
"""The LAWICEL status flags (``F`` reply) by bit, with hilsplc's warning names."""
BUS_OFF_FLAGS = 0x80 | 0x20
"""What ``F`` reports while :meth:`SlcanAdapter.bus_off`: bus error and error passive."""
COMMANDS = ("bus_off", "recover", "drop_tx on|off", "flags N", "unplug", "inject HEX")
"""The text commands of :func:`adapter_command`."""


def slcan_frame(msg: can.Message) -> bytes:
    """The LAWICEL line of a frame received from the bus (an adapter's output to the host)."""
    if msg.is_extended_id:
        head = f"{'R' if msg.is_remote_frame else 'T'}{msg.arbitration_id:08X}{msg.dlc:d}"
    else:
        head = f"{'r' if msg.is_remote_frame else 't'}{msg.arbitration_id:03X}{msg.dlc:d}"
    body = "" if msg.is_remote_frame else bytes(msg.data).hex().upper()
    return (head + body + "\r").encode("ascii")


def parse_slcan(line: str) -> can.Message | None:
    """The frame of a host's LAWICEL transmit command; None when the line is not one.

    Raises ValueError for a transmit command that is malformed (bad hex, DLC over 8, short data)."""
    kind = line[:1]
    if kind in ("t", "r"):
        n = 3
    elif kind in ("T", "R"):
        n = 8
    else:
        return None
    if len(line) < 2 + n:
        raise ValueError(f"short frame {line!r}")
    cid, dlc = int(line[1:1 + n], 16), int(line[1 + n], 16)
    if dlc > 8:
        raise ValueError(f"DLC {dlc} over 8")
    remote = kind in ("r", "R")
    data = None
    if not remote:
        hex_data = line[2 + n:2 + n + 2 * dlc]
        if len(hex_data) != 2 * dlc:
            raise ValueError(f"{dlc} data bytes announced, {len(hex_data) // 2} given")
        data = bytes.fromhex(hex_data)
    return can.Message(arbitration_id=cid, is_extended_id=n == 8, is_remote_frame=remote, dlc=dlc, data=data)


class SlcanAdapter:
    """A fake LAWICEL adapter on a pty bridged to the ``virtual`` ``channel``; see the module docstring."""

    def __init__(self, channel: Any, *, version: str = "1013", serial_number: str = "EMU1"):
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self.channel = channel
        self.version, self.serial_number = version, serial_number
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.open = False
        self.flags = 0
        self.is_bus_off = False
        self.dropping_tx = False
        self.unplugged = False
        self.frames_from_host = 0
        self.frames_lost = 0                    # bus frames not forwarded to the host while bus-off
        self.lines_dropped = 0                  # lines to the host dropped because it did not read them
        self.lines_injected = 0                 # inject() calls
        self._overrun = False
        self.status_requests = 0
        self._lock = threading.Lock()           # guards the master fd: closed (-1) only under it
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._from_host, daemon=True, name="slcan-rx"),
                         threading.Thread(target=self._to_host, daemon=True, name="slcan-tx")]
        for th in self._threads:
            th.start()

    # ---------------------------------------------------------------- fault modes
    def set_status_flags(self, flags: int) -> None:
        """What ``F`` answers from now on (bits of :data:`STATUS_BITS`; 0: no error)."""
        if not 0 <= flags <= 0xFF:
            raise ValueError(f"status flags 0x{flags:X} are not one byte")
        self.flags = flags

    def bus_off(self) -> None:
        """The controller goes bus-off: nothing forwarded either way, ``F`` adds :data:`BUS_OFF_FLAGS`."""
        self.is_bus_off = True

    def recover(self) -> None:
        """Back from bus-off: frames are forwarded again, ``F`` reports :meth:`set_status_flags`'s only."""
        self.is_bus_off = False

    def drop_tx(self, on: bool = True) -> None:
        """Refuse (BEL) every frame from the host while ``on``."""
        self.dropping_tx = on

    def unplug(self) -> None:
        """Close the pty's master: the host sees EIO, as when the USB adapter is pulled."""
        with self._lock:
            self.unplugged = True
            if self._master >= 0:
                os.close(self._master)
                self._master = -1

    def inject(self, data: bytes) -> None:
        """Send ``data`` to the host as it is (garbled lines), between two whole lines of the adapter's own."""
        self.lines_injected += 1
        self._write(bytes(data))

    def status_flags(self) -> int:
        """What ``F`` answers now."""
        return self.flags | (BUS_OFF_FLAGS if self.is_bus_off else 0)

    # ---------------------------------------------------------------- the bridge
    def _write(self, data: bytes) -> None:
        """Write to the host without ever blocking on a host that does not read: a line that does not fit is
        dropped and reported as a data overrun by the next ``F``, as a real adapter's full FIFO would be."""
        with self._lock:
            fd = self._master
            if fd < 0:
                return
            try:
                n = os.write(fd, data)
            except BlockingIOError:
                self.lines_dropped += 1
                self._overrun = True
                return
            except OSError:
                return
            deadline = time.monotonic() + 0.1
            while n < len(data) and time.monotonic() < deadline:   # rare: the rest of a line, briefly
                data = data[n:]
                select.select([], [fd], [], 0.01)
                try:
                    n = os.write(fd, data)
                except BlockingIOError:
                    n = 0
                except OSError:
                    return

    def _from_host(self) -> None:
        buf = b""
        while not self._stop.is_set():
            fd = self._master
            if fd < 0:
                return
            try:
                ready, _, _ = select.select([fd], [], [], 0.05)
            except (OSError, ValueError):   # closed by unplug() while selecting
                return
            if not ready:
                continue
            with self._lock:
                if self._master != fd:
                    return
                try:
                    chunk = os.read(fd, 4096)
                except OSError:
                    return
            buf += chunk
            while b"\r" in buf:
                line, buf = buf.split(b"\r", 1)
                self._command(line.decode("ascii", "replace"))

    def _command(self, line: str) -> None:
        kind = line[:1]
        try:
            msg = parse_slcan(line)
        except ValueError:
            self._write(b"\a")
            return
        if msg is not None:
            self.frames_from_host += 1
            if self.dropping_tx:
                self._write(b"\a")
                return
            if not self.is_bus_off:
                self.bus.send(msg)
            self._write(b"z\r" if kind in "tr" else b"Z\r")
        elif kind in ("O", "L"):
            self.open = True
            self._write(b"\r")
        elif kind == "C":
            self.open = False
            self._write(b"\r")
        elif kind == "F":
            self.status_requests += 1
            flags = self.status_flags() | (0x08 if self._overrun else 0)
            self._overrun = False
            self._write(f"F{flags:02X}\r".encode("ascii"))
        elif kind == "V":
            self._write(f"V{self.version}\r".encode("ascii"))
        elif kind == "N":
            self._write(f"N{self.serial_number}\r".encode("ascii"))
        elif kind in ("", "S", "s", "Z", "M", "m"):
            self._write(b"\r")
        else:
            self._write(b"\a")

    def _to_host(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(timeout=0.05)
            except (can.CanError, OSError):
                return
            if msg is None or msg.is_error_frame or not self.open:
                continue
            if self.is_bus_off:
                self.frames_lost += 1
                continue
            self._write(slcan_frame(msg))

    # ---------------------------------------------------------------- lifecycle
    def close(self) -> None:
        """Stop the bridge (bounded joins) and close the pty and the channel; idempotent."""
        self._stop.set()
        for th in self._threads:
            th.join(1.0)
        with self._lock:
            fds, self._master, self._slave = (self._master, self._slave), -1, -1
        for fd in (fd for fd in fds if fd >= 0):
            with contextlib.suppress(OSError):
                os.close(fd)
        self.bus.shutdown()

    def __enter__(self) -> SlcanAdapter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def adapter_command(adapter: SlcanAdapter, words: list[str]) -> bool:
    """Apply one of :data:`COMMANDS` (split in ``words``); False when it is not one of them.

    Raises ValueError for a known command with a bad argument (``flags xyz``)."""
    cmd, args = (words[0], words[1:]) if words else ("", [])
    if cmd == "bus_off":
        adapter.bus_off()
    elif cmd == "recover":
        adapter.recover()
    elif cmd == "drop_tx":
        adapter.drop_tx(not args or args[0] == "on")
    elif cmd == "flags":
        if not args:
            raise ValueError("flags needs a value, e.g. flags 0x80")
        adapter.set_status_flags(int(args[0], 0))
    elif cmd == "unplug":
        adapter.unplug()
    elif cmd == "inject":
        if not args:
            raise ValueError("inject needs hex bytes, e.g. inject 7431383231310d")
        adapter.inject(bytes.fromhex("".join(args)))
    else:
        return False
    return True

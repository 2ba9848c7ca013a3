"""A Leptrino force-torque sensor emulator on a pseudo-terminal, for tests and for trying a station.

In-process::

    with LeptrinoEmulator(rate=1200.0) as emu:     # emu.port is the slave tty path
        emu.set_forces(4.3, 0.0, 60.0, 0.0, 0.0, 0.0)   # Fx Fy Fz [N], Mx My Mz [N m]
        emu.corrupt_every = 10; emu.garbage = True; emu.silent = True; emu.overload = True
        emu.commands        # every command byte received, in order (0x33, 0x2A, 0x2B, 0x32, ...)

As a process (prints the pty path on its first line, runs until Ctrl-C or SIGTERM)::

    python -m hilsplc_leptrino.emulator --fx 4.33 --rate 1200

Contract: a background thread owns the pty master and decodes the commands it gets with the
plugin's own :class:`~hilsplc_leptrino.protocol.Decoder`. It answers STOP (0x33), product info
(0x2A; 32 bytes with ``v113``), rated values (0x2B), single read (0x30), set/get filter
(0xA6/0xB6) and, for any other command, result 2 (undefined command). START (0x32) streams
measurement frames at ``rate`` [Hz] until STOP; each carries the forces set last, as counts
``round(value / rated * 10000)``, and the status byte (0x04 while ``overload``, 0x02 while
``sensor_error``). Fault modes (attributes, settable from any thread): ``corrupt_every`` K > 0
gives every K-th frame a bad BCC; ``garbage`` sends :data:`GARBAGE` before every 10th frame;
``silent`` sends nothing at all (no replies, no frames); ``not_leptrino`` answers every
incoming chunk with :data:`GARBAGE` and nothing else; ``nak`` answers every command with
``DLE NAK``; a command in ``refuse`` gets result 2. ``silent_after`` / ``overload_after``
[s, from start()] set ``silent`` / ``overload`` once that time has passed. Writes are
non-blocking: frames the client does not read are dropped (counted in ``dropped``), so the
emulator never stalls.
"""
from __future__ import annotations

import argparse
import os
import select
import signal
import sys
import threading
import time

from hilsplc.testing import EmulatorThread, close_fds, open_raw_pty

from . import messages as msg
from .protocol import NAK, Decoder, encode

GARBAGE = b"~\x00\x7fnot a leptrino\xff\x15"
"""Bytes without a DLE: one garbage run between frames."""

DEFAULT_RATED = (200.0, 200.0, 400.0, 8.0, 8.0, 8.0)


class LeptrinoEmulator(EmulatorThread):
    """A Leptrino sensor on a pty; see the module docstring."""

    def __init__(self, forces: tuple[float, ...] = (0.0,) * 6, *, rate: float = 1200.0,
                 rated: tuple[float, ...] = DEFAULT_RATED, model: str = "PFS080YS102U6", serial: str = "EMU00001",
                 firmware: str = "1.20", v113: bool = False, corrupt_every: int = 0, garbage: bool = False,
                 silent_after: float | None = None, overload_after: float | None = None,
                 not_leptrino: bool = False):
        super().__init__()
        if len(rated) != 6 or len(forces) != 6:
            raise ValueError("forces and rated need six values: Fx Fy Fz Mx My Mz")
        self._lock = threading.Lock()
        self._wlock = threading.Lock()
        self.rated = tuple(float(r) for r in rated)
        self._counts = self._to_counts(forces)
        self.rate = float(rate)
        self.model, self.serial, self.firmware = model, serial, firmware
        self.v113 = v113
        self.corrupt_every = int(corrupt_every)
        self.garbage = garbage
        self.silent = False
        self.overload = False
        self.sensor_error = False
        self.not_leptrino = not_leptrino
        self.nak = False
        self.refuse: set[int] = set()
        self.silent_after = silent_after
        self.overload_after = overload_after
        self.filter = 0
        self.streaming = False
        self.commands: list[int] = []
        self.frames_sent = 0
        self.dropped = 0
        self.port = ""
        self._fds: tuple[int, ...] = ()        # pty master, slave
        self._t0 = 0.0

    # ------------------------------------------------------------- state

    def _to_counts(self, forces: tuple[float, ...]) -> tuple[int, ...]:
        return tuple(int(round(f / r * msg.FULL_SCALE_COUNTS)) for f, r in zip(forces, self.rated))

    def set_forces(self, fx: float, fy: float = 0.0, fz: float = 0.0, mx: float = 0.0, my: float = 0.0,
                   mz: float = 0.0) -> None:
        """The forces [N] and moments [N m] of the next frames (quantized to counts)."""
        counts = self._to_counts((fx, fy, fz, mx, my, mz))
        with self._lock:
            self._counts = counts

    @property
    def forces(self) -> tuple[float, ...]:
        """What the frames say, after quantization: ``count * rated / 10000``."""
        return tuple(c * r / msg.FULL_SCALE_COUNTS for c, r in zip(self._counts, self.rated))

    def set_silent(self, on: bool = True) -> None:
        self.silent = on

    def set_overload(self, on: bool = True) -> None:
        self.overload = on

    def set_sensor_error(self, on: bool = True) -> None:
        self.sensor_error = on

    def set_corrupt_every(self, k: int) -> None:
        self.corrupt_every = int(k)

    def set_garbage(self, on: bool = True) -> None:
        self.garbage = on

    def send_raw(self, data: bytes) -> None:
        """Write ``data`` to the client as is."""
        self._write(data)

    # ------------------------------------------------------------- lifecycle

    def _open(self) -> None:
        """The pty (``port`` is then the path to open; the slave stays open: no EIO when the client closes)."""
        master, slave, self.port = open_raw_pty()
        self._fds = (master, slave)
        self._t0 = time.monotonic()

    def _close(self) -> None:
        """Close the pty (the client then sees an I/O error)."""
        fds, self._fds = self._fds, ()
        close_fds(*fds)

    def _thread_name(self) -> str:
        return f"leptrino-emulator {self.port}"

    # ------------------------------------------------------------- thread

    def _write(self, data: bytes) -> None:
        with self._wlock:
            if not self._fds:
                return
            try:
                os.write(self._fds[0], data)
            except OSError as exc:               # full (the client does not read), or closed while stopping
                if isinstance(exc, (BlockingIOError, InterruptedError)):
                    self.dropped += 1

    def _send(self, body: bytes, corrupt: bool = False) -> None:
        if self.silent:
            return
        frame = encode(body)
        if corrupt:
            frame = frame[:-1] + bytes((frame[-1] ^ 0xFF,))
        self._write(frame)

    def _measurement(self, cmd: int) -> bytes:
        status = (0x04 if self.overload else 0) | (0x02 if self.sensor_error else 0)
        return msg.measurement_body(self._counts, status, cmd)

    def _answer(self, body: bytes) -> None:
        if len(body) < 4:
            return
        cmd = body[2]
        self.commands.append(cmd)
        if self.nak:
            if not self.silent:
                self._write(bytes((0x10, NAK)))
            return
        if cmd in self.refuse:
            self._send(msg.header(4, cmd, 2))
        elif cmd == msg.STOP:
            self.streaming = False
            self._send(msg.header(4, msg.STOP))
        elif cmd == msg.START:
            self.streaming = True
        elif cmd == msg.INFO:
            self._send(msg.info_body(self.model, self.serial, self.firmware,
                                     None if self.v113 else f"{self.rate:06.0f}"))
        elif cmd == msg.RATED:
            self._send(msg.rated_body(self.rated))
        elif cmd == msg.SINGLE:
            self._send(self._measurement(msg.SINGLE))
        elif cmd == msg.SET_FILTER and len(body) >= 5:
            self.filter = body[4]
            self._send(msg.header(4, msg.SET_FILTER))
        elif cmd == msg.GET_FILTER:
            self._send(msg.header(8, msg.GET_FILTER) + bytes((self.filter, 0, 0, 0)))
        else:
            self._send(msg.header(4, cmd, 2))

    def _run(self) -> None:
        decoder = Decoder()
        next_emit = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            elapsed = now - self._t0
            if self.silent_after is not None and elapsed >= self.silent_after:
                self.silent = True
            if self.overload_after is not None and elapsed >= self.overload_after:
                self.overload = True
            wait = 0.05
            if self.streaming and self.rate > 0:
                wait = max(0.0, min(wait, next_emit - now))
            try:
                ready, _, _ = select.select(self._fds[:1], [], [], wait)
            except (OSError, ValueError):
                return
            if ready:
                try:
                    data = os.read(self._fds[0], 4096)
                except (BlockingIOError, InterruptedError):
                    data = b""
                except OSError:
                    return
                if self.not_leptrino:
                    if not self.silent:
                        self._write(GARBAGE)
                else:
                    for body in decoder.feed(data):
                        self._answer(body)
            now = time.monotonic()
            if not (self.streaming and self.rate > 0):
                next_emit = now
            elif now >= next_emit:
                self._emit()
                step = 1.0 / self.rate
                next_emit = max(next_emit, now - step) + step     # fell behind: no burst to catch up

    def _emit(self) -> None:
        self.frames_sent += 1
        k = self.frames_sent
        if self.garbage and k % 10 == 0 and not self.silent:
            self._write(GARBAGE)
        self._send(self._measurement(msg.START), corrupt=self.corrupt_every > 0 and k % self.corrupt_every == 0)


def _six(text: str) -> tuple[float, ...]:
    values = tuple(float(v) for v in text.replace(",", " ").split())
    if len(values) != 6:
        raise argparse.ArgumentTypeError("six numbers: Fx Fy Fz Mx My Mz")
    return values


def main(argv: list[str] | None = None) -> int:
    """Command line: run an emulator until interrupted; print its port first."""
    ap = argparse.ArgumentParser(prog="python -m hilsplc_leptrino.emulator",
                                 description="Leptrino 6-axis force-torque sensor emulator on a pseudo-terminal.")
    ap.add_argument("--fx", type=float, default=0.0, help="Fx [N]")
    ap.add_argument("--fy", type=float, default=0.0, help="Fy [N]")
    ap.add_argument("--fz", type=float, default=0.0, help="Fz [N]")
    ap.add_argument("--mx", type=float, default=0.0, help="Mx [N m]")
    ap.add_argument("--my", type=float, default=0.0, help="My [N m]")
    ap.add_argument("--mz", type=float, default=0.0, help="Mz [N m]")
    ap.add_argument("--rate", type=float, default=1200.0, help="frames per second while streaming (default 1200)")
    ap.add_argument("--rated", type=_six, default=DEFAULT_RATED,
                    help="rated values 'Fx Fy Fz Mx My Mz' (default '200 200 400 8 8 8')")
    ap.add_argument("--corrupt-every", type=int, default=0, metavar="K", help="a bad BCC every K frames")
    ap.add_argument("--garbage", action="store_true", help="garbage bytes before every 10th frame")
    ap.add_argument("--silent-after", type=float, default=None, metavar="T", help="send nothing after T s")
    ap.add_argument("--overload-after", type=float, default=None, metavar="T", help="overload bit after T s")
    ap.add_argument("--not-leptrino", action="store_true", help="answer everything with garbage")
    ap.add_argument("--v113", action="store_true", help="protocol v1.13: 32-byte product info, no output rate")
    ap.add_argument("--log-commands", action="store_true", help="print every command received (hex) on stdout")
    args = ap.parse_args(argv)
    emu = LeptrinoEmulator((args.fx, args.fy, args.fz, args.mx, args.my, args.mz), rate=args.rate,
                           rated=args.rated, v113=args.v113, corrupt_every=args.corrupt_every, garbage=args.garbage,
                           silent_after=args.silent_after, overload_after=args.overload_after,
                           not_leptrino=args.not_leptrino)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    with emu:
        print(emu.port, flush=True)
        shown = 0
        try:
            while True:
                time.sleep(0.1)
                if args.log_commands:
                    while shown < len(emu.commands):
                        print(f"command 0x{emu.commands[shown]:02X}", flush=True)
                        shown += 1
        except KeyboardInterrupt:
            pass
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

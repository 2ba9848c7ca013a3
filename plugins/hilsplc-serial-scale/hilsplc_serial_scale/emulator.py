"""A serial scale emulator on a pseudo-terminal, for tests and for trying a station.

In-process::

    with ScaleEmulator(position=12.5) as emu:      # wire units (mm by default)
        ...  # open emu.port (the slave tty path) with serial.scale
        emu.position = 13.0
        emu.corrupt_next(2); emu.error_next(1); emu.non_finite_next(3); emu.silent = True

As a process (prints the pty path, runs until Ctrl-C or SIGTERM)::

    python -m hilsplc_serial_scale.emulator --position 12.5 --velocity 1.0

Contract: a background thread owns the pty master. In request mode every occurrence
of ``request`` in the incoming bytes is answered with one line; with
``free_running`` a line is sent every ``1/rate`` seconds and requests are ignored.
``latency`` [s] delays each answer (a slow DRO); the position is taken when it is sent.
A line is ``fmt.format(position) + terminator``; ``corrupt_next(n)`` makes the next
``n`` lines garbage (no number, no error prefix), ``error_next(n)`` makes them
``error_prefix + error_code``, ``non_finite_next(n)`` makes them non-finite numbers
(``+1e999``, ``nan``, ``inf``, in turn); ``silent`` swallows requests and stops streaming.
Writes to the master are non-blocking: lines the client does not read are dropped
(counted in ``dropped``), so the emulator never stalls. ``position`` moves at
``velocity`` [wire units/s]. The attributes may be changed from any thread.
"""
from __future__ import annotations

import argparse
import collections
import os
import select
import signal
import sys
import threading
import time

from hilsplc.testing import EmulatorThread, close_fds, open_raw_pty

GARBAGE = b"~\x15%garbage%\xff"
"""A corrupt line: no digits, not starting with the error prefix."""

NON_FINITE = (b"+1e999", b"nan", b"inf")
"""The lines of ``non_finite_next``, in turn: numbers that parse to an infinity or NaN."""


class ScaleEmulator(EmulatorThread):
    """A scale answering on a pty; see the module docstring."""

    def __init__(self, position: float = 0.0, *, velocity: float = 0.0, request: str = "?\r",
                 terminator: str = "\r", fmt: str = "{:+010.3f}", free_running: bool = False,
                 rate: float = 20.0, latency: float = 0.0, error_prefix: str = "#",
                 error_code: str = "E01"):
        super().__init__()
        self._lock = threading.Lock()
        self._wlock = threading.Lock()
        self._p0 = float(position)
        self._t0 = time.monotonic()
        self._velocity = float(velocity)
        self.request = request.encode()
        self.terminator = terminator.encode()
        self.fmt = fmt
        self.free_running = free_running
        self.rate = float(rate)
        self.latency = float(latency)
        self._due: collections.deque[float] = collections.deque()
        self.error_line = (error_prefix + error_code).encode()
        self.silent = False
        self._corrupt = 0
        self._errors = 0
        self._non_finite = 0
        self._non_finite_sent = 0
        self.requests = 0
        self.lines_sent = 0
        self.dropped = 0
        self.port = ""
        self._master = -1
        self._slave = -1

    # ------------------------------------------------------------- state

    @property
    def position(self) -> float:
        """Current position [wire units], advancing at ``velocity``."""
        with self._lock:
            return self._p0 + self._velocity * (time.monotonic() - self._t0)

    @position.setter
    def position(self, value: float) -> None:
        with self._lock:
            self._p0, self._t0 = float(value), time.monotonic()

    @property
    def velocity(self) -> float:
        return self._velocity

    @velocity.setter
    def velocity(self, value: float) -> None:
        p = self.position
        with self._lock:
            self._p0, self._t0, self._velocity = p, time.monotonic(), float(value)

    def corrupt_next(self, n: int = 1) -> None:
        """Make the next ``n`` answers garbage lines."""
        with self._lock:
            self._corrupt += n

    def error_next(self, n: int = 1) -> None:
        """Make the next ``n`` answers device error lines (``#E01``)."""
        with self._lock:
            self._errors += n

    def non_finite_next(self, n: int = 1) -> None:
        """Make the next ``n`` answers non-finite numbers (``+1e999``, ``nan``, ``inf``, in turn)."""
        with self._lock:
            self._non_finite += n

    def send_raw(self, data: bytes) -> None:
        """Write ``data`` to the client as is (e.g. half a line)."""
        self._write(data)

    # ------------------------------------------------------------- lifecycle

    def _open(self) -> None:
        """The pty (its slave stays open so the master never sees EIO when the client closes)."""
        self._master, self._slave, self.port = open_raw_pty()

    def _close(self) -> None:
        """Close the pty."""
        close_fds(self._master, self._slave)
        self._master = self._slave = -1

    def _thread_name(self) -> str:
        return f"scale-emulator {self.port}"

    # ------------------------------------------------------------- thread

    def _next_line(self) -> bytes:
        with self._lock:
            if self._errors:
                self._errors -= 1
                return self.error_line + self.terminator
            if self._corrupt:
                self._corrupt -= 1
                return GARBAGE + self.terminator
            if self._non_finite:
                self._non_finite -= 1
                line = NON_FINITE[self._non_finite_sent % len(NON_FINITE)]
                self._non_finite_sent += 1
                return line + self.terminator
        return self.fmt.format(self.position).encode() + self.terminator

    def _write(self, data: bytes) -> None:
        with self._wlock:
            try:
                os.write(self._master, data)
            except (BlockingIOError, InterruptedError):
                self.dropped += 1
            except OSError:
                pass    # closed while stopping

    def _answer(self) -> None:
        self._write(self._next_line())
        self.lines_sent += 1

    def _run(self) -> None:
        inbox = bytearray()
        next_emit = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            wait = 0.05
            if self.free_running and not self.silent:
                wait = max(0.0, min(wait, next_emit - now))
            if self._due:
                wait = max(0.0, min(wait, self._due[0] - now))
            try:
                ready, _, _ = select.select([self._master], [], [], wait)
            except (OSError, ValueError):
                return
            if ready:
                try:
                    inbox += os.read(self._master, 4096)
                except (BlockingIOError, InterruptedError):
                    pass
                except OSError:
                    return
                self._serve_requests(inbox)
            now = time.monotonic()
            while self._due and self._due[0] <= now:
                self._due.popleft()
                self._answer()
            if self.free_running and not self.silent and self.rate > 0:
                if now >= next_emit:
                    self._answer()
                    next_emit += 1.0 / self.rate
                    if next_emit < now:     # fell behind: do not burst
                        next_emit = now + 1.0 / self.rate
            else:
                next_emit = now

    def _serve_requests(self, inbox: bytearray) -> None:
        req = self.request
        if not req or self.free_running:
            inbox.clear()
            return
        while True:
            i = inbox.find(req)
            if i < 0:
                break
            del inbox[:i + len(req)]
            self.requests += 1
            if self.silent:
                continue
            if self.latency > 0:
                self._due.append(time.monotonic() + self.latency)
            else:
                self._answer()
        if len(inbox) > 4096:
            inbox.clear()


def main(argv: list[str] | None = None) -> int:
    """Command line: run an emulator until interrupted; print its port first."""
    ap = argparse.ArgumentParser(prog="python -m hilsplc_serial_scale.emulator",
                                 description="Serial linear scale emulator on a pseudo-terminal.")
    ap.add_argument("--position", type=float, default=0.0, help="start position [wire units]")
    ap.add_argument("--velocity", type=float, default=0.0, help="[wire units/s]")
    ap.add_argument("--request", default="?\r", help="request string (default '?\\r')")
    ap.add_argument("--terminator", default="\r", help="line terminator (default '\\r')")
    ap.add_argument("--format", dest="fmt", default="{:+010.3f}", help="line format, e.g. 'X={:.3f} mm'")
    ap.add_argument("--free-running", action="store_true", help="stream lines without requests")
    ap.add_argument("--rate", type=float, default=20.0, help="lines per second when free-running")
    ap.add_argument("--latency", type=float, default=0.0, help="delay of each answer [s]")
    args = ap.parse_args(argv)
    unescape = lambda s: s.encode("latin-1").decode("unicode_escape")  # noqa: E731  "\\r" -> CR
    emu = ScaleEmulator(args.position, velocity=args.velocity, request=unescape(args.request),
                        terminator=unescape(args.terminator), fmt=args.fmt,
                        free_running=args.free_running, rate=args.rate, latency=args.latency)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    with emu:
        print(emu.port, flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

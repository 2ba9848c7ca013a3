"""``serial.scale``: a generic serial linear scale / DRO / Digimatic-style reader.

Contract
--------
* The device speaks lines ending in ``terminator``. A line starting with
  ``error_prefix`` is a device error; any other non-empty line is searched with
  ``pattern`` (a regex whose first group is the number). Lines are matched as raw
  bytes (the pattern is UTF-8 encoded), so no decoding happens per scan.
* Request/response devices get ``request`` and answer one line. At most one request
  is in flight: the next one is sent by ``read()`` once a line (of any kind) has
  come back, or after ``stale_timeout / 4`` without an answer. The reply to the
  request sent in scan *k* is read in scan *k+1* (pipelined). ``request = ""`` (or null)
  means a free-running device that streams lines by itself; nothing is ever sent.
* Port ``x`` [m] = ``number * unit * scale - zero + offset``, where ``zero`` is the
  first reading (``number * unit * scale``) when ``zero_on_start`` and 0 otherwise;
  so ``offset`` is also the preset at start with ``zero_on_start``.
* ``read(t)`` never blocks: it reads what the OS has buffered (timeout 0), splits
  complete lines with an incremental buffer (partial lines wait for the next scan;
  a line longer than ``MAX_LINE`` bytes is dropped and counted malformed), and
  keeps the newest valid reading. A number that is not finite (``+1e999``, ``nan``,
  ``inf`` if the pattern lets them through), or whose position ``x`` is not finite,
  is a corrupt line: counted in ``malformed`` (and ``non_finite``), never written to
  the image. Returns ``OK`` when a fresh reading arrived,
  ``STALE`` when none did (the image keeps the last value), ``FAULT`` with
  ``fault_reason`` set when an error line arrived, when no valid reading came for
  more than ``stale_timeout`` seconds of ``ctx.clock`` time, or on an I/O error.
* ``configure()`` takes the port (:func:`hilsplc.ports.lock_port`: a port another run holds is refused,
  naming its pid and command line, before it is opened), opens it (``exclusive``), flushes its input
  and waits at most
  ``open_timeout`` seconds of wall time for a first valid reading; every failure is
  a :class:`hilsplc.DeviceError` naming the port. ``activate()`` flushes the input
  again (discarding what streamed in while the other devices were being configured),
  restarts the staleness timer, writes the configure-time reading to the image and
  sends the first request. ``safe()`` does nothing (a sensor); ``close()`` is
  idempotent.
"""
from __future__ import annotations

import math
import re
import time
from collections.abc import Mapping
from typing import Any

import serial

from hilsplc import Device, DeviceError, Param, Status
from hilsplc.ports import Claim, PortLock, close_serial, lock_port, open_serial, serial_port_claims

DEFAULT_PATTERN = (r"^\s*(?:\w+\s*[=:]\s*|\w*[A-Za-z_]\s*)?"
                   r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*[^\d\s]*\s*$")
"""Accepts ``+0012.345``, ``-12.5``, ``X=12.345 mm``, ``X: 12.345``, ``01A+000012.345``,
``12.345mm``; rejects lines with two numbers such as ``1.2.3``."""

UNIT_FACTORS = {"m": 1.0, "mm": 1e-3, "um": 1e-6}
"""Metres per unit of the number on the wire."""

MAX_LINE = 1024
"""Bytes kept without a terminator before the buffer is dropped as garbage."""
MAX_READ = 65536
"""Bytes read from the port per scan at most."""


class SerialScale(Device):
    """Linear scale / DRO / Digimatic reader on a serial port (request/response or free-running).

    See the module docstring for the contract.
    """

    TYPE = "serial.scale"
    PARAMS = (
        Param("port", "str", doc="device path (/dev/ttyUSB0, COM3) or pyserial URL"),
        Param("baudrate", "int", 9600, minimum=50, maximum=4_000_000, doc="baud rate"),
        Param("request", "str", "?\r", nullable=True,
              doc="sent to request a reading; empty (or null) = free-running device"),
        Param("terminator", "str", "\r", doc="end of each line the device sends"),
        Param("pattern", "str", DEFAULT_PATTERN, doc="regex; its first group is the number"),
        Param("error_prefix", "str", "#", doc="a line starting with this is a device error; empty = none"),
        Param("unit", "choice", "mm", choices=("m", "mm", "um"), doc="unit of the number on the wire"),
        Param("scale", "float", 1.0, doc="multiplies the number (e.g. -1 to flip the direction)"),
        Param("offset", "float", 0.0, unit="m", doc="added to the position"),
        Param("zero_on_start", "bool", False, doc="take the first reading as zero"),
        Param("signal_unit", "choice", "m", choices=("m",), doc="unit of port x (fixed)"),
        Param("stale_timeout", "float", 0.5, unit="s", minimum=0.0, exclusive_minimum=True,
              doc="FAULT after this long without a valid reading"),
        Param("open_timeout", "float", 2.0, unit="s", minimum=0.0, exclusive_minimum=True,
              doc="configure() waits at most this long for the first reading"),
    )
    WRITES = {"x": "m"}

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Any):
        """Check the parameters (ValueError for a bad pattern or terminator); open nothing."""
        super().__init__(name, params, ctx)
        p = self.params
        self._port: str = p["port"]
        self._port_lock: PortLock | None = None
        if not p["terminator"]:
            raise ValueError("terminator must not be empty")
        self._term = p["terminator"].encode("utf-8")
        self._request = (p["request"] or "").encode("utf-8")
        self._error_prefix = p["error_prefix"].encode("utf-8")
        try:
            self._re = re.compile(p["pattern"].encode("utf-8"))
        except re.error as exc:
            raise ValueError(f"pattern {p['pattern']!r} is not a valid regex: {exc}") from None
        if self._re.groups < 1:
            raise ValueError(f"pattern {p['pattern']!r} has no (group) for the number")
        self._gain = UNIT_FACTORS[p["unit"]] * p["scale"]
        self._offset = float(p["offset"])
        self._stale_timeout = float(p["stale_timeout"])
        self._retry = self._stale_timeout / 4.0
        self._ser: Any = None
        self._buf = bytearray()
        self._slot = -1
        self._zero = 0.0
        self._x = float("nan")          # newest position [m]
        self._have_value = False
        self._last_fresh = 0.0          # clock time of the newest valid reading
        self._pending = False           # a request is in flight
        self._sent_at = 0.0
        self._error_line: bytes | None = None
        self._last_raw = b""
        self.lines_ok = 0
        self.malformed = 0
        self.errors = 0
        self.overflows = 0
        self.non_finite = 0
        self.requests = 0

    # ---------------------------------------------------------------- lifecycle

    def on_bind(self) -> None:
        self._slot = self.slot["x"]

    def on_configure(self) -> None:
        """Open the port, flush it, request and wait for the first valid reading."""
        self._open()
        try:
            self._ser.reset_input_buffer()
            self._await_first_reading()
        except (serial.SerialException, OSError) as exc:
            self.on_close()
            raise DeviceError(self.name, f"port {self._port}: I/O error: {exc}") from None
        except BaseException:
            self.on_close()
            raise
        self._last_fresh = self.ctx.clock.now()

    def on_activate(self) -> None:
        """Start the run: drop what streamed in since configure, restart timers, request."""
        ser = self._require_open()
        try:
            ser.reset_input_buffer()
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(self.name, f"port {self._port}: {exc}") from None
        self._buf.clear()
        self._pending = False
        self._error_line = None
        now = self.ctx.clock.now()
        self._last_fresh = now
        if self._slot >= 0 and self._have_value:
            self.image[self._slot] = self._x
        self._send_request(now)

    def on_safe(self) -> None:
        """A sensor has no outputs: nothing to do."""

    def on_close(self) -> None:
        ser, self._ser = self._ser, None
        close_serial(ser)
        self._release_port()

    def info(self) -> Mapping[str, Any]:
        return {
            "port": self._port,
            "lines_ok": self.lines_ok,
            "malformed": self.malformed,
            "errors": self.errors,
            "overflows": self.overflows,
            "non_finite": self.non_finite,
            "requests": self.requests,
            "last_line": self._last_raw.decode("utf-8", "replace"),
            "x": self._x if self._have_value else None,
        }

    # ---------------------------------------------------------------- per scan

    def read(self, t: float) -> Status:
        ser = self._ser
        if ser is None:
            self.fault_reason = f"port {self._port} is not open"
            return Status.FAULT
        fresh = 0
        try:
            n = ser.in_waiting
            if n:
                self._buf += ser.read(n if n < MAX_READ else MAX_READ)
                fresh = self._parse()
            now = self.ctx.clock.now()
            if self._request and (not self._pending or now - self._sent_at >= self._retry):
                self._send_request(now)
        except (serial.SerialException, OSError) as exc:
            self.fault_reason = f"port {self._port}: I/O error: {exc}"
            return Status.FAULT
        if self._error_line is not None:
            line, self._error_line = self._error_line, None
            self.fault_reason = (f"port {self._port}: device reported an error: "
                                 f"{line.decode('utf-8', 'replace')!r}")
            return Status.FAULT
        if fresh:
            self._last_fresh = now
            if self._slot >= 0:
                self.image[self._slot] = self._x
            return Status.OK
        silent = now - self._last_fresh
        if silent > self._stale_timeout:
            self.fault_reason = (f"port {self._port}: no valid reading for {silent:.3f} s "
                                 f"(stale_timeout {self._stale_timeout:g} s)")
            return Status.FAULT
        return Status.STALE

    # ---------------------------------------------------------------- internals

    def _parse(self) -> int:
        """Consume the complete lines in the buffer; return how many valid readings."""
        buf, term = self._buf, self._term
        step = len(term)
        start = 0
        fresh = 0
        while True:
            end = buf.find(term, start)
            if end < 0:
                break
            line = bytes(buf[start:end]).strip()
            start = end + step
            if not line:
                continue
            self._last_raw = line
            self._pending = False
            if self._error_prefix and line.startswith(self._error_prefix):
                self.errors += 1
                self._error_line = line
                continue
            m = self._re.search(line)
            if m is None:
                self.malformed += 1
                continue
            try:
                value = float(m.group(1))
            except (TypeError, ValueError):
                self.malformed += 1
                continue
            x = value * self._gain - self._zero + self._offset
            if not math.isfinite(x):  # +1e999, nan, inf: a corrupt frame, never a position
                self.malformed += 1
                self.non_finite += 1
                continue
            self.lines_ok += 1
            self._x = x
            fresh += 1
        if start:
            del buf[:start]
        if len(buf) > MAX_LINE:
            buf.clear()
            self.malformed += 1
            self.overflows += 1
        return fresh

    def _send_request(self, now: float) -> None:
        if self._request:
            self._ser.write(self._request)
            self._pending = True
            self._sent_at = now
            self.requests += 1

    def _require_open(self) -> Any:
        if self._ser is None:
            raise DeviceError(self.name, f"port {self._port} is not open (configure() first)")
        return self._ser

    def _open(self) -> None:
        port = self._port
        kwargs = dict(baudrate=self.params["baudrate"], timeout=0, write_timeout=0)
        if self._port_lock is None:  # before the port is opened: one held by another run is never touched
            self._port_lock = lock_port(port, self.name)
        try:
            self._ser = open_serial(port, self.name, **kwargs)
        except DeviceError:
            self._release_port()
            raise

    def _release_port(self) -> None:
        lock, self._port_lock = self._port_lock, None
        if lock is not None:
            lock.release()

    def claims(self) -> list[Claim]:
        """The serial port (resolved: two names of one tty are one port)."""
        return serial_port_claims(self._port)

    def _await_first_reading(self) -> None:
        """Block (configure time only) until a valid reading, an error line, or open_timeout.

        Uses wall time (``time.monotonic``), not the station clock: this waits for real
        hardware, and a virtual clock would not advance while sleeping.
        """
        ser = self._ser
        start = time.monotonic()
        deadline = start + self.params["open_timeout"]
        resend = min(self._retry, 0.25)
        sent_at = -1e9
        while True:
            now = time.monotonic()
            if self._request and (not self._pending or now - sent_at >= resend):
                self._send_request(self.ctx.clock.now())
                sent_at = now
            n = ser.in_waiting
            fresh = self._parse_first(ser.read(n)) if n else 0
            if self._error_line is not None:
                line, self._error_line = self._error_line, None
                raise DeviceError(self.name, f"port {self._port}: device reported an error: "
                                             f"{line.decode('utf-8', 'replace')!r}")
            if fresh:
                return
            if now >= deadline:
                what = (f"no answer to request {self._request.decode()!r}" if self._request
                        else "no line from the (free-running) device")
                seen = (f"; last line {self._last_raw.decode('utf-8', 'replace')!r}"
                        if self._last_raw else "")
                raise DeviceError(self.name, f"port {self._port}: {what} within "
                                             f"{self.params['open_timeout']:g} s "
                                             f"({self.malformed} malformed lines{seen})")
            time.sleep(0.002)

    def _parse_first(self, data: bytes) -> int:
        self._buf += data
        fresh = self._parse()
        if fresh and not self._have_value:
            self._have_value = True
            if self.params["zero_on_start"]:
                self._zero = self._x - self._offset
                self._x = self._offset
        return fresh

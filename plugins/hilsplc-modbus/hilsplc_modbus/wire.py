"""Modbus on the wire: request PDUs, RTU and TCP framing, and one transaction at a time with strict matching.

Contract
--------
* :func:`read_request`, :func:`write_request` build a request PDU (function code + data) for FC 1-6,
  15, 16; :func:`expected_reply` gives, for a request, the length of its normal reply PDU and the
  bytes that reply must start with (function code, byte count; for writes the echoed address and
  value or quantity).
* :class:`RtuWire` (a pyserial port, opened by the caller exclusively) runs one transaction:
  it keeps the 3.5-character silence between frames, **flushes the input buffer** before each
  request, sends it, and reads until a frame arrives whose unit id, function code, echoed fields
  and CRC match the request; bytes that do not match (a late reply to an earlier request, noise) are
  skipped one byte at a time (hunting) and counted in ``discarded``. A timeout raises
  :class:`Timeout`; the next transaction first **drains** the line: it reads and discards until
  the line has been quiet for ``drain`` seconds (the timeout; for at most 3 timeouts), so a reply up to
  twice the timeout late is discarded, never taken as the answer to a new request (whose echo it may
  equal: FC 15/16 echo only the address and quantity).
* :class:`TcpWire` (a TCP socket) frames with the MBAP header and matches replies by transaction id,
  unit id and function code (a late reply carries an old transaction id and is discarded).
  A closed or broken connection is reconnected at the next transaction.
* An exception reply raises :class:`ExceptionReply` with its code. I/O errors raise ``OSError``
  (``serial.SerialException`` is one). Everything here runs on the link's thread only.
* The CRC is pymodbus's (:meth:`pymodbus.framer.FramerRTU.compute_CRC` gives the same value,
  checked by the tests); a 256-entry table computes it here.
"""
from __future__ import annotations

import errno
import os
import select
import socket
import struct
import time
from typing import Any

EXCEPTION_NAMES = {1: "illegal function", 2: "illegal data address", 3: "illegal data value",
                   4: "server device failure", 5: "acknowledge", 6: "server device busy",
                   8: "memory parity error", 10: "gateway path unavailable",
                   11: "gateway target device failed to respond"}


class Timeout(Exception):
    """No matching reply within the timeout."""


class ExceptionReply(Exception):
    """The server answered with an exception code."""

    def __init__(self, code: int):
        super().__init__(code)
        self.code = code

    def __str__(self) -> str:
        return f"exception {self.code} ({EXCEPTION_NAMES.get(self.code, 'unknown')})"


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = 0
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if (byte ^ crc) & 1 else crc >> 1
            byte >>= 1
        table.append(crc)
    return table


_CRC = _crc_table()


def crc16(data: bytes | bytearray | memoryview) -> bytes:
    """The Modbus RTU CRC of ``data``, as the two bytes sent after it (low byte first)."""
    crc = 0xFFFF
    for b in data:
        crc = (crc >> 8) ^ _CRC[(crc ^ b) & 0xFF]
    return bytes((crc & 0xFF, crc >> 8))


def read_request(fc: int, start: int, count: int) -> bytes:
    """The PDU reading ``count`` registers or bits from ``start`` with function code ``fc`` (1-4)."""
    return struct.pack(">BHH", fc, start, count)


def write_request(table: str, start: int, values: list[int]) -> bytes:
    """The PDU writing ``values`` (registers, or 0/1 coils) from ``start``: FC 5/6 for one, else 15/16."""
    if table == "coil":
        if len(values) == 1:
            return struct.pack(">BHH", 5, start, 0xFF00 if values[0] else 0)
        packed = bytearray((len(values) + 7) // 8)
        for k, v in enumerate(values):
            if v:
                packed[k // 8] |= 1 << (k % 8)
        return struct.pack(">BHHB", 15, start, len(values), len(packed)) + bytes(packed)
    if len(values) == 1:
        return struct.pack(">BHH", 6, start, values[0])
    return struct.pack(">BHHB", 16, start, len(values), 2 * len(values)) + struct.pack(f">{len(values)}H", *values)


def expected_reply(request: bytes) -> tuple[int, bytes]:
    """(length of the normal reply PDU, the prefix it must start with) for a request PDU."""
    fc = request[0]
    if fc in (1, 2):
        count = struct.unpack(">H", request[3:5])[0]
        n = (count + 7) // 8
        return 2 + n, bytes((fc, n))
    if fc in (3, 4):
        count = struct.unpack(">H", request[3:5])[0]
        return 2 + 2 * count, bytes((fc, 2 * count))
    return 5, request[:5]   # 5/6 echo address and value; 15/16 echo address and quantity


def registers(pdu: bytes) -> list[int]:
    """The register values of a FC 3/4 reply PDU."""
    return list(struct.unpack(f">{pdu[1] // 2}H", pdu[2:2 + pdu[1]]))


def bits(pdu: bytes, count: int) -> list[int]:
    """The first ``count`` bits of a FC 1/2 reply PDU."""
    data = pdu[2:]
    return [(data[k // 8] >> (k % 8)) & 1 for k in range(count)]


class RtuWire:
    """Transactions over RTU on an open pyserial port (see the module docstring)."""

    def __init__(self, ser: Any, baudrate: int, timeout: float, bits_per_char: int = 11):
        self.ser = ser
        self.timeout = timeout
        self.char = bits_per_char / baudrate
        self.gap = 3.5 * self.char if baudrate <= 19200 else 0.00175
        self.drain = timeout          # after a timeout: discard until the line was quiet this long
        self._quiet_at = 0.0          # the silence before the next frame ends here (monotonic)
        self._dirty = False           # a timeout or a discarded frame: drain before the next request
        self.discarded = 0            # bytes skipped while hunting for the matching reply
        self.drained = 0              # late bytes drained after a timeout
        try:                          # a tty: select and read its descriptor (no pyserial timeout changes)
            self._fd: int | None = ser.fileno()
        except (AttributeError, OSError, ValueError):
            self._fd = None           # a pyserial URL handler: its read() with a timeout

    def _read(self, n: int, timeout: float) -> bytes:
        """At most ``n`` bytes: what arrives within ``timeout`` seconds (b"" when nothing does)."""
        fd = self._fd
        if fd is None:
            self.ser.timeout = timeout
            return bytes(self.ser.read(n))
        ready, _, _ = select.select((fd,), (), (), timeout)
        if not ready:
            return b""
        data = os.read(fd, n)
        if not data:                  # readable but empty: the port is gone (a tty hung up)
            raise OSError(errno.EIO, "the serial port returned no data (disconnected?)")
        return data

    def wire_time(self, request_len: int, reply_len: int) -> float:
        """Seconds one transaction takes on the line: both frames (with unit id and CRC) and two gaps."""
        return (request_len + reply_len + 6) * self.char + 2 * self.gap

    def _drain(self) -> None:
        deadline = time.monotonic() + 3 * self.timeout
        while time.monotonic() < deadline:
            data = self._read(4096, self.drain)
            if not data:
                break
            self.drained += len(data)
        self._dirty = False

    def transact(self, unit: int, pdu: bytes) -> bytes:
        """Send ``pdu`` to ``unit``; return the matching reply PDU (module docstring)."""
        ser = self.ser
        if self._dirty:
            self._drain()
        wait = self._quiet_at - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        ser.reset_input_buffer()
        frame = bytes((unit,)) + pdu
        data = frame + crc16(frame)
        if self._fd is None:
            ser.write(data)
        else:                         # a whole frame fits the tty's buffer: one write, never a partial frame
            while data:
                data = data[os.write(self._fd, data):]
        n, prefix = expected_reply(pdu)
        want = n + 3                              # unit id + PDU + CRC
        deadline = time.monotonic() + self.timeout + (len(frame) + 2) * self.char
        buf = bytearray()
        exc_fc = pdu[0] | 0x80
        try:
            while True:
                k = len(buf)
                if k >= 2 and buf[0] == unit and buf[1] == exc_fc:
                    if k >= 5:
                        if crc16(buf[:3]) == bytes(buf[3:5]):
                            raise ExceptionReply(buf[2])
                        need = 0                  # a bad CRC: not the reply
                    else:
                        need = 5 - k
                elif k == 0 or (buf[0] == unit and bytes(buf[1:1 + min(len(prefix), k - 1)])
                                == prefix[:min(len(prefix), k - 1)]):
                    if k >= want:
                        if crc16(buf[:want - 2]) == bytes(buf[want - 2:want]):
                            return bytes(buf[1:want - 2])
                        need = 0
                    else:
                        need = want - k
                else:
                    need = 0
                if need == 0:                     # not the reply (late, noise, bad CRC): hunt one byte on
                    del buf[0]
                    self.discarded += 1
                    self._dirty = True
                    continue
                left = deadline - time.monotonic()
                if left <= 0:
                    self._dirty = True
                    raise Timeout()
                data = self._read(2 - k if k < 2 else need, left)   # the function code first: an exception is short
                if data:
                    buf += data
        finally:
            self._quiet_at = time.monotonic() + self.gap


class TcpWire:
    """Transactions over Modbus TCP (MBAP) on a socket to ``host:port`` (see the module docstring)."""

    def __init__(self, host: str, port: int, timeout: float):
        self.host, self.port, self.timeout = host, port, timeout
        self.sock: socket.socket | None = None
        self.tid = 0
        self.discarded = 0
        self.drained = 0

    def connect(self) -> None:
        self.close()
        sock = socket.create_connection((self.host, self.port), timeout=max(self.timeout, 1.0))
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock = sock

    def close(self) -> None:
        sock, self.sock = self.sock, None
        if sock is not None:
            try:
                sock.close()
            except OSError:
                pass

    def wire_time(self, request_len: int, reply_len: int) -> float:
        return 0.0

    def _recv(self, n: int, deadline: float) -> bytes:
        sock = self.sock
        assert sock is not None
        buf = bytearray()
        while len(buf) < n:
            left = deadline - time.monotonic()
            if left <= 0:
                raise Timeout()
            sock.settimeout(left)
            try:
                data = sock.recv(n - len(buf))
            except TimeoutError:
                raise Timeout() from None
            if not data:
                self.close()
                raise ConnectionError(f"{self.host}:{self.port} closed the connection")
            buf += data
        return bytes(buf)

    def transact(self, unit: int, pdu: bytes) -> bytes:
        if self.sock is None:
            self.connect()
        assert self.sock is not None
        self.tid = (self.tid + 1) & 0xFFFF
        tid = self.tid
        try:
            self.sock.sendall(struct.pack(">HHHB", tid, 0, len(pdu) + 1, unit) + pdu)
        except OSError:
            self.close()
            raise
        n, prefix = expected_reply(pdu)
        deadline = time.monotonic() + self.timeout
        while True:
            head = self._recv(7, deadline)
            rtid, proto, length, runit = struct.unpack(">HHHB", head)
            if length < 2 or length > 254 or proto != 0:
                self.close()                      # out of step: start over on a new connection
                raise ConnectionError(f"{self.host}:{self.port}: bad MBAP header {head.hex()}")
            body = self._recv(length - 1, deadline)
            if rtid != tid or runit != unit:
                self.discarded += 7 + len(body)   # a late reply to an earlier request
                continue
            if body[0] == pdu[0] | 0x80 and len(body) >= 2:
                raise ExceptionReply(body[1])
            if len(body) != n or body[:len(prefix)] != prefix:
                self.discarded += 7 + len(body)
                continue
            return body

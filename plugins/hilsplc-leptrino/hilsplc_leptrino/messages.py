"""The Leptrino commands and the layouts of their replies (bodies, unstuffed), both directions.

Contract
--------
* Command codes: :data:`INFO` 0x2A (product info), :data:`RATED` 0x2B (rated values),
  :data:`SINGLE` 0x30 (one measurement), :data:`START` 0x32 (continuous output),
  :data:`STOP` 0x33, :data:`SET_FILTER` 0xA6, :data:`GET_FILTER` 0xB6. A body's header is
  ``length, sensor number, command, result``; result 0 is OK (:data:`RESULTS` names the others).
* Product info (38 bytes; 32 in protocol v1.13, without the output rate): model at 4..19,
  serial 20..27, firmware 28..31, output rate 32..37, all ASCII. :func:`parse_info` returns a
  :class:`ProductInfo`; :func:`info_body` builds one (for the emulator).
* Rated values (28 bytes): six little-endian float32 at 4 (Fx Fy Fz [N], Mx My Mz [N m]).
* Measurement (20 bytes, command 0x32 when streaming, 0x30 for a single read): six little-endian
  int16 counts at 4..15, status at 18. ``value = count * rated / 10000``
  (:data:`FULL_SCALE_COUNTS`). :func:`status_text` names the bits of a status byte.
* Every ``parse_*`` raises :class:`ValueError` with a message saying what was wrong.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass

INFO = 0x2A
RATED = 0x2B
SINGLE = 0x30
START = 0x32
STOP = 0x33
SET_FILTER = 0xA6
GET_FILTER = 0xB6

AXES = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
"""The six axes in wire order."""
AXIS_UNITS = {"Fx": "N", "Fy": "N", "Fz": "N", "Mx": "N*m", "My": "N*m", "Mz": "N*m"}

FULL_SCALE_COUNTS = 10000.0
"""Counts at the rated value."""

MEASUREMENT_LEN = 20
RATED_LEN = 28
INFO_LEN = 38
INFO_LEN_V113 = 32

STATUS_BITS = {0x01: "ROM correction data error", 0x02: "sensor error", 0x04: "overload",
               0x20: "external input"}
FAULT_BITS = 0x07
"""Status bits that make a sample unusable: ROM correction data error, sensor error, overload."""

RESULTS = {0: "OK", 1: "length error", 2: "undefined command", 3: "bad value", 4: "state error (retry)"}

_COUNTS = struct.Struct("<6h")
_RATED = struct.Struct("<6f")


def header(length: int, cmd: int, result: int = 0) -> bytes:
    """The 4-byte body header the sensor sends."""
    return bytes((length, 0xFF, cmd, result))


def status_text(status: int) -> str:
    """``"overload (status 0x04)"``: the names of the set bits, and the byte."""
    names = [name for bit, name in STATUS_BITS.items() if status & bit]
    unknown = status & ~sum(STATUS_BITS)
    if unknown:
        names.append(f"bits 0x{unknown:02X}")
    return f"{', '.join(names) or 'no bit set'} (status 0x{status:02X})"


def result_text(body: bytes) -> str:
    """The result byte of a reply, named."""
    code = body[3] if len(body) > 3 else -1
    return f"result {code} ({RESULTS.get(code, 'unknown')})"


@dataclass(frozen=True)
class ProductInfo:
    """What the product-info reply says. ``rate`` [Hz] is None when absent (v1.13) or not a number."""

    model: str
    serial: str
    firmware: str
    rate_text: str
    rate: float | None


def _ascii(raw: bytes) -> str:
    return raw.decode("ascii", "replace").replace("\x00", "").strip()


def parse_info(body: bytes) -> ProductInfo:
    """The product-info reply (38 bytes, or 32 in v1.13)."""
    if len(body) not in (INFO_LEN, INFO_LEN_V113):
        raise ValueError(f"product info of {len(body)} bytes (expected {INFO_LEN} or {INFO_LEN_V113})")
    rate_text = _ascii(body[32:38]) if len(body) == INFO_LEN else ""
    digits = "".join(ch for ch in rate_text if ch.isdigit() or ch == ".")
    try:
        rate: float | None = float(digits) if digits else None
    except ValueError:
        rate = None
    if rate is not None and not (math.isfinite(rate) and rate > 0):
        rate = None
    return ProductInfo(_ascii(body[4:20]), _ascii(body[20:28]), _ascii(body[28:32]), rate_text, rate)


def info_body(model: str, serial: str, firmware: str, rate: str | None) -> bytes:
    """A product-info reply; ``rate=None`` gives the 32-byte v1.13 layout."""
    def field(text: str, width: int) -> bytes:
        return text.encode("ascii")[:width].ljust(width, b" ")
    data = field(model, 16) + field(serial, 8) + field(firmware, 4)
    if rate is not None:
        data += field(rate, 6)
    return header(4 + len(data), INFO) + data


def parse_rated(body: bytes) -> tuple[float, ...]:
    """The six rated values; each must be finite and positive."""
    if len(body) != RATED_LEN:
        raise ValueError(f"rated values reply of {len(body)} bytes (expected {RATED_LEN})")
    rated = _RATED.unpack_from(body, 4)
    bad = [f"{a}={v!r}" for a, v in zip(AXES, rated) if not (math.isfinite(v) and v > 0)]
    if bad:
        raise ValueError(f"rated values not finite and positive: {', '.join(bad)}")
    return rated


def rated_body(rated: tuple[float, ...]) -> bytes:
    """A rated-values reply."""
    return header(RATED_LEN, RATED) + _RATED.pack(*rated)


def is_measurement(body: bytes) -> bool:
    """A measurement frame (streamed or single read)."""
    return len(body) == MEASUREMENT_LEN and (body[2] == START or body[2] == SINGLE)


def counts_of(body: bytes) -> tuple[int, ...]:
    """The six int16 counts of a measurement body."""
    return _COUNTS.unpack_from(body, 4)


def measurement_body(counts: tuple[int, ...], status: int = 0, cmd: int = START) -> bytes:
    """A measurement body (the counts are clamped to int16)."""
    clamped = [max(-32768, min(32767, int(c))) for c in counts]
    return header(MEASUREMENT_LEN, cmd) + _COUNTS.pack(*clamped) + bytes((0, 0, status & 0xFF, 0))

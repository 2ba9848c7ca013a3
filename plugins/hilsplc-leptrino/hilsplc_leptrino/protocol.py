"""The Leptrino serial protocol: frame encoding and an incremental frame decoder.

Contract
--------
* A frame on the wire is ``DLE STX <body> DLE ETX BCC`` (DLE 0x10, STX 0x02, ETX 0x03). A DLE
  inside the body is sent twice; ``BCC`` is the XOR of the *unstuffed* body bytes, XOR ETX.
  ``DLE NAK`` (``10 15``) is a negative acknowledgement. The body starts with a 4-byte header:
  length (of the unstuffed body, itself included), sensor number (0xFF), command, result.
* :func:`encode` frames a body (with stuffing); :func:`command` builds a command frame.
* :class:`Decoder` takes arbitrary byte chunks (``feed``) and returns the complete bodies found,
  in order; a ``DLE NAK`` is returned as the empty body :data:`NAK_BODY`. It is a state machine
  over the byte stream: idle -> DLE -> STX -> body (-> DLE escape) -> DLE ETX -> BCC. The state
  kept between chunks is the bytes of the frame in progress (at most ``MAX_BODY`` unstuffed
  bytes plus its stuffing), so memory is bounded whatever arrives.
* Every failure is counted in ``errors`` by kind and never raised: ``bad_bcc``, ``bad_length``
  (the length byte does not match, or a body shorter than its header), ``too_long`` (more than
  ``MAX_BODY`` bytes), ``bad_escape`` (a DLE inside a frame followed by anything but DLE or ETX,
  e.g. a new ``DLE STX``: the frame was cut short), ``garbage`` (one count per run of bytes
  between frames; ``garbage_bytes`` counts the bytes). ``last_error`` holds a short detail per kind.
* After a failed frame the decoder scans again from just after that frame's ``DLE STX``
  (the bytes of a failed frame are not counted as garbage a second time), so a valid frame that
  began inside a damaged one is still found. Work per byte is bounded: no input makes it hang.
* Pure Python, no allocation per byte: the body is found with ``bytes.find`` on DLE.
"""
from __future__ import annotations

DLE = 0x10
STX = 0x02
ETX = 0x03
NAK = 0x15

SENSOR_NO = 0xFF
"""The sensor number in every body header the host sends."""

MAX_BODY = 255
"""The length byte is one byte: no valid body is longer."""

NAK_BODY = b""
"""What :meth:`Decoder.feed` returns for a ``DLE NAK``."""

ERROR_KINDS = ("bad_bcc", "bad_length", "too_long", "bad_escape", "garbage")
"""The kinds :class:`Decoder` counts in ``errors``."""

_DLE_B = b"\x10"
_DLE2 = b"\x10\x10"
_HEAD = b"\x10\x02"


def bcc(body: bytes) -> int:
    """The block check character of an unstuffed ``body``: XOR of its bytes, XOR ETX."""
    n = len(body)
    v = int.from_bytes(body, "little")
    while n > 1:                      # fold the integer in halves, byte-aligned: XOR of all bytes
        half = (n + 1) >> 1
        v = (v & ((1 << (8 * half)) - 1)) ^ (v >> (8 * half))
        n = half
    return (v & 0xFF) ^ ETX


def encode(body: bytes) -> bytes:
    """The frame for ``body``: ``DLE STX``, the body with every DLE doubled, ``DLE ETX``, BCC."""
    return _HEAD + body.replace(_DLE_B, _DLE2) + bytes((DLE, ETX, bcc(body)))


def command(cmd: int, payload: bytes = b"") -> bytes:
    """A host command frame: body ``len FF cmd 00`` + ``payload``."""
    return encode(bytes((4 + len(payload), SENSOR_NO, cmd, 0)) + payload)


class Decoder:
    """Incremental frame decoder; see the module docstring."""

    __slots__ = ("_carry", "_quiet", "_in_garbage", "frames", "naks", "events", "garbage_bytes", "errors",
                 "last_error")

    def __init__(self) -> None:
        self._carry = b""           # bytes of an incomplete frame (or a trailing DLE), rescanned next feed
        self._quiet = 0             # bytes of _carry already counted (a failed frame being rescanned)
        self._in_garbage = False    # a garbage run is open (spans chunks)
        self.frames = 0
        self.naks = 0
        self.events = 0             # errors + NAKs: changes whenever there is something to report
        self.garbage_bytes = 0
        self.errors: dict[str, int] = dict.fromkeys(ERROR_KINDS, 0)
        self.last_error: dict[str, str] = {}

    @property
    def error_count(self) -> int:
        """Every error so far, of every kind."""
        return sum(self.errors.values())

    def reset(self) -> None:
        """Forget the frame in progress (e.g. after draining the port); counts are kept."""
        self._carry = b""
        self._quiet = 0
        self._in_garbage = False

    def _error(self, kind: str, detail: str) -> None:
        self.errors[kind] += 1
        self.events += 1
        self.last_error[kind] = detail

    def _garbage(self, start: int, end: int, quiet: int) -> None:
        counted = end - (start if start > quiet else quiet)
        if counted > 0:
            self.garbage_bytes += counted
            if not self._in_garbage:
                self._in_garbage = True
                self._error("garbage", "bytes between frames")

    def feed(self, data: bytes) -> list[bytes]:
        """Consume ``data``; return the complete bodies (unstuffed, checked) found, in order."""
        buf = self._carry + data if self._carry else bytes(data)
        quiet = self._quiet
        self._carry = b""
        self._quiet = 0
        out: list[bytes] = []
        find = buf.find
        n = len(buf)
        i = 0
        while i < n:
            j = find(_DLE_B, i)                               # state idle: look for DLE
            if j < 0:
                self._garbage(i, n, quiet)
                break
            if j > i:
                self._garbage(i, j, quiet)
            if j + 1 >= n:                                    # state DLE, at the end of the chunk
                self._carry, self._quiet = buf[j:], max(0, quiet - j)
                break
            c = buf[j + 1]
            if c == DLE:                                      # DLE DLE outside a frame: the 2nd may start one
                self._garbage(j, j + 1, quiet)
                i = j + 1
                continue
            if c != STX:
                if c == NAK:
                    self.naks += 1
                    self.events += 1
                    self._in_garbage = False
                    out.append(NAK_BODY)
                else:
                    self._garbage(j, j + 2, quiet)
                i = j + 2
                continue
            s = k = j + 2                                     # state body, from s
            stuffed = 0
            while True:
                d = find(_DLE_B, k, s + 2 * MAX_BODY + 3)
                if d < 0:
                    if min(n, s + 2 * MAX_BODY + 3) - s - stuffed > MAX_BODY:
                        self._error("too_long", f"no end after {MAX_BODY} bytes")
                        quiet = max(quiet, min(n, s + 2 * MAX_BODY + 3))
                        i = s
                        break
                    self._carry, self._quiet = buf[j:], max(0, quiet - j)
                    i = n
                    break
                if d + 1 >= n:
                    self._carry, self._quiet = buf[j:], max(0, quiet - j)
                    i = n
                    break
                e = buf[d + 1]                                # state escape
                if e == DLE:
                    stuffed += 1
                    k = d + 2
                    continue
                if e != ETX:
                    if d - s - stuffed > MAX_BODY:
                        self._error("too_long", f"no end after {MAX_BODY} bytes")
                    else:
                        self._error("bad_escape", f"DLE followed by 0x{e:02X} inside a frame")
                    quiet = max(quiet, d if e == STX else d + 2)      # DLE STX: a new frame starts there
                    i = s
                    break
                if d + 2 >= n:                                # state BCC, at the end of the chunk
                    self._carry, self._quiet = buf[j:], max(0, quiet - j)
                    i = n
                    break
                raw = buf[s:d]
                body = raw.replace(_DLE2, _DLE_B) if stuffed else raw
                got = buf[d + 2]
                want = bcc(body)
                if len(body) > MAX_BODY:
                    self._error("too_long", f"a body of {len(body)} bytes (at most {MAX_BODY})")
                elif got != want:
                    self._error("bad_bcc", f"BCC 0x{got:02X}, expected 0x{want:02X}")
                elif len(body) < 4 or body[0] != len(body):
                    self._error("bad_length", f"length byte {body[0] if body else 0}, body of {len(body)} bytes")
                else:
                    self.frames += 1
                    self._in_garbage = False
                    out.append(body)
                    i = d + 3
                    break
                quiet = max(quiet, d + 3)
                i = s
                break
        return out

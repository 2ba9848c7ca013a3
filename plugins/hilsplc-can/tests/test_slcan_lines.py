"""The slcan reader's line handling (hilsplc_can.slcan.take_line, StatusSlcanBus._read_raw), fuzzed in process.

Every line an adapter may send, valid or garbled, is either a frame, a status event (acknowledgement,
refusal, flags), an ignored reply, or one counted malformed line: never an exception. A seeded generator
makes the lines (valid frames of every kind, then mutations of them and random bytes); the seed is in
every failure message.
"""
from __future__ import annotations

import queue
import random
import re

import can
import pytest

from hilsplc_can.slcan import MAX_LINE, AdapterStatus, StatusSlcanBus, parse_frame, take_line
from hilsplc_can.slcan_emulator import slcan_frame

SEED = 16
LINES = 120_000

REFERENCE = re.compile(rb"(?:t[0-7][0-9A-Fa-f]{2}(?P<d1>[0-8])|T[01][0-9A-Fa-f]{7}(?P<d2>[0-8])"
                       rb"|r[0-7][0-9A-Fa-f]{2}[0-8]|R[01][0-9A-Fa-f]{7}[0-8]"
                       rb"|[db][0-7][0-9A-Fa-f]{2}(?P<d3>[0-9A-Fa-f])|[DB][01][0-9A-Fa-f]{7}(?P<d4>[0-9A-Fa-f]))"
                       rb"(?P<rest>[0-9A-Fa-f]*)")
FD_SIZES = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64]


def reference_is_frame(body: bytes) -> bool:
    """An independent statement of the grammar: the id and DLC, exactly the data, an optional 4-digit timestamp."""
    m = REFERENCE.fullmatch(body)
    if m is None:
        return False
    digit = m["d1"] or m["d2"] or m["d3"] or m["d4"]
    size = 0 if digit is None else (FD_SIZES[int(digit, 16)] if (m["d3"] or m["d4"]) else int(digit))
    return len(m["rest"]) in (2 * size, 2 * size + 4)


class Events:
    """An AdapterStatus that records what it was told."""

    def __init__(self) -> None:
        self.seen: list[str] = []
        self.status = AdapterStatus("/dev/fuzz", lambda kind, detail: None)
        for name in ("on_flags", "on_refused", "on_accepted", "on_malformed"):
            setattr(self.status, name, self._recorder(name, getattr(self.status, name)))

    def _recorder(self, name, real):
        def call(*args):
            self.seen.append(name)
            real(*args)
        return call


def random_message(rng: random.Random) -> can.Message:
    ext, remote, fd = rng.random() < 0.4, rng.random() < 0.15, rng.random() < 0.1
    if fd:
        remote = False
    can_id = rng.randrange(0x20000000 if ext else 0x800)
    size = rng.choice(FD_SIZES) if fd else rng.randrange(9)
    data = None if remote else bytes(rng.randrange(256) for _ in range(size))
    return can.Message(arbitration_id=can_id, is_extended_id=ext, is_remote_frame=remote, is_fd=fd, dlc=size,
                       data=data, bitrate_switch=fd and rng.random() < 0.5)


def encode(msg: can.Message) -> bytes:
    if not msg.is_fd:
        return slcan_frame(msg)
    letter = ("B" if msg.bitrate_switch else "D") if msg.is_extended_id else ("b" if msg.bitrate_switch else "d")
    head = f"{letter}{msg.arbitration_id:08X}" if msg.is_extended_id else f"{letter}{msg.arbitration_id:03X}"
    return f"{head}{FD_SIZES.index(msg.dlc):X}{bytes(msg.data).hex().upper()}\r".encode()


def mutate(rng: random.Random, line: bytes) -> bytes:
    b = bytearray(line)
    for _ in range(rng.randint(1, 3)):
        op = rng.randrange(8)
        k = rng.randrange(len(b)) if b else 0
        if op == 0 and b:
            del b[k]
        elif op == 1:
            b.insert(k, rng.randrange(256))
        elif op == 2 and b:
            b[k] = rng.randrange(256)
        elif op == 3 and b:
            b[k] = rng.choice(b"0123456789ABCDEFabcdefGgXx tTrRdDbBFzZVN\r\a")
        elif op == 4:
            del b[rng.randrange(len(b) + 1):]
        elif op == 5:
            b += bytes(rng.choice(b"0123456789ABCDEF") for _ in range(rng.randint(1, 6)))
        elif op == 6 and b:
            b[k:k] = b[k:k + rng.randint(1, 4)]
        else:
            b = bytearray(rng.choice([b"t18211", b"T1FFFFFFF8", b"t7FF9", b"F", b"FZZ", b"zz", b"\xff\xfe", b""])) + b
    return bytes(b.rstrip(b"\r\a")) + rng.choice([b"\r", b"\r", b"\a"])


def check_line(line: bytes, events: Events, context: str) -> can.Message | None:
    before = len(events.seen)
    malformed = events.status.malformed
    msg = take_line(line, events.status)  # must never raise
    new = events.seen[before:]
    body = line[:-1] if line[-1:] in (b"\r", b"\a") else line
    if line.endswith(b"\r") and reference_is_frame(body):
        assert isinstance(msg, can.Message) and new == [], f"{context}: {line!r} is a frame, got {msg!r} {new}"
        assert msg.arbitration_id == int(body[1:9 if body[:1] in b"TRDB" else 4], 16), context
    else:
        assert msg is None, f"{context}: {line!r} is no frame, parsed as {msg!r}"
        assert new or body[:1] in b"VvN", f"{context}: {line!r} was neither an event nor counted malformed"
        assert events.status.malformed - malformed == new.count("on_malformed") <= 1, context
    return msg


def test_every_valid_frame_round_trips():
    rng = random.Random(SEED)
    events = Events()
    for k in range(20_000):
        msg = random_message(rng)
        line = encode(msg)
        if rng.random() < 0.2:  # a timestamp (Z1)
            line = line[:-1] + f"{rng.randrange(0x10000):04X}\r".encode()
        got = take_line(line, events.status)
        context = f"seed {SEED}, frame {k}: {line!r}"
        assert isinstance(got, can.Message), context
        assert (got.arbitration_id, got.is_extended_id, got.is_remote_frame, got.is_fd, got.dlc) == \
               (msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_fd, msg.dlc), context
        if not msg.is_remote_frame:
            assert bytes(got.data) == bytes(msg.data), context
    assert events.status.malformed == 0 and events.seen == []


def test_garbled_and_random_lines_never_raise_and_each_is_counted_once():
    rng = random.Random(SEED)
    events = Events()
    kinds = {"frame": 0, "malformed": 0, "event": 0}
    for k in range(LINES):
        r = rng.random()
        if r < 0.7:
            line = mutate(rng, encode(random_message(rng)))
        elif r < 0.9:
            line = bytes(rng.randrange(256) for _ in range(rng.randint(0, 40))) + rng.choice([b"\r", b"\a"])
        else:
            line = mutate(rng, rng.choice([b"z\r", b"Z\r", b"F00\r", b"FA0\r", b"V1013\r", b"NEMU1\r", b"\r", b"\a"]))
        malformed = events.status.malformed
        msg = check_line(line, events, f"seed {SEED}, line {k}")
        kinds["frame" if msg is not None else "malformed" if events.status.malformed > malformed else "event"] += 1
    assert kinds["frame"] > 1000 and kinds["malformed"] > 50_000 and kinds["event"] > 1000, kinds
    assert "malformed line b'" in events.status.last_malformed  # shown as an escaped bytes literal
    assert events.status.last_malformed.isascii() and events.status.last_malformed.isprintable()


def test_the_issue_line_t18211_is_one_malformed_line():
    events = Events()
    assert take_line(b"t18211\r", events.status) is None
    assert events.status.malformed == 1 and events.seen == ["on_malformed"]
    assert events.status.last_malformed.endswith("malformed line b't18211\\r': 1 data bytes announced, 0 given")
    assert parse_frame(b"t18211") == "1 data bytes announced, 0 given"
    assert parse_frame(b"t1 8100") == "the id or the DLC is not hexadecimal"  # int(" 18", 16) would take it


class FakePort:
    """The serial port under StatusSlcanBus._read_raw: a byte stream handed out in random chunks."""

    def __init__(self, data: bytes, rng: random.Random):
        self.data, self.rng = bytearray(data), rng

    @property
    def in_waiting(self) -> int:
        return min(len(self.data), self.rng.randint(0, 50))

    def read(self, n: int) -> bytes:
        n = min(n, len(self.data), self.rng.randint(1, n))
        out = bytes(self.data[:n])
        del self.data[:n]
        return out


def test_the_stream_reader_splits_lines_at_any_chunking():
    """Frames and garbage in one byte stream, read in random chunks: each frame comes out whole, in order, and
    every garbled line is one malformed line, an over-long one included."""
    rng = random.Random(SEED)
    stream, frames, garbled = bytearray(), [], 0
    for _ in range(3000):
        if rng.random() < 0.7:
            msg = random_message(rng)
            frames.append(msg.arbitration_id)
            stream += encode(msg)
        else:
            stream += rng.choice([b"t18211\r", b"\xff\x00junk\r", b"tXYZ0\r", b"T1FFFFFFF9\r"])
            garbled += 1
    stream += b"A" * (MAX_LINE + 10)  # no terminator: one line of MAX_LINE bytes, then the rest
    bus = StatusSlcanBus.__new__(StatusSlcanBus)  # the reader alone: no port opened
    bus._buffer, bus._queue = bytearray(), queue.SimpleQueue()
    bus.serialPortOrig = FakePort(bytes(stream), rng)
    bus.status = AdapterStatus("/dev/fuzz", lambda kind, detail: None)
    bus.status_poll = None
    got = []
    while bus.serialPortOrig.data or bus._buffer:
        msg, _ = bus._recv_internal(0.0)
        if msg is not None:
            got.append(msg.arbitration_id)
        if not bus.serialPortOrig.data and len(bus._buffer) < MAX_LINE:
            break  # the unterminated tail waits for its CR
    assert got == frames, f"seed {SEED}"
    assert bus.status.malformed == garbled + 1, f"seed {SEED}"


@pytest.mark.parametrize("line", [b"t12", b"t1234", b"t123F", b"T200000008", b"r8001", b"d1239", b"t1231GG"])
def test_bad_frames_say_why(line):
    assert isinstance(parse_frame(line), str)

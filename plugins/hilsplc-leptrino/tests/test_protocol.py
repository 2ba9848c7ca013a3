"""Tests of the Leptrino framing and the incremental decoder (no port needed)."""
from __future__ import annotations

import random
import struct

import pytest

from hilsplc_leptrino import messages as msg
from hilsplc_leptrino.protocol import MAX_BODY, NAK_BODY, Decoder, bcc, command, encode


def measurement(*counts: int, status: int = 0) -> bytes:
    return msg.measurement_body(counts or (1, 2, 3, 4, 5, 6), status)


# --------------------------------------------------------------------------- encoding

@pytest.mark.parametrize("cmd, wire", [
    (msg.INFO, "10 02 04 ff 2a 00 10 03 d2"),
    (msg.RATED, "10 02 04 ff 2b 00 10 03 d3"),
    (msg.START, "10 02 04 ff 32 00 10 03 ca"),
    (msg.STOP, "10 02 04 ff 33 00 10 03 cb"),
])
def test_command_frames_match_the_vendor_bytes(cmd, wire):
    assert command(cmd).hex(" ") == wire


def test_a_dle_in_the_body_is_doubled_and_not_counted_in_the_bcc():
    body = bytes((6, 0xFF, 0x32, 0, 0x10, 0x03))
    frame = encode(body)
    assert frame == b"\x10\x02\x06\xff\x32\x00\x10\x10\x03\x10\x03" + bytes((bcc(body),))
    want = 0
    for b in body:
        want ^= b
    assert bcc(body) == want ^ 0x03


@pytest.mark.parametrize("n", [0, 1, 2, 3, 7, 8, 9, 20, 255])
def test_bcc_is_the_xor_of_every_byte(n):
    rng = random.Random(n)
    body = bytes(rng.randrange(256) for _ in range(n))
    want = 0x03
    for b in body:
        want ^= b
    assert bcc(body) == want


# --------------------------------------------------------------------------- decoding

def test_decodes_frames_in_any_chunking():
    bodies = [measurement(i, -i, 0x1010, 0x0310, 4, 5) for i in range(50)]
    stream = b"".join(encode(b) for b in bodies)
    rng = random.Random(1)
    for _ in range(20):
        d = Decoder()
        got, i = [], 0
        while i < len(stream):
            k = rng.randint(1, 40)
            got += d.feed(stream[i:i + k])
            i += k
        assert got == bodies
        assert d.error_count == 0 and d.frames == 50


def test_byte_by_byte():
    d = Decoder()
    frame = encode(measurement(0x10, 0x1003, 3, 0, 0, 0x1010))
    got = [b for byte in frame * 3 for b in d.feed(bytes((byte,)))]
    assert got == [measurement(0x10, 0x1003, 3, 0, 0, 0x1010)] * 3


def test_stuffed_dle_before_an_etx_data_byte_is_not_the_end():
    # read_until(b"\x10\x03") would stop inside this body: 10 10 03 is a data DLE, then data 03
    body = msg.header(6, msg.START) + b"\x10\x03"
    assert Decoder().feed(encode(body)) == [body]


def test_nak():
    d = Decoder()
    assert d.feed(b"\x10\x15" + encode(measurement())) == [NAK_BODY, measurement()]
    assert d.naks == 1 and d.error_count == 0


def errors_after(data: bytes) -> dict[str, int]:
    d = Decoder()
    good = measurement(7, 7, 7, 7, 7, 7)
    assert d.feed(data + encode(good)) == [good]      # the next good frame is always recovered
    return {k: v for k, v in d.errors.items() if v}


def test_bad_bcc_is_counted():
    frame = bytearray(encode(measurement()))
    frame[-1] ^= 0x55
    assert errors_after(bytes(frame)) == {"bad_bcc": 1}


def test_length_byte_that_does_not_match():
    body = bytearray(measurement())
    body[0] = 19
    assert errors_after(encode(bytes(body))) == {"bad_length": 1}
    assert errors_after(encode(b"\x02\xff")) == {"bad_length": 1}     # shorter than its header


def test_frame_too_long():
    assert errors_after(b"\x10\x02" + bytes(300)) == {"too_long": 1}
    body = bytes((0,)) * (MAX_BODY + 1)
    assert errors_after(encode(body)) == {"too_long": 1}


def test_dle_followed_by_an_unexpected_byte():
    assert errors_after(b"\x10\x02\x14\xff\x32\x00\x10\x07") == {"bad_escape": 1}


def test_frame_cut_short_by_a_new_one():
    assert errors_after(encode(measurement())[:9]) == {"bad_escape": 1}


def test_garbage_between_frames_is_one_count_per_run():
    d = Decoder()
    good = encode(measurement())
    got = d.feed(good + b"abc" + good)
    got += d.feed(b"def")
    got += d.feed(b"ghi" + good + b"\x10\x07" + good)
    assert len(got) == 4
    assert d.errors["garbage"] == 3 and d.garbage_bytes == 11
    assert d.error_count == 3


def test_a_frame_starting_inside_a_damaged_one_is_found():
    good = measurement(9, 8, 7, 6, 5, 4)
    damaged = b"\x10\x02\x14\xff\x32"          # a header, then the good frame begins: DLE DLE would be data
    d = Decoder()
    assert d.feed(damaged + b"\x10" + encode(good)) == [good]
    assert d.error_count >= 1


def test_memory_stays_bounded():
    d = Decoder()
    for _ in range(1000):
        d.feed(b"\x10\x02" + b"\x10\x10" * 50)
    assert len(d._carry) <= 2 * MAX_BODY + 4


# --------------------------------------------------------------------------- replies

def test_reply_layouts_round_trip():
    info = msg.parse_info(msg.info_body("PFS080YS102U6", "AB123456", "1.20", "001200"))
    assert (info.model, info.serial, info.firmware, info.rate) == ("PFS080YS102U6", "AB123456", "1.20", 1200.0)
    short = msg.parse_info(msg.info_body("PFS055YA251U6", "X1", "1.13", None))
    assert len(msg.info_body("M", "S", "F", None)) == 32 and short.rate is None and short.rate_text == ""
    rated = (200.0, 200.0, 400.0, 8.0, 8.0, 8.0)
    assert msg.parse_rated(msg.rated_body(rated)) == rated
    with pytest.raises(ValueError, match="Fz=0.0"):
        msg.parse_rated(msg.rated_body((1.0, 1.0, 0.0, 1.0, 1.0, 1.0)))
    with pytest.raises(ValueError, match="30 bytes"):
        msg.parse_info(bytes(30))
    body = msg.measurement_body((1, -2, 3, 40000, -40000, 6), 0x24)
    assert msg.counts_of(body) == (1, -2, 3, 32767, -32768, 6) and body[18] == 0x24
    assert msg.status_text(0x04) == "overload (status 0x04)"
    assert msg.status_text(0x26) == "sensor error, overload, external input (status 0x26)"


# --------------------------------------------------------------------------- fuzz

def _mutate(rng: random.Random, frame: bytes) -> bytes:
    b = bytearray(frame)
    op = rng.randrange(6)
    if op == 0:                                     # flip a bit
        i = rng.randrange(len(b))
        b[i] ^= 1 << rng.randrange(8)
    elif op == 1:                                   # truncate
        del b[rng.randrange(1, len(b)):]
    elif op == 2:                                   # drop a byte
        del b[rng.randrange(len(b))]
    elif op == 3:                                   # insert a byte (often a DLE)
        b.insert(rng.randrange(len(b) + 1), rng.choice((0x10, 0x02, 0x03, rng.randrange(256))))
    elif op == 4:                                   # duplicate a slice
        i = rng.randrange(len(b))
        b[i:i] = b[i:i + rng.randint(1, 6)]
    else:                                           # wrong length byte
        b[2] = (b[2] + rng.randint(1, 255)) & 0xFF
    return bytes(b)


@pytest.mark.no_cover
@pytest.mark.slow
def test_fuzz_random_and_mutated_frames():
    """110,000 items: valid frames, mutated frames, random bytes, fed in random chunks.

    No crash, no hang, bounded memory, and every valid frame is recovered, in order, except where
    the junk just before it ends like a frame whose missing BCC is, by chance, the valid frame's
    first byte (DLE): no decoder can tell that apart. The test checks that each loss is exactly
    that case (the junk followed by one DLE decodes as a frame), and that losses are rare.
    """
    rng = random.Random(20261215)
    pieces: list[bytes] = []
    valid: list[tuple[bytes, bytes]] = []           # (body, the piece just before its frame)
    for n in range(110_000):
        kind = rng.random()
        counts = [rng.choice((0x10, 0x1010, 0x0310, 0x1003, rng.randrange(-32768, 32768))) for _ in range(6)]
        body = msg.measurement_body(tuple(counts), rng.randrange(256))
        if kind < 0.5:
            valid.append((body, pieces[-1] if pieces else b""))
            pieces.append(encode(body))
        elif kind < 0.85:
            pieces.append(_mutate(rng, encode(body)))
        else:
            pieces.append(bytes(rng.randrange(256) for _ in range(rng.randint(1, 30))))
        if n % 1000 == 0:                           # now and then a long run of noise
            pieces.append(rng.randbytes(rng.randint(100, 700)))
    stream = b"".join(pieces)
    d = Decoder()
    got: list[bytes] = []
    i = 0
    while i < len(stream):
        k = rng.randint(1, 300)
        got += d.feed(stream[i:i + k])
        i += k
        assert len(d._carry) <= 2 * MAX_BODY + 4
    assert all(len(g) >= 4 and g[0] == len(g) for g in got if g)
    found = 0
    lost: list[int] = []                             # valid frames not found in order in got
    for g in got:
        ahead = [b for b, _ in valid[found:found + 4]]
        if g in ahead:
            skipped = ahead.index(g)
            lost += range(found, found + skipped)
            found += skipped + 1
    lost += range(found, len(valid))
    print(f"{len(valid)} valid frames, {len(lost)} lost, {d.error_count} errors counted")
    for k in lost:
        before = valid[k][1]
        assert before.endswith(b"\x10\x03") and Decoder().feed(before + b"\x10"), \
            f"valid frame {k} lost after {before.hex(' ')}"
    assert len(lost) <= len(valid) * 1e-4
    assert d.error_count > 10_000 and d.frames == len(got) - d.naks


def test_a_cut_frame_does_not_hide_the_next_one():
    # the recovery rule the fuzz test relies on: after a cut frame, rescan from inside it
    good = measurement()
    cut = encode(measurement())[:-3]               # ends with the body: DLE ETX BCC missing
    assert Decoder().feed(cut + encode(good)) == [good]
    assert struct.unpack_from("<6h", good, 4) == (1, 2, 3, 4, 5, 6)

"""The CiA 402 helpers and the frame decoder: known frames, and a fuzz of 100,000 random frames."""
from __future__ import annotations

import random
import struct

from hilsplc_cia402 import cia402 as c


def test_state_names_of_the_statusword_patterns():
    assert c.state_name(0x0027) == "OPERATION ENABLED" and c.state_name(0x1637) == "OPERATION ENABLED"
    assert c.state_name(0x0007) == "QUICK STOP ACTIVE" and c.state_name(0x0040) == "SWITCH ON DISABLED"
    assert c.state_name(0x0021) == "READY TO SWITCH ON" and c.state_name(0x0023) == "SWITCHED ON"
    assert c.state_name(0x0008) == "FAULT" and c.state_name(0x000F) == "FAULT REACTION ACTIVE"
    assert c.is_fault(0x0218) and not c.is_fault(0x0027)


def test_emcy_texts_and_the_consumer_entry():
    assert c.emcy_text(0x2310) == "continuous over-current" and c.emcy_text(0x2399) == "current"
    assert c.emcy_text(0x8130) == "heartbeat or life guard error" and c.emcy_text(0x0123) == "unknown error"
    assert c.consumer_heartbeat_entry(0x7F, 300) == 0x007F012C
    assert c.RPDO1.pack(0x0F, -2) == bytes.fromhex("0f00feffffff")


def test_known_frames_are_decoded():
    d = c.FrameDecoder(2)
    d.feed(0x182, struct.pack("<Hi", 0x0627, -1234), 1.0)
    d.feed(0x282, struct.pack("<i", 99999), 1.5)
    d.feed(0x702, b"\x05", 2.0)
    d.feed(0x082, bytes.fromhex("1023 01 0000000000"), 3.0)
    assert d.tpdo1 == (0x0627, -1234, 1.0) and d.tpdo2 == (99999, 1.5) and d.heartbeat == (5, 2.0)
    assert d.emcy == (0x2310, 0x01, 3.0)
    d.feed(0x082, bytes(8), 4.0)                                  # error reset
    assert d.emcy is None and d.emcy_count == 2 and d.malformed == 0
    d.feed(0x183, struct.pack("<Hi", 0x0008, 0), 5.0)             # another node's TPDO
    d.feed(0x182, b"\x27", 5.0)                                   # too short
    assert d.tpdo1 == (0x0627, -1234, 1.0) and d.malformed == 1


def test_fuzz_100k_random_frames():
    rng = random.Random(402)
    d = c.FrameDecoder(2)
    ids = (0x182, 0x282, 0x082, 0x702, 0x080, 0x000, 0x582, 0x7FF)
    for k in range(100_000):
        can_id = rng.choice(ids) if k % 2 else rng.randrange(0x800)
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(9)))
        d.feed(can_id, data, float(k))
        if can_id == 0x182 and len(data) >= 6:
            assert d.tpdo1 == (*struct.unpack_from("<Hi", data), float(k))
        if d.tpdo1 is not None:
            assert 0 <= d.tpdo1[0] <= 0xFFFF and -(2**31) <= d.tpdo1[1] < 2**31
        if d.heartbeat is not None:
            assert 0 <= d.heartbeat[0] <= 0x7F
    assert d.tpdo1_count > 1000 and d.emcy_count > 100 and d.malformed > 1000

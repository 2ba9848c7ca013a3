"""CAN simple encoding against the notes' test vector; the decoder under 100,000 random frames."""
from __future__ import annotations

import random
import struct

import pytest

from hilsplc_odrive import protocol as p


def test_the_notes_test_vector():
    assert p.frame_id(1, p.SET_INPUT_VEL) == 0x02D
    assert p.set_input_vel(-2.5, 0.25) == bytes.fromhex("00 00 20 c0 00 00 80 3e")


def test_ids_split_and_range():
    assert p.split_id(p.frame_id(0x3F, p.HEARTBEAT)) == (0x3F, p.HEARTBEAT)
    with pytest.raises(ValueError, match="out of range"):
        p.frame_id(0x40, 1)


def test_heartbeat_and_encoder_decode():
    assert p.decode(p.HEARTBEAT, p.heartbeat(0x40, 8, 0, True)) == p.Heartbeat(0x40, 8, 0, True)
    assert p.decode(p.ENCODER_ESTIMATES, p.encoder_estimates(1.5, -2.0)) == p.EncoderEstimates(1.5, -2.0)
    assert p.decode(p.SET_INPUT_VEL, b"\x00" * 8) is None


@pytest.mark.parametrize(("cmd", "data", "why"), [
    (p.HEARTBEAT, b"\x00" * 3, "heartbeat of 3 bytes"),
    (p.ENCODER_ESTIMATES, b"\x00" * 4, "encoder estimates of 4 bytes"),
    (p.ENCODER_ESTIMATES, struct.pack("<ff", float("nan"), 0.0), "not finite"),
])
def test_bad_payloads_are_frame_errors(cmd, data, why):
    with pytest.raises(p.FrameError, match=why):
        p.decode(cmd, data)


def test_axis_error_text_names_common_bits_and_shows_the_rest():
    assert p.axis_error_text(0) == "none"
    assert p.axis_error_text(0x40 | 0x800) == "MOTOR_FAILED | WATCHDOG_TIMER_EXPIRED"
    assert p.axis_error_text(0x80000000) == "0x80000000"


@pytest.mark.slow
@pytest.mark.no_cover
def test_fuzz_the_decoder_with_100000_random_frames():
    rng = random.Random(1234)
    kinds = {"hb": 0, "enc": 0, "none": 0, "bad": 0}
    for _ in range(100_000):
        cmd = rng.choice((p.HEARTBEAT, p.ENCODER_ESTIMATES, rng.randrange(32)))
        data = rng.randbytes(rng.randrange(9))
        try:
            value = p.decode(cmd, data)
        except p.FrameError:
            kinds["bad"] += 1
            continue
        if isinstance(value, p.Heartbeat):
            kinds["hb"] += 1
        elif isinstance(value, p.EncoderEstimates):
            assert value.pos == value.pos and value.vel == value.vel
            kinds["enc"] += 1
        else:
            assert value is None
            kinds["none"] += 1
    assert all(kinds.values()), kinds

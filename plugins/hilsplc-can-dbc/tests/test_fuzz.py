"""Fuzz: 100,000 seeded random frames through the receive path (RxDecoder): no crash, no hang, finite values."""
from __future__ import annotations

import math
import random

from hilsplc.testing import standalone
from hilsplc_can_dbc import DbcDevice
from hilsplc_can_dbc.decoder import RxDecoder
from hilsplc_can_dbc.emulator import EXAMPLE_DBC

from .conftest import SENSOR

FRAMES = 100_000


def test_random_frames_never_crash_the_decoder_and_leave_finite_values():
    dev, _, _ = standalone(DbcDevice, period=0.01, name="dbc", dbc=str(EXAMPLE_DBC), inputs=SENSOR)
    dec = RxDecoder(dev.plan.rx, tuple(dev.plan.inputs))
    rng = random.Random(20261215)
    ids = (0x181, 0x181, 0x181, 0x201, 0x000, 0x7FF, 0x1FFFFFFF)
    for _ in range(FRAMES):
        frame_id = rng.choice(ids)
        extended = rng.random() < 0.1
        length = 8 if rng.random() < 0.7 else rng.randrange(0, 65)  # CAN FD lengths too
        data = rng.randbytes(length)
        if data and rng.random() < 0.5:  # a known multiplexer value half the time, so the signals get decoded
            data = bytes([rng.randrange(2)]) + data[1:]
        dec.feed(frame_id, extended, data, ignore=rng.random() < 0.01)
    assert dec.frames > FRAMES // 3  # many frames were of the received message, so the decoder was exercised
    assert dec.bad_dlc > 0 and dec.out_of_range > 0  # random Fx/Fz raw values leave the DBC's +-300 N
    assert dec.frames >= dec.bad_dlc + dec.corrupt
    assert all(math.isfinite(v) for v in dec.values)
    assert all(math.isfinite(s) for s in dec.stamps)  # every input (both multiplexer channels) was decoded
    assert max(abs(v) for v in dec.values) <= 327.68  # the raw range of a 16-bit signal at factor 0.01

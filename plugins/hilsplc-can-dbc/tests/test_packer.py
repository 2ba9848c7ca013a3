"""The fast encoder gives exactly cantools' bytes, for the fast path and the fallback."""
from __future__ import annotations

import random

import cantools
import pytest

from hilsplc_can_dbc.emulator import EXAMPLE_DBC
from hilsplc_can_dbc.packer import packer


@pytest.mark.parametrize("big_endian", [False, True])
def test_packer_equals_cantools_encode(tmp_path, big_endian):
    text = EXAMPLE_DBC.read_text()
    if big_endian:  # Motorola signals: the cantools fallback
        text = text.replace("0|16@1- (0.01,0) [-30|30]", "7|16@0- (0.01,0) [-30|30]")
    path = tmp_path / "x.dbc"
    path.write_text(text)
    m = cantools.database.load_file(str(path)).get_message_by_name("WheelCommand")
    assert m.get_signal_by_name("omega_cmd").byte_order == ("big_endian" if big_endian else "little_endian")
    encode = packer(m)
    rng = random.Random(7)
    for _ in range(5000):
        values = {"omega_cmd": rng.uniform(-30.0, 30.0), "Enable": rng.randrange(2), "Counter": rng.randrange(256)}
        if rng.random() < 0.1:
            values["omega_cmd"] = round(values["omega_cmd"], 2)  # exact multiples of the scale
        assert encode(values) == m.encode(values, scaling=True, strict=False), values


def test_the_layout_gives_cantools_bytes_with_fixed_signals():
    from hilsplc_can_dbc.packer import layout
    m = cantools.database.load_file(str(EXAMPLE_DBC)).get_message_by_name("WheelCommand")
    rng = random.Random(11)
    for _ in range(2000):
        fixed = {"Enable": rng.randrange(2), "Counter": rng.randrange(256)}
        base, fields = layout(m, ["omega_cmd"], fixed)
        v = rng.uniform(-30.0, 30.0)
        scale, offset, start, mask = fields[0]
        raw = base | (round((v - offset) / scale) & mask) << start
        assert raw.to_bytes(m.length, "little") == m.encode({"omega_cmd": v, **fixed}, scaling=True, strict=False)


def test_the_layout_is_none_for_a_message_cantools_encodes(tmp_path):
    from hilsplc_can_dbc.packer import layout
    path = tmp_path / "x.dbc"
    path.write_text(EXAMPLE_DBC.read_text().replace("0|16@1- (0.01,0) [-30|30]", "7|16@0- (0.01,0) [-30|30]"))
    m = cantools.database.load_file(str(path)).get_message_by_name("WheelCommand")
    assert layout(m, ["omega_cmd"], {"Enable": 0, "Counter": 0}) is None

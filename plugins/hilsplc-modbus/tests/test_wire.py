"""The wire: the CRC against pymodbus's, strict matching of RTU replies (hunting past a stale or corrupt frame),
and late replies drained after a timeout so that an old reply never answers a new request."""
from __future__ import annotations

import os
import select
import sys
import threading
from collections.abc import Iterator

import pytest
import serial
from pymodbus.framer import FramerRTU

from hilsplc.testing import close_fds, open_raw_pty
from hilsplc_modbus.emulator import ModbusEmulator
from hilsplc_modbus.wire import ExceptionReply, RtuWire, TcpWire, Timeout, crc16, read_request, registers, write_request

pytestmark = [pytest.mark.realtime, pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a pty")]


def test_crc_is_pymodbus_crc():
    for frame in (b"\x01\x03\x00\x00\x00\x01", b"\x02\x10\x00\x64\x00\x02\x04\x00\x00\x03\xe8", bytes(range(40))):
        assert crc16(frame) == FramerRTU.compute_CRC(frame).to_bytes(2, "big")


@pytest.fixture
def rtu() -> Iterator[tuple[ModbusEmulator, RtuWire]]:
    with ModbusEmulator(physics=False, force=1.5) as emu:
        ser = serial.serial_for_url(emu.port, baudrate=115200, timeout=0.2, exclusive=True)
        try:
            yield emu, RtuWire(ser, 115200, 0.2)
        finally:
            ser.close()


def test_rtu_reads_writes_and_exception_replies(rtu):
    emu, wire = rtu
    assert registers(wire.transact(1, read_request(4, 0, 1))) == [150]
    assert wire.transact(2, write_request("holding", 100, [0, 1000]))[:5] == b"\x10\x00\x64\x00\x02"
    assert emu.registers(2, "holding", 100, 2) == [0, 1000]
    with pytest.raises(ExceptionReply) as info:
        wire.transact(1, read_request(4, 50, 1))              # not in the map: illegal data address
    assert info.value.code == 2 and str(info.value) == "exception 2 (illegal data address)"
    emu.set_mode(2, exception=6)
    with pytest.raises(ExceptionReply, match="exception 6 .server device busy."):
        wire.transact(2, read_request(4, 200, 2))
    emu.set_mode(2, exception=0, silent=True)
    with pytest.raises(Timeout):
        wire.transact(2, read_request(4, 200, 2))


@pytest.mark.parametrize("registers_", [[111], [0, 111]], ids=["fc6", "fc16"])
def test_a_late_reply_never_answers_the_next_request(rtu, registers_):
    """The drive replies 0.3 s late (timeout 0.2 s): the write of A times out; the write of B that follows must
    not take A's late reply (FC 16 echoes only address and quantity: equal for A and B) as its own: when it
    returns, the server has really written B."""
    emu, wire = rtu
    emu.set_mode(2, slow=0.3)
    with pytest.raises(Timeout):
        wire.transact(2, write_request("holding", 100, registers_))
    emu.set_mode(2, slow=0.0)
    b = [222] if len(registers_) == 1 else [0, 222]
    wire.transact(2, write_request("holding", 100, b))
    assert emu.registers(2, "holding", 100, len(b)) == b     # B's own reply, not A's late one
    assert wire.drained >= 8                                   # A's late echo was drained
    assert registers(wire.transact(2, read_request(3, 100, len(b)))) == b


class StaleSlave:
    """A pty peer that answers every request with junk first: a frame of another unit, one with a bad CRC, an
    echo of another value, then the right reply."""

    def __init__(self) -> None:
        self.master, self.slave, self.port = open_raw_pty()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self) -> None:
        while not self.stop.is_set():
            r, _, _ = select.select([self.master], [], [], 0.05)
            if not r:
                continue
            try:
                req = os.read(self.master, 256)
            except OSError:
                return
            if len(req) < 8:
                continue
            other = b"\x07" + req[1:6]
            bad = bytearray(req[:6] + crc16(req[:6]))
            bad[-1] ^= 0xFF
            wrong_value = req[:4] + b"\x00\x63"
            good = req[:6]
            junk = other + crc16(other) + bytes(bad) + wrong_value + crc16(wrong_value)
            os.write(self.master, junk + good + crc16(good))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2)
        close_fds(self.master, self.slave)


def test_replies_that_do_not_match_are_skipped():
    slave = StaleSlave()
    ser = serial.serial_for_url(slave.port, baudrate=115200, timeout=0.5)
    try:
        wire = RtuWire(ser, 115200, 0.5)
        assert wire.transact(2, write_request("holding", 100, [0x1234])) == b"\x06\x00\x64\x12\x34"
        assert wire.discarded >= 24
    finally:
        ser.close()
        slave.close()


def test_tcp_matches_by_transaction_id():
    with ModbusEmulator(tcp=True, physics=False, force=2.0) as emu:
        wire = TcpWire("127.0.0.1", emu.tcp_port, 0.2)
        try:
            emu.set_mode(1, slow=0.3)
            with pytest.raises(Timeout):
                wire.transact(1, read_request(4, 0, 1))
            emu.set_mode(1, slow=0.0)
            emu.force = 3.0
            assert registers(wire.transact(1, read_request(4, 0, 1))) == [300]   # not the late 200
            assert wire.discarded > 0                                               # the late reply, tid 1
        finally:
            wire.close()

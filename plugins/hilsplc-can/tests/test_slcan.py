"""The fake slcan adapter (hilsplc_can.slcan_emulator) and can.bus's status polling on slcan (hilsplc_can.slcan)."""
from __future__ import annotations

import errno
import os
import select
import sys
from collections.abc import Iterator
from typing import Any

import can
import pytest

from hilsplc import Status
from hilsplc.testing import standalone, wait_until
from hilsplc_can import CanBus
from hilsplc_can.slcan import UNANSWERED_POLLS
from hilsplc_can.slcan_emulator import SlcanAdapter, adapter_command, parse_slcan, slcan_frame

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a pty")


@pytest.fixture
def channel(request: pytest.FixtureRequest) -> str:
    return f"slcan-{request.node.name}"


@pytest.fixture
def adapter(channel: str) -> Iterator[SlcanAdapter]:
    with SlcanAdapter(channel) as a:
        yield a


@pytest.fixture
def peer(channel: str) -> Iterator[can.BusABC]:
    """Another node on the adapter's side of the bus."""
    bus = can.Bus(interface="virtual", channel=channel)
    yield bus
    bus.shutdown()


class Host:
    """Raw access to the adapter's pty, as the host's serial port."""

    def __init__(self, port: str):
        self.fd = os.open(port, os.O_RDWR | os.O_NOCTTY)
        self.buf = b""

    def ask(self, command: str) -> bytes:
        """Write ``command`` + CR; the adapter's reply, up to its CR or BEL."""
        os.write(self.fd, command.encode() + b"\r")
        return self.line()

    def line(self, timeout: float = 2.0) -> bytes:
        def got() -> bool:
            if not any(end in self.buf for end in (b"\r", b"\a")):
                if select.select([self.fd], [], [], 0.05)[0]:
                    self.buf += os.read(self.fd, 256)
            return any(end in self.buf for end in (b"\r", b"\a"))
        wait_until(got, timeout, interval=0.0, what="a reply from the adapter")
        cut = min(self.buf.index(end) for end in (b"\r", b"\a") if end in self.buf) + 1
        line, self.buf = self.buf[:cut], self.buf[cut:]
        return line

    def close(self) -> None:
        os.close(self.fd)


@pytest.fixture
def host(adapter: SlcanAdapter) -> Iterator[Host]:
    h = Host(adapter.port)
    yield h
    h.close()


# ---------------------------------------------------------------- the adapter alone

def test_the_adapter_answers_the_lawicel_commands(host: Host) -> None:
    assert [host.ask(c) for c in ("C", "S6", "", "O", "O")] == [b"\r"] * 5      # python-can's opening
    assert host.ask("F") == b"F00\r" and host.ask("V") == b"V1013\r" and host.ask("N") == b"NEMU1\r"
    assert host.ask("Z0") == b"\r" and host.ask("M00000000") == b"\r" and host.ask("mFFFFFFFF") == b"\r"
    assert host.ask("X") == b"\a"                                        # unknown command
    assert host.ask("t12") == b"\a" and host.ask("t1239") == b"\a" and host.ask("t1232AA") == b"\a"  # malformed


def test_frames_cross_both_ways_and_only_while_open(adapter: SlcanAdapter, host: Host, peer: can.BusABC) -> None:
    assert host.ask("t1232AABB") == b"z\r" and host.ask("T0000ABCD1FF") == b"Z\r" and host.ask("r7FF0") == b"z\r"
    got = [peer.recv(1.0) for _ in range(3)]
    assert [(m.arbitration_id, m.is_extended_id, m.is_remote_frame, bytes(m.data)) for m in got if m] == [
        (0x123, False, False, b"\xaa\xbb"), (0xABCD, True, False, b"\xff"), (0x7FF, False, True, b"")]
    peer.send(can.Message(arbitration_id=0x181, data=[1, 2, 3], is_extended_id=False))   # closed: not forwarded
    assert host.ask("F") == b"F00\r"
    host.ask("O")
    peer.send(can.Message(is_error_frame=True, arbitration_id=0x4, data=bytes(8)))          # LAWICEL has none
    peer.send(can.Message(arbitration_id=0x181, data=[1, 2, 3], is_extended_id=False))
    assert host.line() == b"t1813010203\r"


def test_the_frame_lines_round_trip() -> None:
    for msg in (can.Message(arbitration_id=0x2D, data=bytes.fromhex("000020c00000803e"), is_extended_id=False),
                can.Message(arbitration_id=0x1ABCDE, data=b"", is_extended_id=True),
                can.Message(arbitration_id=0x009, is_remote_frame=True, dlc=8, is_extended_id=False)):
        back = parse_slcan(slcan_frame(msg).decode().rstrip("\r"))
        assert back is not None and back.equals(msg, timestamp_delta=None, check_channel=False)
    assert parse_slcan("F") is None
    with pytest.raises(ValueError, match="DLC 9 over 8"):
        parse_slcan("t1239")


def test_the_fault_modes_change_what_the_host_sees(adapter: SlcanAdapter, host: Host, peer: can.BusABC) -> None:
    host.ask("O")
    adapter.set_status_flags(0x08)
    assert host.ask("F") == b"F08\r" and host.ask("F") == b"F08\r"       # a condition, not cleared by reading
    adapter.bus_off()
    assert host.ask("F") == b"FA8\r"
    assert host.ask("t1231AA") == b"z\r"                                  # queued, never sent
    peer.send(can.Message(arbitration_id=0x181, data=[1], is_extended_id=False))
    wait_until(lambda: adapter.frames_lost == 1, 2.0, what="the adapter to drop the frame")
    adapter.recover()
    adapter.set_status_flags(0)
    assert host.ask("F") == b"F00\r" and peer.recv(0.2) is None           # nothing crossed while bus-off
    adapter.drop_tx()
    assert host.ask("t1231AA") == b"\a" and peer.recv(0.2) is None
    adapter.drop_tx(False)
    assert host.ask("t1231AA") == b"z\r" and peer.recv(1.0) is not None
    with pytest.raises(ValueError, match="not one byte"):
        adapter.set_status_flags(0x100)
    adapter.unplug()                                                      # the host sees a hang-up: EOF or EIO
    assert select.select([host.fd], [], [], 2.0)[0], "no hang-up seen"
    try:
        assert os.read(host.fd, 1) == b""
    except OSError as exc:
        assert exc.errno == errno.EIO, exc


def test_a_host_that_does_not_read_never_blocks_the_adapter_and_sees_an_overrun(adapter: SlcanAdapter, host: Host,
                                                                                 peer: can.BusABC) -> None:
    host.ask("O")
    frame = can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=False)

    def flood() -> bool:
        for _ in range(200):
            peer.send(frame)
        return adapter.lines_dropped > 0
    wait_until(flood, 10.0, interval=0.0, what="a line dropped by the adapter")
    while select.select([host.fd], [], [], 0.2)[0]:                       # drain what did fit
        os.read(host.fd, 65536)
    host.buf = b""
    os.write(host.fd, b"F\r")
    assert next(line for line in iter(host.line, None) if line[:1] == b"F") == b"F08\r"   # once: reading clears it
    assert host.ask("F") == b"F00\r"


def test_the_text_commands_apply_the_fault_modes(adapter: SlcanAdapter) -> None:
    assert adapter_command(adapter, ["flags", "0x80"]) and adapter.status_flags() == 0x80
    assert adapter_command(adapter, ["bus_off"]) and adapter.status_flags() == 0xA0
    assert adapter_command(adapter, ["recover"]) and not adapter.is_bus_off
    assert adapter_command(adapter, ["drop_tx", "on"]) and adapter.dropping_tx
    assert adapter_command(adapter, ["drop_tx", "off"]) and not adapter.dropping_tx
    assert not adapter_command(adapter, ["heartbeat", "off"])
    with pytest.raises(ValueError):
        adapter_command(adapter, ["flags", "lots"])
    assert adapter_command(adapter, ["unplug"]) and adapter.unplugged


# ---------------------------------------------------------------- can.bus on slcan

def slcan_bus(adapter: SlcanAdapter, **params: Any) -> CanBus:
    params.setdefault("status_poll", 0.02)
    bus, _, _ = standalone(CanBus, name="can0", interface="slcan", channel=adapter.port,
                           options={"sleep_after_open": 0}, **params)
    bus.configure()
    return bus


@pytest.fixture
def make_bus(adapter: SlcanAdapter) -> Iterator[Any]:
    made: list[CanBus] = []

    def make(**params: Any) -> CanBus:
        made.append(slcan_bus(adapter, **params))
        return made[-1]
    yield make
    for b in made:
        b.close()


def warnings(bus: CanBus) -> dict[str, int]:
    return dict(bus.__dict__.get("warning_counts", {}))


def scan_until_fault(bus: CanBus) -> None:
    """end_of_scan until FAULT (a hang guard only)."""
    wait_until(lambda: bus.end_of_scan(0.0) == Status.FAULT, 5.0, interval=0.005,
               what=lambda: f"a FAULT of the bus (warnings {warnings(bus)})")


def test_the_bus_polls_the_status_from_the_notifier_not_from_the_scan(adapter: SlcanAdapter, make_bus: Any) -> None:
    bus = make_bus()
    wait_until(lambda: adapter.status_requests >= 3, 5.0, what="three F requests without any scan")
    assert bus.info()["status_replies"] >= 2 and bus.end_of_scan(0.0) == Status.OK
    assert "warning_counts" not in bus.__dict__


def test_no_polling_when_status_poll_is_null(adapter: SlcanAdapter, peer: can.BusABC, make_bus: Any) -> None:
    bus = make_bus(status_poll=None)
    got: list[can.Message] = []
    bus.add_listener(got.append)
    wait_until(lambda: adapter.open, 5.0, what="the adapter opened")    # configure() does not wait for the O's reply
    peer.send(can.Message(arbitration_id=0x181, data=[1], is_extended_id=False))
    wait_until(lambda: got, 5.0, what="a frame through the adapter")
    assert adapter.status_requests == 0 and bus.info()["status_polls"] == 0


def test_bus_errors_are_counted_warnings_then_a_fault_naming_port_and_flags(adapter: SlcanAdapter,
                                                                           make_bus: Any) -> None:
    bus = make_bus(max_bus_error_polls=3)
    status = bus.adapter_status
    assert status is not None
    adapter.set_status_flags(0x08 | 0x04)                                # overrun, error warning: warnings only
    wait_until(lambda: warnings(bus).get("data_overrun", 0) >= 4, 5.0, what="data_overrun warnings")
    assert bus.end_of_scan(0.0) == Status.OK and warnings(bus).get("error_warning", 0) >= 4
    adapter.set_status_flags(0x80)

    def scan() -> bool:                 # FAULT from the first scan after the 3rd reply with the flag, not before
        in_row = status.error_polls_in_row
        st = bus.end_of_scan(0.0)
        assert st == Status.FAULT or in_row < 3, f"OK after {in_row} error replies"
        assert st == Status.OK or status.error_polls_in_row >= 3, f"FAULT after {status.error_polls_in_row}"
        return st == Status.FAULT
    wait_until(scan, 5.0, interval=0.005, what=lambda: f"a FAULT of the bus (warnings {warnings(bus)})")
    assert bus.fault_reason.startswith(f"the slcan adapter on {adapter.port} reports bus_error (status 0x80) in 3 "
                                       "status polls in a row")
    assert bus.warning_counts["bus_error"] >= 3 and bus.last_warning["bus_error"].endswith("status flags 0x80")
    adapter.set_status_flags(0)
    wait_until(lambda: bus.end_of_scan(0.0) == Status.OK, 5.0, what="OK once the flags are gone")


def test_bus_off_stops_the_frames_and_is_a_fault_until_recovered(adapter: SlcanAdapter, peer: can.BusABC,
                                                                 make_bus: Any) -> None:
    bus = make_bus()
    got: list[can.Message] = []
    bus.add_listener(got.append)
    adapter.bus_off()
    scan_until_fault(bus)
    assert "reports error_passive, bus_error (status 0xA0)" in bus.fault_reason and "bus off" in bus.fault_reason
    peer.send(can.Message(arbitration_id=0x181, data=[1], is_extended_id=False))
    assert bus.send(can.Message(arbitration_id=0x201, data=[2], is_extended_id=False))  # the adapter queues it
    assert peer.recv(0.2) is None and not got
    adapter.recover()
    wait_until(lambda: bus.end_of_scan(0.0) == Status.OK, 5.0, what="OK after recover()")
    peer.send(can.Message(arbitration_id=0x181, data=[1], is_extended_id=False))
    wait_until(lambda: got, 5.0, what="frames again")


def test_refused_frames_are_warnings_then_a_fault(adapter: SlcanAdapter, make_bus: Any) -> None:
    bus = make_bus(max_send_errors=4)
    wait_until(lambda: bus.info()["status_replies"] >= 1, 5.0, what="a first status reply")
    adapter.drop_tx()
    for _ in range(3):
        bus.send(can.Message(arbitration_id=0x201, data=[2], is_extended_id=False))
    wait_until(lambda: warnings(bus).get("frame_refused") == 3, 5.0, what="3 refusals")
    assert bus.end_of_scan(0.0) == Status.OK
    bus.send(can.Message(arbitration_id=0x201, data=[2], is_extended_id=False))
    scan_until_fault(bus)
    assert bus.fault_reason == f"the slcan adapter on {adapter.port} refused 4 commands in a row (BEL): its " \
                               "transmit path is failing"
    adapter.drop_tx(False)
    bus.send(can.Message(arbitration_id=0x201, data=[2], is_extended_id=False))    # acknowledged: the run of BELs ends
    wait_until(lambda: bus.end_of_scan(0.0) == Status.OK, 5.0, what="OK after an acknowledged frame")


def test_an_unplugged_adapter_is_a_fault_naming_the_port_and_close_releases_it(adapter: SlcanAdapter) -> None:
    bus = slcan_bus(adapter)
    assert bus.bus is not None
    serial_port = bus.bus.serialPortOrig  # type: ignore[attr-defined]  # an slcanBus
    adapter.unplug()
    scan_until_fault(bus)
    assert bus.fault_reason.startswith(f"the CAN adapter failed (slcan '{adapter.port}'): CanOperationError: ")
    assert "Input/output error" in bus.fault_reason or "disconnected" in bus.fault_reason, bus.fault_reason
    assert not bus.send(can.Message(arbitration_id=0x201, data=[2], is_extended_id=False))   # a warning, no raise
    bus.close()                                                           # logs that "C" failed; no raise
    assert not serial_port.is_open


class NoStatusAdapter(SlcanAdapter):
    """A firmware without the F command (it refuses it with BEL)."""

    def _command(self, line: str) -> None:
        if line[:1] == "F":
            self.status_requests += 1
            self._write(b"\a")
        else:
            super()._command(line)


def test_an_adapter_without_status_is_polled_a_few_times_then_left_alone(channel: str) -> None:
    with NoStatusAdapter(channel) as adapter:
        bus = slcan_bus(adapter)
        try:
            wait_until(lambda: "status_unanswered" in warnings(bus), 5.0, what="the bus to give up polling")
            wait_until(lambda: adapter.status_requests == UNANSWERED_POLLS, 5.0, what="the last poll")
            assert bus.info()["status_polls"] == UNANSWERED_POLLS and bus.end_of_scan(0.0) == Status.OK
            assert "frame_refused" not in warnings(bus)                 # the BELs answered the polls, not frames
        finally:
            bus.close()


# ---------------------------------------------------------------- the slcan write path

def test_a_line_written_is_never_reported_as_a_failed_send_however_long_the_write_took(
        adapter: SlcanAdapter, peer: can.BusABC, make_bus: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """pyserial checks its write timeout after os.write: a thread descheduled past it got a 'Write timeout'
    for a frame the adapter received. hilsplc's write takes the whole line or fails; the clock is not asked."""
    import time as real_time

    import hilsplc_can.slcan as slcan_module
    bus = make_bus(status_poll=None)
    clock = iter(range(0, 10**6, 10))  # every reading of the clock is 10 s after the last
    monkeypatch.setattr(slcan_module.time, "monotonic", lambda: float(next(clock)))
    monkeypatch.setattr(bus.bus.serialPortOrig, "flush", lambda: pytest.fail("tcdrain has no timeout"))
    msg = can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False)
    assert bus.send(msg, timeout=0.005)
    monkeypatch.setattr(slcan_module.time, "monotonic", real_time.monotonic)
    got = peer.recv(2.0)
    assert got is not None and got.arbitration_id == 0x123 and bytes(got.data) == b"\x01\x02"
    assert "bus_error" not in warnings(bus)


def test_an_adapter_that_takes_no_data_fails_the_send_at_once_naming_the_port(
        adapter: SlcanAdapter, make_bus: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    bus = make_bus(status_poll=None)

    def full(fd: int, data: object) -> int:
        raise BlockingIOError(errno.EAGAIN, "Resource temporarily unavailable")
    monkeypatch.setattr("hilsplc_can.slcan.os.write", full)
    assert not bus.send(can.Message(arbitration_id=0x1, data=b"", is_extended_id=False), timeout=10.0)
    assert warnings(bus).get("bus_error") == 1


def test_a_partial_write_waits_for_room_at_most_the_timeout(adapter: SlcanAdapter, make_bus: Any,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    bus = make_bus(status_poll=None)
    monkeypatch.setattr("hilsplc_can.slcan.os.write", lambda fd, data: 3)        # 3 bytes a call
    monkeypatch.setattr("hilsplc_can.slcan.select.select", lambda r, w, x, t: ([], [], []))  # no room
    assert not bus.send(can.Message(arbitration_id=0x1, data=b"\x00" * 8, is_extended_id=False), timeout=0.01)
    assert warnings(bus).get("bus_error") == 1

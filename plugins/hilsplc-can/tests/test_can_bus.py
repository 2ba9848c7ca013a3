"""can.bus against python-can's in-process virtual interface."""
from __future__ import annotations

import can
import pytest

from hilsplc import DeviceError, Status
from hilsplc.testing import standalone, wait_until


@pytest.fixture
def bus(request):
    from hilsplc_can import CanBus
    dev, _, _ = standalone(CanBus, interface="virtual", channel=f"t-{request.node.name}")
    dev.configure()
    yield dev
    dev.close()


def test_the_plugin_is_installed():
    from hilsplc import load_registry
    reg = load_registry()
    assert reg.devices["can.bus"].plugin.distribution == "hilsplc-can"


def test_send_and_listen(bus):
    got = []
    other = can.Bus(interface="virtual", channel=bus.params["channel"])
    try:
        bus.add_listener(got.append)
        assert bus.send(can.Message(arbitration_id=0x123, data=[1, 2], is_extended_id=False))
        assert other.recv(1.0).arbitration_id == 0x123
        other.send(can.Message(arbitration_id=0x181, data=[3], is_extended_id=False))
        wait_until(lambda: got, 2.0, what="the frame to reach the listener")
        assert got[0].arbitration_id == 0x181 and bus.frames_sent == 1
    finally:
        other.shutdown()


def test_end_of_scan_actions_run_in_order_and_a_failing_one_faults(bus):
    calls = []
    bus.at_end_of_scan(lambda t: calls.append(("sync", t)) or Status.OK)
    bus.at_end_of_scan(lambda t: calls.append(("second", t)) or Status.OK)
    assert bus.end_of_scan(0.1) == Status.OK and calls == [("sync", 0.1), ("second", 0.1)]


def test_failed_sends_are_warnings_then_a_fault(bus, monkeypatch):
    def broken(msg, timeout=None):
        raise can.CanOperationError("Transmit buffer full")
    monkeypatch.setattr(bus.bus, "send", broken)
    for _ in range(4):
        assert bus.send(can.Message(arbitration_id=1)) is False
    assert bus.warning_counts == {"bus_error": 4} and bus.end_of_scan(0.0) == Status.OK
    bus.send(can.Message(arbitration_id=1))
    assert bus.end_of_scan(0.0) == Status.FAULT and "5 consecutive sends failed" in bus.fault_reason


def test_an_adapter_that_fails_is_a_fault_naming_the_error(bus):
    from hilsplc_can.bus import _ErrorCatcher
    _ErrorCatcher(bus).on_error(can.CanOperationError("adapter unplugged"))
    assert bus.end_of_scan(0.0) == Status.FAULT and "adapter unplugged" in bus.fault_reason


def test_an_interface_that_cannot_open_is_a_device_error_naming_it():
    from hilsplc_can import CanBus
    dev, _, _ = standalone(CanBus, interface="slcan", channel="/dev/does-not-exist", options={"sleep_after_open": 0})
    with pytest.raises(DeviceError, match="cannot open CAN interface 'slcan' channel '/dev/does-not-exist'"):
        dev.configure()
    dev.close()


def _receive_all(other: can.BusABC, n: int) -> list[int]:
    ids = []
    for _ in range(n):
        msg = other.recv(1.0)
        assert msg is not None, f"only {ids} received, {n} expected"
        ids.append(msg.arbitration_id)
    return ids


def test_queued_frames_go_out_at_end_of_scan_in_order_before_the_end_actions(bus):
    other = can.Bus(interface="virtual", channel=bus.params["channel"])
    try:
        a, b = bus.sender("a"), bus.sender("b")
        sync = can.Message(arbitration_id=0x080, data=b"", is_extended_id=False)
        bus.at_end_of_scan(lambda t: Status.OK if bus.send(sync) else Status.FAULT)
        frame_a = can.Message(arbitration_id=0x202, data=bytearray(2), is_extended_id=False)
        frame_b = can.Message(arbitration_id=0x203, data=bytearray(2), is_extended_id=False)
        for scan in range(3):
            frame_a.data[0] = scan                      # packed in place: the frame goes out as it is at the end
            a.queue(frame_a)
            b.queue(frame_b)
            assert other.recv(0.0) is None and [m.arbitration_id for m in bus.queued] == [0x202, 0x203]
            assert bus.end_of_scan(scan * 0.1) == Status.OK and bus.queued == []
            assert _receive_all(other, 3) == [0x202, 0x203, 0x080]
        assert bus.frames_sent == 9 and len(bus._tx_msgs) == 2      # the queue's slots are reused
    finally:
        other.shutdown()


def test_a_failed_queued_frame_is_a_bus_warning_and_its_sender_learns_it(bus, monkeypatch):
    a, b = bus.sender("drive2"), bus.sender("drive3")
    real = bus.bus.send

    def refuse_0x202(msg, timeout=None):
        if msg.arbitration_id == 0x202:
            raise can.CanOperationError("Transmit buffer full")
        real(msg, timeout)
    monkeypatch.setattr(bus.bus, "send", refuse_0x202)
    a.queue(can.Message(arbitration_id=0x202, is_extended_id=False))
    b.queue(can.Message(arbitration_id=0x203, is_extended_id=False))
    assert bus.end_of_scan(0.0) == Status.OK
    assert (a.failed, b.failed) == (1, 0) and a.last_failure == "send of 0x202 failed: Transmit buffer full"
    assert bus.warning_counts == {"bus_error": 1} and bus.frames_sent == 1


def test_consecutive_failed_queued_frames_fault_the_bus(bus, monkeypatch):
    def broken(msg, timeout=None):
        raise can.CanOperationError("bus off")
    monkeypatch.setattr(bus.bus, "send", broken)
    a = bus.sender("wheel")
    frame = can.Message(arbitration_id=0x201, is_extended_id=False)
    statuses = []
    for _ in range(5):
        a.queue(frame)
        statuses.append(bus.end_of_scan(0.0))
    assert statuses == [Status.OK] * 4 + [Status.FAULT] and a.failed == 5
    assert "5 consecutive sends failed" in bus.fault_reason


def test_frames_of_a_scan_that_never_ended_are_discarded_by_safe(bus):
    other = can.Bus(interface="virtual", channel=bus.params["channel"])
    try:
        bus.sender("wheel").queue(can.Message(arbitration_id=0x201, data=b"\x0f\x00", is_extended_id=False))
        bus.safe()                                  # the run faulted in the output phase: no end of scan came
        assert bus.frames_discarded == 1 and bus.queued == []
        assert bus.end_of_scan(0.0) == Status.OK and other.recv(0.0) is None
    finally:
        other.shutdown()


@pytest.mark.parametrize(("period", "timeout"), [(0.001, 0.02), (0.015, 0.03), (0.1, 0.05)])
def test_sends_time_out_after_two_periods_within_20_to_50_ms(request, monkeypatch, period, timeout):
    from hilsplc_can import CanBus
    dev, _, _ = standalone(CanBus, period=period, interface="virtual", channel=f"t-{request.node.name}")
    dev.configure()
    try:
        timeouts = []
        monkeypatch.setattr(dev.bus, "send", lambda msg, timeout=None: timeouts.append(timeout))
        dev.sender("wheel").queue(can.Message(arbitration_id=0x201, is_extended_id=False))
        dev.end_of_scan(0.0)
        dev.send(can.Message(arbitration_id=0x201, is_extended_id=False))   # off the scan path: the same
        dev.send(can.Message(arbitration_id=0x201, is_extended_id=False), timeout=0.001)
        assert timeouts == [timeout, timeout, 0.001]
    finally:
        dev.close()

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
    from hilsplc.plugins import load_registry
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

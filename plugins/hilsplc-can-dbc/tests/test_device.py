"""dbc.device against the DBC emulator on python-can's in-process virtual bus: values, faults, writes, safe."""
from __future__ import annotations

import can
import pytest

from hilsplc import DeviceError, NotConfirmedError, Status
from hilsplc.testing import wait_until
from hilsplc_can_dbc.emulator import DbcEmulator

from .conftest import COMMAND, SENSOR


def test_reads_scaled_and_multiplexed_signals_in_their_dbc_units(make, bus, emu):
    dev, image, slots = make(inputs=SENSOR)
    dev.configure()
    wait_until(lambda: dev.read(0.0) == Status.OK, 2.0, what="a first OK read")
    # Fx and Fz (channels 0 and 1 of one multiplexed message), Temperature with factor 0.5 and offset 20
    assert image[slots["F_hat"]] == pytest.approx(4.33)
    assert image[slots["Fz"]] == pytest.approx(60.0)
    assert image[slots["T"]] == pytest.approx(25.0)
    emu.set("ForceSensor.Fz", -12.5)
    wait_until(lambda: dev.read(0.0) == Status.OK and image[slots["Fz"]] == pytest.approx(-12.5), 2.0,
               what="the new Fz")
    assert dev.warning_count == 0


def test_the_units_override_converts_the_value(make, bus, emu):
    dev, image, slots = make(inputs={"F_hat": "ForceSensor.Fx"}, units={"F_hat": "mN"})
    dev.configure()
    wait_until(lambda: dev.read(0.0) == Status.OK, 2.0, what="a first OK read")
    assert image[slots["F_hat"]] == pytest.approx(4330.0)


def test_a_message_missing_at_configure_is_a_device_error_naming_it(make, bus, channel):
    with DbcEmulator(channel=channel, missing=["ForceSensor"]) as emu:
        dev, _, _ = make(inputs=SENSOR, first_timeout=0.2)
        with pytest.raises(DeviceError, match="no CAN message 0x181 ForceSensor received within 0.2 s on bus 'can0'"):
            dev.configure()
        assert emu.sent == 0


def test_a_message_that_stops_is_stale_naming_the_message_and_id(make, bus, emu):
    dev, image, slots = make(inputs={"F_hat": "ForceSensor.Fx"})
    dev.configure()
    wait_until(lambda: dev.read(0.0) == Status.OK, 2.0, what="a first OK read")
    emu.missing.add("ForceSensor")
    image[slots["F_hat"]] = 0.0  # what a station's image holds before the first scan
    wait_until(lambda: dev.read(0.0) == Status.STALE, 2.0, what="STALE after the message stopped")
    assert image[slots["F_hat"]] == pytest.approx(4.33)  # a STALE read holds the newest value, not the image's 0
    assert dev.stale_reason.startswith("CAN message 0x181 ForceSensor (multiplexed signal Fx) missing for ")
    assert dev.stale_reason.endswith(" ms")
    emu.missing.clear()
    wait_until(lambda: dev.read(0.0) == Status.OK, 2.0, what="OK again")


def test_an_unplugged_sensor_is_stale_within_max_age(make, bus, emu):
    dev, _, _ = make(inputs=SENSOR, max_age=0.05)
    dev.configure()
    emu.unplug()
    wait_until(lambda: dev.read(0.0) == Status.STALE, 2.0, what="STALE after unplugging")
    assert "CAN message 0x181 ForceSensor" in dev.stale_reason


def test_an_out_of_range_value_is_a_counted_warning_and_still_read(make, bus, emu):
    dev, image, slots = make(inputs=SENSOR)
    dev.configure()
    emu.set("ForceSensor.Fx", 320.0)  # DBC range -300..300, raw range +-327.67
    wait_until(lambda: dev.read(0.0) == Status.OK and dev.__dict__.get("warning_counts", {}).get("out_of_range"), 2.0,
               what="an out_of_range warning")
    assert image[slots["F_hat"]] == pytest.approx(320.0)
    assert dev.last_warning["out_of_range"] == "ForceSensor.Fx"


def test_a_bad_dlc_is_a_counted_warning_and_the_frame_is_dropped(make, bus, emu):
    dev, image, slots = make(inputs=SENSOR, max_age=0.05)
    dev.configure()
    emu.bad_dlc.add("ForceSensor")
    wait_until(lambda: dev.read(0.0) == Status.STALE, 2.0, what="STALE: every frame has the wrong length")
    assert dev.warning_counts["bad_dlc"] > 0 and dev.last_warning["bad_dlc"] == "ForceSensor"
    assert dev.info()["bad_dlc"] >= dev.warning_counts["bad_dlc"]


def test_error_frames_are_the_bus_warnings_and_the_device_keeps_reading(make, bus, emu):
    dev, _, _ = make(inputs=SENSOR)
    dev.configure()
    emu.error_frames = True
    wait_until(lambda: bus.__dict__.get("warning_counts", {}).get("error_frame"), 2.0, what="error_frame warnings")
    wait_until(lambda: dev.read(0.0) == Status.OK, 2.0, what="reads still OK")
    assert dev.warning_count == 0


def _command_seen(emu, value: float) -> bool:
    got = emu.received.get("WheelCommand")
    return bool(got) and got["omega_cmd"] == pytest.approx(value)


def test_write_encodes_outputs_with_defaults_in_the_dbc_unit(make, bus, emu):
    dev, image, slots = make(outputs=COMMAND, units={"omega": "rad/s"}, defaults={"WheelCommand.Enable": 1})
    dev.configure()
    dev.activate()
    image[slots["omega"]] = 0.1745329  # 10 deg/s
    assert dev.write(0.0) == Status.OK and bus.frames_sent == 0      # queued, sent by the bus's end of scan
    assert bus.end_of_scan(0.0) == Status.OK and bus.frames_sent == 1
    wait_until(lambda: _command_seen(emu, 10.0), 2.0, what="the command at the emulator")
    assert emu.received["WheelCommand"]["Enable"] == 1 and dev.warning_count == 0


def test_an_output_outside_its_dbc_range_is_clamped_and_warned(make, bus, emu):
    dev, image, slots = make(outputs=COMMAND)
    dev.configure()
    dev.activate()
    image[slots["omega"]] = 45.0  # DBC range -30..30 deg/s
    dev.write(0.0)
    bus.end_of_scan(0.0)
    wait_until(lambda: _command_seen(emu, 30.0), 2.0, what="the clamped command")
    assert dev.warning_counts == {"clamped": 1}
    for k, bad in enumerate((float("nan"), float("-inf"))):
        image[slots["omega"]] = 5.0
        dev.write(0.01)
        bus.end_of_scan(0.01)
        wait_until(lambda: _command_seen(emu, 5.0), 2.0)
        image[slots["omega"]] = bad
        dev.write(0.02)
        bus.end_of_scan(0.02)
        wait_until(lambda: _command_seen(emu, 0.0), 2.0, what=f"the safe value instead of {bad}")
        assert dev.warning_counts == {"clamped": 1, "non_finite": k + 1}


def _sent(bus: can.BusABC) -> int:
    n = 0
    while bus.recv(timeout=0.0) is not None:
        n += 1
    return n


def test_send_every_scan_or_at_the_cycle_time_counted_in_scans(make, bus, channel):
    spy = can.Bus(interface="virtual", channel=channel)
    try:
        every, _, _ = make(outputs=COMMAND)
        cyclic, _, _ = make(outputs={"w": "WheelCommand.omega_cmd"}, send="cycle_time", period=0.005)
        for dev in (every, cyclic):
            dev.configure()
            dev.activate()
        for k in range(10):
            every.write(k * 0.01)
            bus.end_of_scan(k * 0.01)
        wait_until(lambda: bus.frames_sent == 10, 2.0)
        assert _sent(spy) == 10
        for k in range(12):
            cyclic.write(k * 0.005)  # 20 ms cycle at 5 ms: every 4th scan, from the first
            bus.end_of_scan(k * 0.005)
        wait_until(lambda: bus.frames_sent == 13, 2.0)
        assert _sent(spy) == 3
    finally:
        spy.shutdown()


def test_safe_sends_the_safe_values_once(make, bus, emu):
    dev, image, slots = make(outputs=COMMAND, safe_values={"omega": 1.5})
    dev.configure()
    dev.activate()
    image[slots["omega"]] = 20.0
    dev.write(0.0)
    bus.end_of_scan(0.0)
    wait_until(lambda: _command_seen(emu, 20.0), 2.0)
    before = emu.received_count["WheelCommand"]
    dev.safe()
    wait_until(lambda: _command_seen(emu, 1.5), 2.0, what="the safe value")
    assert emu.received_count["WheelCommand"] == before + 1


def test_safe_open_does_not_wait_for_a_missing_sensor(make, bus, emu):
    emu.missing.add("ForceSensor")
    dev, _, _ = make(inputs=SENSOR, outputs=COMMAND, first_timeout=60.0)
    dev.safe_open()  # would wait 60 s (and fail) in configure()
    dev.safe()
    wait_until(lambda: _command_seen(emu, 0.0), 2.0, what="the safe command")


def test_sends_failing_on_a_bus_off_never_raise_and_the_bus_faults(make, bus, emu, monkeypatch):
    dev, image, slots = make(outputs=COMMAND)
    dev.configure()
    dev.activate()

    def bus_off(msg, timeout=None):
        raise can.CanOperationError("bus off")
    monkeypatch.setattr(bus.bus, "send", bus_off)
    statuses = []
    for k in range(5):
        image[slots["omega"]] = float(k)
        assert dev.write(k * 0.01) == Status.OK
        statuses.append(bus.end_of_scan(k * 0.01))
    assert bus.warning_counts == {"bus_error": 5} and statuses == [Status.OK] * 4 + [Status.FAULT]
    assert "5 consecutive sends failed" in bus.fault_reason
    assert dev.write(0.05) == Status.OK and dev.warning_counts == {"send_failed": 5}
    assert dev.last_warning["send_failed"] == "send of 0x201 failed: bus off"
    with pytest.raises(NotConfirmedError, match=r"device 'dbc': the safe values were not sent: message 0x201 "
                                                 r"WheelCommand: send of 0x201 failed: bus off \(can.bus 'can0'"):
        dev.safe()  # bounded; the send failed, so the safe output is NOT confirmed (never "done")
    monkeypatch.undo()
    dev.safe()      # the bus back: the same stop is sent and confirmed (python-can's send returned)


def test_the_frame_is_encoded_in_place_only_when_an_output_changed(make, bus, emu):
    dev, image, slots = make(outputs=COMMAND, defaults={"WheelCommand.Enable": 1})
    dev.configure()
    dev.activate()
    m = dev.plan.tx[0].message
    frame = dev._out[0][1]
    data = frame.data
    for cmd in (10.0, -3.25, 29.99, -30.0):
        image[slots["omega"]] = cmd
        dev.write(0.0)
        assert bus.queued == [frame] and frame.data is data      # the one preallocated frame and buffer
        assert bytes(frame.data) == m.encode({"omega_cmd": cmd, "Enable": 1, "Counter": 0})
        bus.end_of_scan(0.0)
    data[0] ^= 0xFF                                 # not re-encoded while the outputs stay the same ...
    dev.write(0.0)
    assert bytes(frame.data) != m.encode({"omega_cmd": -30.0, "Enable": 1, "Counter": 0})
    image[slots["omega"]] = 1.0                     # ... and encoded again when one changes
    dev.write(0.0)
    assert bytes(frame.data) == m.encode({"omega_cmd": 1.0, "Enable": 1, "Counter": 0})
    bus.end_of_scan(0.0)

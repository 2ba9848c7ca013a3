"""odrive.axis against the emulator on python-can's virtual interface: each rule and fault mode."""
from __future__ import annotations

import math
import time

import can
import pytest

from hilsplc import DeviceError, NotConfirmedError, StationError, Status
from hilsplc.testing import standalone, wait_until
from hilsplc_odrive import ODriveAxis
from hilsplc_odrive import protocol as p

MAX_SCANS = 200
"""Hang guard: a fault must show within this many 10 ms scans (the timeouts are 0.3 s)."""


def scan_until(axis, image, slots, status, *, cmd=0.0):
    """Run read/write scans every 10 ms until read returns ``status``; the number of scans it took."""
    scans = []

    def scan():
        image[slots["cmd"]] = cmd
        st = axis.read(0.0)
        axis.write(0.0)
        axis.can.end_of_scan(0.0)
        scans.append(st)
        return st == status
    wait_until(scan, MAX_SCANS * 0.01, interval=0.01,
               what=lambda: f"read to return {status}; last {scans[-1:]}, fault {axis.fault_reason!r}")
    return len(scans)


def run(make_axis, **params):
    axis, image, slots = make_axis(**params)
    axis.configure()
    axis.activate()
    return axis, image, slots


def test_the_plugin_is_installed():
    from hilsplc import load_registry
    assert load_registry().devices["odrive.axis"].plugin.distribution == "hilsplc-odrive"


def test_write_sends_the_notes_test_vector_id_and_velocity(make_axis, channel, emu):
    axis, image, slots = run(make_axis)
    image[slots["cmd"]] = -2.5 * 2 * math.pi
    axis.write(0.0)
    assert [m.arbitration_id for m in axis.can.queued] == [0x02D]      # queued: sent by the bus's end of scan
    axis.can.end_of_scan(0.0)
    want = p.set_input_vel(-2.5, 0.0)
    wait_until(lambda: want in emu.commands(p.SET_INPUT_VEL), 2.0, what="set input vel -2.5 rev/s at the emulator")
    assert p.frame_id(1, p.SET_INPUT_VEL) == 0x02D


def test_configure_sets_velocity_mode_and_activate_closes_the_loop(make_axis, emu):
    axis, image, slots = make_axis(input_mode="vel_ramp")
    axis.configure()
    wait_until(lambda: emu.commands(p.SET_CONTROLLER_MODE) == [p.controller_mode(2, 2)], 2.0,
               what="velocity control, vel ramp at the emulator")
    axis.activate()
    assert emu.state == p.STATE_CLOSED_LOOP


def test_the_wheel_follows_the_command_in_rad_per_s(make_axis, emu):
    axis, image, slots = run(make_axis, gear_ratio=10.0)

    def following():
        image[slots["cmd"]] = 1.0
        axis.write(0.0)
        axis.can.end_of_scan(0.0)
        return axis.read(0.0) == Status.OK and abs(image[slots["vel"]] - 1.0) < 1e-3
    wait_until(following, 3.0, what=lambda: f"vel {image[slots['vel']]} (want 1.0 rad/s)")
    assert emu.input_vel == pytest.approx(10.0 / (2 * math.pi), rel=1e-6)
    assert image[slots["axis_state"]] == 8 and image[slots["axis_error"]] == 0
    assert all(type(v) is float for v in image), image  # the recorder needs floats


def test_linear_quantity_uses_the_lead(make_axis, emu):
    axis, image, slots = run(make_axis, quantity="linear", lead=0.005)
    image[slots["cmd"]] = 0.01
    axis.write(0.0)
    axis.can.end_of_scan(0.0)
    wait_until(lambda: emu.input_vel == pytest.approx(2.0), 2.0, what="2 rev/s for 10 mm/s at 5 mm/rev")


def test_linear_without_lead_is_a_station_error():
    with pytest.raises(StationError, match="lead"):
        standalone(ODriveAxis, node_id=1, quantity="linear")


def test_a_silent_node_is_a_device_error_naming_node_and_bus(make_axis, emu):
    axis, _, _ = make_axis(node_id=2, timeout=0.2)  # the emulator is node 1: node 2 is silent
    with pytest.raises(DeviceError, match="no heartbeat from node 2 on bus 'can0' \\(virtual "):
        axis.configure()


def test_an_axis_error_at_configure_is_refused_unless_cleared(make_axis, make_emu):
    emu = make_emu(axis_error=0x40)
    axis, _, _ = make_axis()
    with pytest.raises(DeviceError, match=r"axis error 0x40 \(MOTOR_FAILED\)"):
        axis.configure()
    axis2, _, _ = make_axis(clear_errors=True)
    axis2.configure()
    assert emu.axis_error == 0 and emu.commands(p.CLEAR_ERRORS)


def test_refusing_closed_loop_is_a_device_error(make_axis, make_emu):
    make_emu(refuse_closed_loop=True)
    axis, _, _ = make_axis()
    axis.configure()
    with pytest.raises(DeviceError, match="refused closed loop.*INVALID_STATE"):
        axis.activate()


def test_an_axis_error_while_running_is_a_fault_with_its_name(make_axis, emu):
    axis, image, slots = run(make_axis)
    scan_until(axis, image, slots, Status.OK)
    emu.inject_error(0x40000)
    scan_until(axis, image, slots, Status.FAULT)
    assert "axis error 0x40000 (OVER_TEMP)" in axis.fault_reason and image[slots["axis_error"]] == 0x40000


def test_heartbeat_loss_is_a_fault(make_axis, emu):
    axis, image, slots = run(make_axis)
    scan_until(axis, image, slots, Status.OK)
    emu.send_heartbeat = False
    scan_until(axis, image, slots, Status.FAULT)
    assert "no heartbeat from node 1" in axis.fault_reason and "heartbeat_timeout 0.3 s" in axis.fault_reason


def test_missing_encoder_estimates_are_stale_with_a_reason(make_axis, emu):
    axis, image, slots = run(make_axis)
    scan_until(axis, image, slots, Status.OK)
    emu.send_encoder = False
    scan_until(axis, image, slots, Status.STALE)
    assert axis.stale_reason.startswith("no encoder estimate for")


def test_a_stale_first_read_writes_the_newest_estimate_not_the_image_zero(make_axis, emu):
    emu.pos = 3.0                                       # motor rev
    axis, image, slots = run(make_axis, encoder_timeout=0.05)
    wait_until(lambda: axis._enc is not None, 2.0, what="an encoder estimate (no read yet)")
    emu.send_encoder = False
    last = axis._enc
    wait_until(lambda: time.monotonic() - axis._enc[1] > 0.06, 2.0, what="the newest estimate older than 50 ms")
    assert image[slots["pos"]] == 0.0                   # nothing was read yet
    assert axis.read(0.0) == Status.STALE
    assert image[slots["pos"]] == pytest.approx(axis._enc[0].pos * 2 * math.pi) != 0.0
    assert axis._enc[0].pos == pytest.approx(3.0) and last is not None


def test_leaving_closed_loop_is_a_fault(make_axis, emu):
    axis, image, slots = run(make_axis)
    scan_until(axis, image, slots, Status.OK)
    emu.state = p.STATE_IDLE
    scan_until(axis, image, slots, Status.FAULT)
    assert axis.fault_reason == "the axis left closed loop: state IDLE (1)"


def test_the_emulated_watchdog_stops_the_axis_when_writes_stop(make_axis, emu):
    emu.watchdog = 0.1  # as set with odrivetool: hilsplc cannot arm it over CAN simple
    axis, image, slots = run(make_axis)
    assert "not armed by hilsplc" in axis.info()["hardware_watchdog"]
    scan_until(axis, image, slots, Status.OK)
    wait_until(lambda: emu.state == p.STATE_IDLE, 2.0, what="the emulated watchdog to idle the axis")
    assert axis.read(0.0) == Status.FAULT or scan_until(axis, image, slots, Status.FAULT)
    assert "WATCHDOG_TIMER_EXPIRED" in axis.fault_reason


def test_error_frames_are_counted_by_the_bus_and_the_axis_carries_on(make_axis, bus, emu):
    axis, image, slots = run(make_axis)
    emu.error_frames = True
    wait_until(lambda: getattr(bus, "warning_counts", {}).get("error_frame", 0) >= 3, 2.0,
               what="error frames counted by can.bus")
    assert scan_until(axis, image, slots, Status.OK) and bus.end_of_scan(0.0) == Status.OK


def test_a_corrupt_frame_is_a_warning(make_axis, channel, emu):
    axis, image, slots = run(make_axis)
    other = can.Bus(interface="virtual", channel=channel)
    try:
        other.send(can.Message(arbitration_id=p.frame_id(1, p.ENCODER_ESTIMATES), data=b"\x01\x02",
                               is_extended_id=False))

        def warned():
            axis.read(0.0)
            return getattr(axis, "warning_counts", {}).get("corrupt_frame")
        wait_until(warned, 2.0, what="a corrupt_frame warning")
    finally:
        other.shutdown()


def test_a_non_finite_command_sends_zero_and_faults(make_axis, emu):
    axis, image, slots = run(make_axis)
    image[slots["cmd"]] = 5.0
    axis.write(0.0)
    image[slots["cmd"]] = float("nan")
    assert axis.write(0.0) == Status.FAULT and "non-finite" in axis.fault_reason
    assert axis._sent_vel == 0.0
    wait_until(lambda: emu.commands(p.SET_INPUT_VEL)[-1] == p.set_input_vel(0.0), 2.0, what="a zero velocity")


def test_ramp_limits_the_command_step_per_scan(make_axis, emu):
    axis, image, slots = run(make_axis, period=0.01, ramp=10.0)  # 0.1 rev/s per scan
    image[slots["cmd"]] = 2 * math.pi  # 1 rev/s
    for _ in range(3):
        axis.write(0.0)
    assert axis._sent_vel == pytest.approx(0.3)


@pytest.mark.parametrize(("safe_state", "sent"), [("idle", p.SET_AXIS_STATE), ("estop", p.ESTOP)])
def test_safe_sends_zero_then_idle_or_estop_and_the_axis_idles(make_axis, emu, safe_state, sent):
    axis, image, slots = run(make_axis, safe_state=safe_state)
    image[slots["cmd"]] = 3.0
    axis.write(0.0)
    axis.safe()
    assert emu.state == p.STATE_IDLE and emu.input_vel == 0.0 and emu.commands(sent)
    if safe_state == "estop":
        assert emu.axis_error & 0x4000


def test_safe_on_a_dead_node_says_the_axis_is_not_known_stopped(make_axis, emu):
    axis, image, slots = run(make_axis)
    emu.send_heartbeat = False
    with pytest.raises(NotConfirmedError, match="not known to be stopped"):
        axis.safe()


def test_safe_on_a_closed_bus_is_not_confirmed(make_axis, bus, emu):
    axis, image, slots = run(make_axis)
    bus.close()
    with pytest.raises(NotConfirmedError, match="cannot stop node 1 on bus 'can0' .*: the bus is not open"):
        axis.safe()


def test_a_watchdog_key_is_refused_with_the_odrivetool_settings_to_make():
    with pytest.raises(StationError, match=r"devices.wheel.watchdog: odrive.axis cannot arm the axis watchdog over "
                                           r"CAN .* odrv0.axis0.config.watchdog_timeout = 0.1; "
                                           r"odrv0.axis0.config.enable_watchdog = True; odrv0.save_configuration\(\)"):
        standalone(ODriveAxis, period=0.01, name="wheel", lookup=lambda n: None, node_id=1, watchdog=0.1)


def test_safe_open_stops_an_axis_in_fault_without_the_handshake(make_axis, make_emu):
    emu = make_emu(axis_error=0x40)
    axis, _, _ = make_axis()
    axis.safe_open()
    axis.safe()  # the axis is idle already: a heartbeat in flight may confirm it before the stop arrives
    wait_until(lambda: emu.commands(p.SET_INPUT_VEL) == [p.set_input_vel(0.0)] and emu.commands(p.SET_AXIS_STATE),
               2.0, what="the zero velocity and idle at the emulator")


def test_a_bus_that_is_not_a_can_bus_is_a_station_error(bus):
    axis, _, _ = standalone(ODriveAxis, node_id=1, bus="nope", lookup=lambda n: None)
    with pytest.raises(StationError, match="'nope' is not a can.bus device"):
        axis.link()


def test_failed_sends_never_raise_from_write_and_the_bus_faults(make_axis, bus, emu, monkeypatch):
    axis, image, slots = run(make_axis)

    def broken(msg, timeout=None):
        raise can.CanOperationError("bus off")
    monkeypatch.setattr(bus.bus, "send", broken)
    image[slots["cmd"]] = 1.0
    statuses = []
    for _ in range(5):
        assert axis.write(0.0) == Status.OK
        statuses.append(bus.end_of_scan(0.0))
    assert statuses == [Status.OK] * 4 + [Status.FAULT] and "5 consecutive sends failed" in bus.fault_reason
    assert axis.write(0.0) == Status.OK and axis.warning_counts == {"send_failed": 5}
    assert axis.last_warning["send_failed"] == "send of 0x2D failed: bus off"

"""cia402.drive against the emulated drive on python-can's virtual bus."""
from __future__ import annotations

import math

import pytest

from hilsplc import DeviceError, StationError, Status
from hilsplc.testing import standalone, wait_until
from hilsplc_cia402 import Cia402Drive
from hilsplc_cia402 import cia402 as c
from hilsplc_cia402.emulator import ENABLED, FAULT, QUICK_STOP, SOD


def test_the_plugin_is_installed():
    from hilsplc import load_registry
    reg = load_registry()
    assert reg.devices["cia402.drive"].plugin.distribution == "hilsplc-cia402"


def test_enable_then_the_velocity_follows_the_command_in_rad_s(rig_factory):
    rig = rig_factory(gear_ratio=10.0, counts_per_rev=4096)
    rig.start()
    assert rig.emu.state == ENABLED and rig.emu.mode_display == 3 and rig.emu.target == 0
    assert rig.emu.abort_option == c.ABORT_QUICK_STOP and rig.emu.consumer_ms == 300
    assert rig.drive.info()["vendor_id"] == 0xA5 and rig.drive.info()["serial"] == 0x1234
    rig.image[rig.slots["cmd"]] = 1.0                           # wheel rad/s
    rig.scan()
    assert rig.emu.target == round(1.0 * 10.0 / (2 * math.pi) * 4096)
    wait_until(lambda: rig.scan() == [Status.OK] and abs(rig.image[rig.slots["vel"]] - 1.0) < 1e-3, 3.0,
               what="vel to reach 1 rad/s")
    assert rig.image[rig.slots["statusword"]] == float(rig.emu.state) and rig.image[rig.slots["pos"]] > 0


def test_linear_units_through_the_lead(rig_factory):
    rig = rig_factory(quantity="linear", lead=0.005, counts_per_rev=1000, velocity_unit=0.001)
    rig.start()
    rig.image[rig.slots["cmd"]] = 0.01                          # m/s = 2 rev/s = 2000 units of 1/1000 rev/s
    rig.scan()
    assert rig.emu.target == 2000
    wait_until(lambda: rig.scan() == [Status.OK] and abs(rig.image[rig.slots["vel"]] - 0.01) < 1e-5, 3.0)


def test_two_drives_on_one_bus_share_one_sync_per_scan(rig_factory):
    rig = rig_factory(nodes=(2, 3))
    rig.start()
    for _ in range(5):
        rig.scan()
    assert [e.syncs for e in rig.emus.values()] == [5, 5]
    assert rig.bus.info()["end_of_scan_actions"] == 1
    assert all(e.state == ENABLED for e in rig.emus.values())


def test_a_mode_not_accepted_is_refused_at_activate(rig_factory):
    rig = rig_factory("mode_rejected", timeout=0.2)
    rig.configure()
    with pytest.raises(DeviceError, match=r"mode not accepted: asked 3 \(profile_velocity\), 0x6061 shows 0"):
        rig.drive.activate()


def test_a_drive_that_refuses_to_enable_names_the_state(rig_factory):
    rig = rig_factory("refuse_enable", timeout=0.2, mode="cyclic_sync_velocity")
    rig.configure()
    with pytest.raises(DeviceError, match=r"refused to enable: after enable operation \(0x0F\) the statusword is "
                                          r"0x0023 \(SWITCHED ON\)"):
        rig.drive.activate()


def test_a_drive_in_fault_is_refused_with_its_error_code_unless_fault_reset(rig_factory):
    rig = rig_factory("fault")
    rig.configure()
    with pytest.raises(DeviceError, match=r"is in FAULT \(statusword 0x0008; error code 0x5530 \(data storage"):
        rig.drive.activate()
    rig2 = rig_factory("fault", fault_reset=True)
    rig2.start()
    assert rig2.emu.state == ENABLED and rig2.scan() == [Status.STALE] and rig2.scan() == [Status.OK]


def test_an_emcy_is_a_fault_with_its_code_and_text(rig_factory):
    rig = rig_factory()
    rig.start()
    rig.scan()
    assert rig.scan() == [Status.OK]
    rig.emu.inject("emcy")
    assert rig.scan_until(Status.FAULT) <= 3
    assert "EMCY 0x2310 (continuous over-current), error register 0x01" in rig.drive.fault_reason


def test_a_statusword_in_fault_is_a_fault(rig_factory):
    rig = rig_factory()
    rig.start()
    rig.scan()
    rig.emu.state = FAULT                                       # no EMCY: the statusword alone
    assert rig.scan_until(Status.FAULT) <= 3
    assert rig.drive.fault_reason == "node 2: statusword 0x0008 (FAULT)"


def test_leaving_operation_enabled_is_a_fault_naming_the_state(rig_factory):
    rig = rig_factory()
    rig.start()
    rig.scan()
    rig.emu._controlword(c.CW_QUICK_STOP)
    assert rig.scan_until(Status.FAULT) <= 3
    assert "left OPERATION ENABLED: statusword 0x0007 (QUICK STOP ACTIVE)" in rig.drive.fault_reason


def test_a_missing_heartbeat_is_a_fault_after_the_watchdog(rig_factory):
    rig = rig_factory(heartbeat=0.02, watchdog=0.1)
    rig.start()
    rig.scan()
    rig.emu.inject("no_heartbeat")
    rig.scan_until(Status.FAULT)
    assert "the drive's heartbeat is" in rig.drive.fault_reason and "(watchdog 0.1 s)" in rig.drive.fault_reason


def test_missing_tpdos_are_stale_after_max_missed_syncs(rig_factory):
    rig = rig_factory(max_missed_syncs=3)
    rig.start()
    rig.scan()
    assert rig.scan() == [Status.OK]
    rig.emu.inject("no_tpdo")
    statuses = [rig.scan(tpdo=False)[0] for _ in range(6)]
    assert statuses == [Status.OK, Status.OK, Status.OK, Status.OK, Status.STALE, Status.STALE]
    assert rig.drive.stale_reason == "node 2: no TPDO for 5 SYNCs"


def test_a_stale_read_writes_the_newest_tpdo(rig_factory):
    rig = rig_factory(max_missed_syncs=1, gear_ratio=10.0, counts_per_rev=4096)
    rig.start()
    rig.emu.position = 40960.0                                   # +1 wheel rev
    rig.scan()
    wait_until(lambda: rig.scan() == [Status.OK] and rig.image[rig.slots["pos"]] > 6.0, 3.0,
               what="a TPDO with the new position")
    rig.emu.inject("no_tpdo")
    held = rig.image[rig.slots["pos"]]
    for _ in range(3):
        rig.image[rig.slots["pos"]] = rig.image[rig.slots["statusword"]] = -1.0   # not what the drive said
        status = rig.scan(tpdo=False)[0]
    assert status == Status.STALE
    assert rig.image[rig.slots["pos"]] == held and rig.image[rig.slots["statusword"]] == float(rig.emu.state)


def test_the_drive_quick_stops_by_itself_when_the_scans_stop(rig_factory):
    rig = rig_factory(consumer_heartbeat=0.1)
    rig.start()
    rig.image[rig.slots["cmd"]] = 2.0
    wait_until(lambda: rig.scan() and rig.emu.velocity > 1000, 3.0)
    # no more scans: no more heartbeat from hilsplc
    wait_until(lambda: rig.emu.state == QUICK_STOP and rig.emu.velocity == 0.0, 2.0,
               what=lambda: f"quick stop, state 0x{rig.emu.state:04X} velocity {rig.emu.velocity}")


def test_safe_stops_and_disables_and_deactivate_disarms(rig_factory):
    rig = rig_factory()
    rig.start()
    rig.image[rig.slots["cmd"]] = 2.0
    wait_until(lambda: rig.scan() and rig.emu.velocity > 1000, 3.0)
    rig.drive.safe()
    assert rig.emu.state == SOD and rig.emu.target == 0
    wait_until(lambda: rig.emu.velocity == 0.0, 2.0)
    rig.drive.deactivate()
    assert rig.emu.consumer_ms == 0


def test_safe_open_stops_a_drive_in_fault_without_the_full_configure(rig_factory):
    rig = rig_factory("fault")
    rig.emu.target = 500
    rig.drive.safe_open()
    rig.drive.safe()
    assert rig.emu.target == 0 and rig.emu.controlword == c.CW_DISABLE_VOLTAGE and rig.emu.state == FAULT


def test_no_drive_on_the_bus_is_a_device_error_naming_the_node(rig_factory):
    rig = rig_factory(nodes=(2,))
    rig.emu.close()
    rig.emus.clear()
    with pytest.raises(DeviceError, match=r"node 2: reading the vendor id \(0x1018:1\) failed: .*drive off"):
        rig.drive.configure()


def test_malformed_frames_are_warnings(rig_factory):
    import can
    rig = rig_factory()
    rig.start()
    rig.scan()
    other = can.Bus(interface="virtual", channel=rig.channel)
    try:
        other.send(can.Message(arbitration_id=0x182, data=b"\x27", is_extended_id=False))
        wait_until(lambda: rig.drive.decoder.malformed == 1, 2.0)
    finally:
        other.shutdown()
    assert rig.scan() == [Status.OK] and rig.drive.warning_counts == {"malformed_frame": 1}


def test_write_queues_the_rpdo_and_the_end_of_scan_sends_it_before_the_sync(rig_factory):
    import can
    rig = rig_factory(nodes=(2, 3))
    rig.start()
    spy = can.Bus(interface="virtual", channel=rig.channel)
    try:
        for d in rig.drives:
            d.write(0.0)
        assert [m.arbitration_id for m in rig.bus.queued] == [0x202, 0x203] and spy.recv(0.0) is None
        rig.bus.end_of_scan(0.0)
        ids = [m.arbitration_id for m in iter(lambda: spy.recv(0.0), None)]
        assert ids[:3] == [0x202, 0x203, 0x080]     # (the heartbeat 0x701 may follow)
    finally:
        spy.shutdown()


def test_an_rpdo_whose_send_failed_is_a_warning_of_the_drive_at_its_next_write(rig_factory, monkeypatch):
    import can
    rig = rig_factory()
    rig.start()
    real = rig.bus.bus.send

    def refuse_rpdo(msg, timeout=None):
        if msg.arbitration_id == 0x202:
            raise can.CanOperationError("Transmit buffer full")
        real(msg, timeout)
    monkeypatch.setattr(rig.bus.bus, "send", refuse_rpdo)
    rig.scan()
    assert rig.bus.warning_counts == {"bus_error": 1} and "send_failed" not in rig.drive.__dict__.get(
        "warning_counts", {})
    monkeypatch.setattr(rig.bus.bus, "send", real)
    rig.scan()
    assert rig.drive.warning_counts == {"send_failed": 1}
    assert rig.drive.last_warning["send_failed"] == "send of 0x202 failed: Transmit buffer full"
    rig.scan()
    assert rig.drive.warning_counts == {"send_failed": 1}


def test_a_bus_that_is_not_a_can_bus_is_a_station_error():
    drv, _, _ = standalone(Cia402Drive, name="wheel", node_id=2, lookup=lambda name: object())
    with pytest.raises(StationError, match="'can0' is not a can.bus device") as e:
        drv.link()
    assert e.value.key == "devices.wheel.bus"


def test_linear_needs_a_lead():
    with pytest.raises(StationError, match="quantity: linear needs lead"):
        standalone(Cia402Drive, name="carriage", node_id=3, quantity="linear")


def test_activate_seeds_the_actual_values_so_a_first_stale_scan_holds_them(rig_factory):
    rig = rig_factory(gear_ratio=10.0, counts_per_rev=4096)
    rig.configure()
    rig.emu.position = -40960.0                                  # counts: -10 motor turns = -1 wheel rev
    rig.image[rig.slots["pos"]] = 0.0
    rig.drive.activate()
    assert rig.image[rig.slots["pos"]] == pytest.approx(-2 * math.pi, rel=1e-3)
    assert rig.image[rig.slots["vel"]] == 0.0 and rig.image[rig.slots["statusword"]] == float(rig.emu.state)
    # before the first SYNC has been answered the read is STALE and leaves these values in place
    assert rig.drive.read(0.0) == Status.STALE and rig.image[rig.slots["pos"]] == pytest.approx(-2 * math.pi, rel=1e-3)

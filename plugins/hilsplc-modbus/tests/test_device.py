"""modbus.device and modbus.client against the emulator, over RTU on a pty and over TCP: values, status bits,
STALE and its reason, counted warnings, clamping, safe outputs confirmed or NOT confirmed, the port taken
exclusively. Waits are generous (a loaded machine); nothing asserts a time."""
from __future__ import annotations

import math
import sys

import pytest

from hilsplc import NotConfirmedError, Status
from hilsplc.ports import PortBusyError
from hilsplc.testing import wait_until

from .conftest import DRIVE, LOADCELL, client

pytestmark = [pytest.mark.realtime, pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a pty")]


def start(mb, *devs):
    mb.configure()
    for d in devs:
        d.configure()
    for d in (mb, *devs):
        d.activate()


def test_inputs_status_and_outputs(emu, mb, make):
    loadcell, im1, s1 = make("loadcell", **LOADCELL)
    drive, im2, s2 = make("drive", write_check="readback", **DRIVE)
    assert [b.where for b in loadcell.plan.reads] == ["input registers 0..0", "input registers 10..10",
                                                      "holding registers 2..3"]
    start(mb, loadcell, drive)
    wait_until(lambda: loadcell.read(0.0) == Status.OK, 10.0)
    assert im1[s1["F_hat"]] == pytest.approx(4.33) and im1[s1["T_hat"]] == pytest.approx(0.433, rel=1e-6)
    im2[s2["omega_cmd"]] = 1.234
    assert drive.write(0.0) == Status.OK
    wait_until(lambda: emu.omega_cmd == pytest.approx(1.234), 10.0, what="the command to reach the drive")
    wait_until(lambda: drive.read(0.0) == Status.OK and im2[s2["omega"]] == pytest.approx(1.234, abs=2e-3), 10.0,
               what="the drive's omega to follow")
    im2[s2["omega_cmd"]] = 5.0                                 # above max: clamped to 2, counted
    drive.write(0.0)
    assert drive.warning_counts["clamped"] == 1
    wait_until(lambda: emu.omega_cmd == pytest.approx(2.0), 10.0)
    im2[s2["omega_cmd"]] = math.nan                            # non-finite: the safe value, counted
    drive.write(0.0)
    assert drive.warning_counts["non_finite"] == 1
    wait_until(lambda: emu.omega_cmd == 0.0, 10.0)
    assert drive.info()["write_mismatches"] == 0 and drive.info()["timeouts"] == 0


def test_status_bits_map_to_fault_and_stale(emu, mb, make):
    loadcell, _, _ = make("loadcell", **LOADCELL)
    start(mb, loadcell)
    emu.stale = True
    wait_until(lambda: loadcell.read(0.0) == Status.STALE, 10.0)
    assert loadcell.stale_reason == "unit 1: status 0x0002 has a stale bit (stale_mask 0x0002)"
    emu.fault = True
    wait_until(lambda: loadcell.read(0.0) == Status.FAULT, 10.0)
    assert loadcell.fault_reason == "unit 1: status 0x0003 has a fault bit (fault_mask 0x0001)"
    emu.fault = emu.stale = False
    wait_until(lambda: loadcell.read(0.0) == Status.OK, 10.0)


def test_silence_is_stale_with_a_reason_and_counted_timeouts(emu, mb, make):
    loadcell, im, s = make("loadcell", **{**LOADCELL, "max_age": 0.3})
    start(mb, loadcell)
    wait_until(lambda: loadcell.read(0.0) == Status.OK, 10.0)
    emu.set_mode(1, silent=True)
    wait_until(lambda: loadcell.read(0.0) == Status.STALE, 10.0)
    assert im[s["F_hat"]] == pytest.approx(4.33)               # the newest value is held
    assert "no complete sample from unit 1 for" in loadcell.stale_reason
    assert "unit 1: no reply within 200 ms reading " in loadcell.stale_reason
    assert loadcell.warning_counts["timeout"] >= 1
    emu.set_mode(1, silent=False)
    wait_until(lambda: loadcell.read(0.0) == Status.OK, 10.0)


def test_an_exception_reply_is_a_warning_naming_unit_register_and_code(emu, mb, make):
    drive, _, _ = make("drive", **DRIVE)
    start(mb, drive)
    emu.set_mode(2, exception=4)
    wait_until(lambda: (drive.read(0.0), getattr(drive, "warning_counts", {}).get("exception", 0))[1] > 0, 10.0)
    assert drive.last_warning["exception"] == ("unit 2: exception 4 (server device failure) reading input "
                                               "registers 200..201 (omega)")
    with pytest.raises(NotConfirmedError, match="the safe outputs of unit 2 were not confirmed: no confirmed "
                                                "write of holding registers 100..101 .omega_cmd.: unit 2: "
                                                "exception 4"):
        drive.safe()


@pytest.mark.parametrize("write_check", ["echo", "readback"])
def test_safe_writes_and_confirms_the_safe_value(emu, mb, make, write_check):
    drive, im, s = make("drive", write_check=write_check, **DRIVE)
    start(mb, drive)
    im[s["omega_cmd"]] = 1.5
    drive.write(0.0)
    wait_until(lambda: emu.omega_cmd == pytest.approx(1.5), 10.0)
    drive.safe()
    assert emu.omega_cmd == 0.0
    im[s["omega_cmd"]] = 1.0                                   # a command after safe() is never written
    drive.write(0.0)
    assert emu.omega_cmd == 0.0


def test_safe_is_not_confirmed_when_the_drive_is_silent_or_the_link_is_down(emu, mb, make):
    drive, _, _ = make("drive", **DRIVE)
    start(mb, drive)
    emu.set_mode(2, silent=True)
    with pytest.raises(NotConfirmedError, match="no reply within 200 ms writing holding registers 100..101"):
        drive.safe()
    emu.set_mode(2, silent=False)
    mb.close()
    with pytest.raises(NotConfirmedError, match="the link did not write them"):
        drive.safe()


def test_a_late_reply_never_confirms_the_safe_value(emu, mb, make):
    """The drive replies 0.3 s late (the timeout is 0.2 s): the command write times out and its reply comes
    late; safe() right after must confirm with its own replies (the late one drained), and does."""
    drive, im, s = make("drive", write_check="readback", **DRIVE)
    start(mb, drive)
    emu.set_mode(2, slow=0.3)
    im[s["omega_cmd"]] = 1.5
    drive.write(0.0)
    wait_until(lambda: drive.timeouts > 0, 10.0, what="the slow write to time out")
    emu.set_mode(2, slow=0.0)
    drive.safe()
    assert emu.omega_cmd == 0.0


def test_configure_fails_naming_the_unit_when_it_never_answers(emu, mb, make):
    emu.set_mode(1, silent=True)
    loadcell, _, _ = make("loadcell", **{**LOADCELL, "first_timeout": 0.5})
    mb.configure()
    with pytest.raises(Exception, match="no complete sample from unit 1 .* within 0.5 s: unit 1: no reply"):
        loadcell.configure()


def test_the_port_is_taken_exclusively(emu, mb, transport):
    if transport == "tcp":
        pytest.skip("a TCP server takes many clients (two in one station are refused by the claims)")
    mb.configure()
    second = client(emu)
    second.name = "mb2"
    with pytest.raises(PortBusyError, match="is in use by device 'mb'"):
        second.configure()
    second.close()


def test_a_link_whose_port_fails_faults_at_end_of_scan(emu, mb, make, transport):
    loadcell, _, _ = make("loadcell", **LOADCELL)
    start(mb, loadcell)
    assert mb.end_of_scan(0.0) == Status.OK
    emu.stop()                                                 # the pty closes / the server goes away
    if transport == "rtu":
        wait_until(lambda: mb.end_of_scan(0.0) == Status.FAULT, 10.0)
        assert "the link 'mb' failed on port" in mb.fault_reason
    wait_until(lambda: loadcell.read(0.0) == Status.STALE, 10.0)


def test_coils_and_discrete_inputs(emu, mb, make):
    bits = {"unit_id": 2, "max_age": 0.5,
            "inputs": {"ready": {"table": "discrete", "address": 0}, "other": {"table": "discrete", "address": 1}},
            "outputs": {"enable": {"table": "coil", "address": 0, "safe": 0},
                        "brake": {"table": "coil", "address": 1, "safe": 1},
                        "light": {"table": "coil", "address": 2}}}
    dev, im, s = make("bits", **bits)
    assert [(b.table, b.start, b.count) for b in dev.plan.reads] == [("discrete", 0, 2)]
    assert [(b.table, b.start, b.count) for b in dev.plan.writes] == [("coil", 0, 3)]
    start(mb, dev)
    assert emu.registers(2, "coil", 0, 3) == [0, 1, 0]        # activate wrote the safe values (FC 15, read back)
    wait_until(lambda: dev.read(0.0) == Status.OK, 10.0)
    assert im[s["ready"]] == 1.0 and im[s["other"]] == 0.0
    im[s["enable"]], im[s["brake"]], im[s["light"]] = 1.0, 0.0, 1.0
    dev.write(0.0)
    wait_until(lambda: emu.registers(2, "coil", 0, 3) == [1, 0, 1], 10.0)
    dev.safe()
    assert emu.registers(2, "coil", 0, 3) == [0, 1, 0]

"""cia402.drive on python-can's slcan interface through the fake adapter's faults: bus errors, bus-off, unplugged."""
from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from typing import Any

import pytest
import serial

from hilsplc import DeviceError, Status
from hilsplc.testing import standalone, wait_until
from hilsplc_can import CanBus
from hilsplc_can.slcan_emulator import SlcanAdapter
from hilsplc_cia402 import Cia402Drive
from hilsplc_cia402.emulator import FAULT, QUICK_STOP, DriveEmulator

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a pty")


class SlcanRig:
    """A drive emulator behind the fake adapter, a can.bus on slcan and one drive, scanned by hand."""

    def __init__(self, channel: str):
        self.adapter = SlcanAdapter(channel)
        self.emu = DriveEmulator(channel, 2)
        self.bus, _, _ = standalone(CanBus, name="can0", interface="slcan", channel=self.adapter.port,
                                    options={"sleep_after_open": 0})
        self.drive, self.image, self.slots = standalone(Cia402Drive, name="wheel", lookup=lambda n: self.bus,
                                                        node_id=2, consumer_heartbeat=0.1,
                                                        max_missed_syncs=50)  # TPDOs late on a loaded machine
        self.drive.link()
        self.bus.configure()
        self.drive.configure()
        self.drive.activate()
        self.seen: list[int] = []

    def scan(self) -> int:
        """read, write, end of scan (SYNC, heartbeat); the bus's status."""
        self.seen.append(self.drive.read(0.0))
        self.drive.write(0.0)
        return self.bus.end_of_scan(0.0)

    def close(self) -> None:
        for step in (self.drive.safe, self.drive.deactivate, self.drive.close):
            try:
                step()
            except DeviceError:           # the adapter is off the bus or gone: nothing confirms the stop
                pass
        self.bus.close()
        self.adapter.close()
        self.emu.close()


@pytest.fixture
def rig(request: pytest.FixtureRequest) -> Iterator[SlcanRig]:
    r = SlcanRig(f"cia402-slcan-{request.node.name}")
    yield r
    r.close()


@pytest.mark.realtime
@pytest.mark.slow
@pytest.mark.parametrize(("fault", "drive_status", "bus_reason"), [
    ("bus_off", Status.FAULT, "reports error_passive, bus_error (status 0xA0) in 3 status polls in a row"),
    ("bus_errors", Status.OK, "reports bus_error (status 0x80) in 3 status polls in a row"),
    ("unplug", Status.FAULT, "the CAN adapter failed (slcan '{port}'): "),
])
def test_adapter_faults_reach_the_bus_and_the_drive(rig: SlcanRig, fault: str, drive_status: int,
                                                    bus_reason: str) -> None:
    """Bus-off and unplugged: no frames (the drive's heartbeat is lost: FAULT; the drive, no longer hearing hilsplc,
    quick-stops by itself); bus errors with frames still flowing: only can.bus sees them. can.bus faults each time."""
    rig.image[rig.slots["cmd"]] = 2.0
    wait_until(lambda: rig.scan() == Status.OK and rig.emu.velocity > 1000, 5.0, what="the drive turning")
    rig.seen.clear()
    {"bus_off": rig.adapter.bus_off, "bus_errors": lambda: rig.adapter.set_status_flags(0x80),
     "unplug": rig.adapter.unplug}[fault]()
    wait_until(lambda: rig.scan() == Status.FAULT and rig.seen[-1] == drive_status, 5.0, interval=0.01,
               what=lambda: f"bus FAULT, drive {drive_status}: {rig.bus.fault_reason!r} {rig.drive.fault_reason!r}")
    assert bus_reason.format(port=rig.adapter.port) in rig.bus.fault_reason
    if drive_status == Status.OK:
        assert set(rig.seen) == {Status.OK} and rig.emu.velocity > 1000
    else:
        assert "the drive's heartbeat is" in rig.drive.fault_reason, rig.drive.fault_reason
        wait_until(lambda: rig.emu.state == QUICK_STOP and rig.emu.velocity == 0.0, 2.0,
                   what=lambda: f"quick stop (state 0x{rig.emu.state:04X}, velocity {rig.emu.velocity})")


def test_the_emulator_process_takes_adapter_and_drive_faults_on_stdin() -> None:
    proc = subprocess.Popen([sys.executable, "-m", "hilsplc_cia402.emulator", "--print-every", "0.02"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdin is not None and proc.stdout is not None
    try:
        port = proc.stdout.readline().strip()
        with serial.Serial(port, timeout=2.0) as host:
            def status() -> bytes:
                host.write(b"F\r")
                return bytes(host.read_until(b"\r"))
            assert status() == b"F00\r"
            proc.stdin.write("bus_off\nflags 0x08\nnonsense\ninject fault\n")
            proc.stdin.flush()
            wait_until(lambda: status() == b"FA8\r", 5.0, what="the adapter bus-off with overrun")
        lines: Any = (proc.stdout.readline() for _ in range(500))   # 10 s of state lines at most
        assert any(f"sw=0x{FAULT:04X}" in line for line in lines), "the drive never went to FAULT"
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0 and "error: unknown command 'nonsense'" in err and "Traceback" not in err, err

"""odrive.axis against the emulator in another process, behind a fake slcan adapter on a pty."""
from __future__ import annotations

import math
import re
import subprocess
import sys

import can
import pytest

from hilsplc import DeviceError, Status
from hilsplc.testing import standalone, wait_until
from hilsplc_can import CanBus
from hilsplc_odrive import ODriveAxis


@pytest.fixture
def emulator():
    """``start(*args)``: the emulator process; returns (process, pty path)."""
    procs = []

    def start(*args):
        proc = subprocess.Popen([sys.executable, "-m", "hilsplc_odrive.emulator", "--node", "1", *args],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        procs.append(proc)
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/"), path
        return proc, path

    yield start
    for proc in procs:
        try:
            proc.stdin.write("quit\n")
            proc.stdin.close()
        except OSError:
            pass
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def command(proc, line):
    proc.stdin.write(line + "\n")
    proc.stdin.flush()


@pytest.fixture
def slcan_axis():
    made = []

    def make(path, **params):
        bus, _, _ = standalone(CanBus, name="can0", interface="slcan", channel=path, options={"sleep_after_open": 0})
        bus.configure()
        axis, image, slots = standalone(ODriveAxis, period=0.01, name="wheel", node_id=1,
                                        lookup=lambda n: bus, **params)
        axis.link()
        made.append((axis, bus))
        return axis, bus, image, slots

    yield make
    for axis, bus in made:
        axis.close()
        try:
            bus.close()
        except can.CanOperationError:  # can.bus 0.1 lets shutdown()'s "C" to an unplugged adapter raise
            pass


def scan_until(axis, image, slots, status, cmd=0.0):
    def scan():
        image[slots["cmd"]] = cmd
        st = axis.read(0.0)
        axis.write(0.0)
        axis.can.end_of_scan(0.0)  # the bus sends the queued set input vel
        return st == status
    wait_until(scan, 3.0, interval=0.01, what=lambda: f"{status}; fault {axis.fault_reason!r}")


def test_drive_the_axis_across_processes_then_lose_the_heartbeat(emulator, slcan_axis):
    proc, path = emulator()
    axis, bus, image, slots = slcan_axis(path)
    axis.configure()
    axis.activate()

    def following():
        scan_until(axis, image, slots, Status.OK, cmd=math.pi)
        return abs(image[slots["vel"]] - math.pi) < 1e-2
    wait_until(following, 5.0, what=lambda: f"vel {image[slots['vel']]} (want pi rad/s)")
    command(proc, "heartbeat off")
    scan_until(axis, image, slots, Status.FAULT)
    assert "no heartbeat from node 1 on bus 'can0' (slcan " in axis.fault_reason


@pytest.mark.realtime
@pytest.mark.slow
def test_an_unplugged_adapter_faults_the_bus_and_the_axis(emulator, slcan_axis):
    proc, path = emulator()
    axis, bus, image, slots = slcan_axis(path)
    axis.configure()
    axis.activate()
    scan_until(axis, image, slots, Status.OK)
    command(proc, "unplug")
    scan_until(axis, image, slots, Status.FAULT)
    assert "no heartbeat" in axis.fault_reason
    wait_until(lambda: bus.end_of_scan(0.0) == Status.FAULT, 3.0, what="can.bus to see the adapter gone")
    assert bus.fault_reason.startswith(f"the CAN adapter failed (slcan {path!r}): ")
    with pytest.raises(DeviceError, match="not known to be stopped"):
        axis.safe()


def test_refusing_closed_loop_across_processes(emulator, slcan_axis):
    _, path = emulator("--refuse-closed-loop")
    axis, _, _, _ = slcan_axis(path)
    axis.configure()
    with pytest.raises(DeviceError, match="refused closed loop"):
        axis.activate()


@pytest.mark.realtime
@pytest.mark.slow
@pytest.mark.parametrize(("inject", "axis_status", "bus_reason"), [
    ("bus_off", Status.FAULT, "reports error_passive, bus_error (status 0xA0) in 3 status polls in a row"),
    ("flags 0x80", Status.OK, "reports bus_error (status 0x80) in 3 status polls in a row"),
    ("drop_tx on", Status.OK, "refused {n} commands in a row (BEL)"),
])
def test_adapter_faults_reach_the_bus_and_the_axis_sees_what_is_missing(emulator, slcan_axis, inject, axis_status,
                                                                        bus_reason):
    """Bus-off: no frames either way (the axis loses its heartbeat); bus errors, refused frames: only can.bus sees
    them (the axis's frames still come), and it faults naming the port and the flags."""
    proc, path = emulator()
    axis, bus, image, slots = slcan_axis(path)
    axis.configure()
    axis.activate()
    scan_until(axis, image, slots, Status.OK)
    command(proc, inject)
    seen = []

    def scan():
        image[slots["cmd"]] = 1.0
        seen.append(axis.read(0.0))
        axis.write(0.0)
        return bus.end_of_scan(0.0) == Status.FAULT and seen[-1] == axis_status
    wait_until(scan, 5.0, interval=0.01, what=lambda: f"bus FAULT and axis {axis_status}: {bus.fault_reason!r}, "
                                                      f"{axis.fault_reason!r}, {bus.__dict__.get('warning_counts')}")
    assert bus.fault_reason.startswith(f"the slcan adapter on {path} ")
    if "{n}" in bus_reason:  # at least the limit (5): a scan's several frames may be refused after the last check
        n = re.search(r"refused (\d+) commands", bus.fault_reason)
        assert n and int(n.group(1)) >= 5 and bus_reason.format(n=n.group(1)) in bus.fault_reason, bus.fault_reason
    else:
        assert bus_reason in bus.fault_reason, bus.fault_reason
    if axis_status == Status.OK:
        assert set(seen) == {Status.OK}
    else:
        assert "no heartbeat from node 1" in axis.fault_reason

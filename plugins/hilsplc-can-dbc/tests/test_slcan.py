"""dbc.device on python-can's slcan interface, against the emulator in another process behind a fake adapter."""
from __future__ import annotations

import csv
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from hilsplc import Status
from hilsplc.testing import EmulatorProcess, standalone, wait_until
from hilsplc_can import CanBus
from hilsplc_can_dbc import DbcDevice
from hilsplc_can_dbc.emulator import EXAMPLE_DBC

from .conftest import COMMAND, SENSOR

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a pty")


class Remote(EmulatorProcess):
    """``python -m hilsplc_can_dbc.emulator`` in a child process, driven through its stdin."""

    def __init__(self, *args: str):
        super().__init__("hilsplc_can_dbc.emulator", *args)
        assert self.port.startswith("/dev/"), self.port


@pytest.fixture
def remote() -> Iterator[Remote]:
    r = Remote("--dbc", str(EXAMPLE_DBC), "--set", "ForceSensor.Fx=4.33", "--set", "ForceSensor.Fz=60")
    yield r
    r.close()


@pytest.fixture
def slcan_bus(remote: Remote) -> Iterator[CanBus]:
    bus, _, _ = standalone(CanBus, name="can0", interface="slcan", channel=remote.port,
                           options={"sleep_after_open": 0})
    bus.configure()
    yield bus
    try:
        bus.close()
    except can.CanOperationError:  # can.bus's close() after an unplug: python-can's slcan shutdown writes "C"
        pass


def build(bus: CanBus, **params: object) -> tuple[DbcDevice, list[float], dict[str, int]]:
    dev, image, slots = standalone(DbcDevice, period=0.01, name="dbc", lookup=lambda n: bus, dbc=str(EXAMPLE_DBC),
                                   **params)
    dev.link()
    return dev, image, slots


def test_reads_across_processes_and_an_unplugged_adapter_is_a_fault_and_stale(remote, slcan_bus):
    dev, image, slots = build(slcan_bus, inputs=SENSOR, outputs=COMMAND)
    try:
        dev.configure()
        dev.activate()
        wait_until(lambda: dev.read(0.0) == Status.OK, 5.0, what="a first OK read")
        assert image[slots["F_hat"]] == pytest.approx(4.33) and image[slots["Fz"]] == pytest.approx(60.0)
        image[slots["omega"]] = 10.0
        assert dev.write(0.0) == Status.OK and slcan_bus.end_of_scan(0.0) == Status.OK and slcan_bus.frames_sent == 1
        assert remote.command("set ForceSensor.Fx -2.5") == "ok set ForceSensor.Fx -2.5"
        wait_until(lambda: dev.read(0.0) == Status.OK and image[slots["F_hat"]] == pytest.approx(-2.5), 5.0,
                   what="the new Fx across the pty")
        assert remote.command("missing ForceSensor") == "ok missing ForceSensor"
        wait_until(lambda: dev.read(0.0) == Status.STALE, 5.0, what="STALE with the message missing")
        assert "CAN message 0x181 ForceSensor" in dev.stale_reason
        remote.command("present ForceSensor")
        wait_until(lambda: dev.read(0.0) == Status.OK, 5.0, what="OK again")
        assert remote.command("unplug") == "ok unplug"
        wait_until(lambda: slcan_bus.end_of_scan(0.0) == Status.FAULT, 5.0, what="the bus to report the adapter")
        assert slcan_bus.fault_reason.startswith(f"the CAN adapter failed (slcan {remote.port!r}): ")
        wait_until(lambda: dev.read(0.0) == Status.STALE, 5.0, what="STALE after unplugging")
        assert dev.write(0.0) == Status.OK  # sending to a gone adapter never raises: the bus counts it
    finally:
        dev.close()


def test_bad_dlc_across_processes_is_a_counted_warning(remote, slcan_bus):
    dev, _, _ = build(slcan_bus, inputs=SENSOR)
    try:
        dev.configure()
        remote.command("bad_dlc ForceSensor")
        wait_until(lambda: dev.read(0.0) == Status.STALE and dev.warning_counts.get("bad_dlc"), 5.0,
                   what="bad_dlc warnings")
    finally:
        dev.close()


@pytest.mark.parametrize(("inject", "dev_status", "bus_reason"), [
    ("bus_off", Status.STALE, "reports error_passive, bus_error (status 0xA0) in 3 status polls in a row"),
    ("flags 0xA0", Status.OK, "reports error_passive, bus_error (status 0xA0) in 3 status polls in a row"),
])
def test_bus_errors_and_bus_off_fault_the_bus_and_bus_off_makes_the_device_stale(remote, slcan_bus, inject, dev_status,
                                                                                bus_reason):
    """Bus-off: the adapter forwards nothing, the device's messages go missing (STALE); bus errors with frames still
    flowing: only can.bus sees them. Either way can.bus faults naming the port and the flags. (``max_age`` 0.5 s,
    not the DBC's 3 x 10 ms: the emulator's process may stall that long on a loaded machine, and the point is
    whether frames flow at all.)"""
    dev, image, slots = build(slcan_bus, inputs=SENSOR, outputs=COMMAND, max_age=0.5)
    try:
        dev.configure()
        dev.activate()
        wait_until(lambda: dev.read(0.0) == Status.OK, 5.0, what="a first OK read")
        assert remote.command(inject) == f"ok {inject}"
        seen: list[int] = []

        def scan() -> bool:
            seen.append(dev.read(0.0))
            dev.write(0.0)
            return slcan_bus.end_of_scan(0.0) == Status.FAULT and seen[-1] == dev_status
        wait_until(scan, 5.0, interval=0.01, what=lambda: f"bus FAULT, device {dev_status}: {slcan_bus.fault_reason!r}")
        assert slcan_bus.fault_reason.startswith(f"the slcan adapter on {remote.port} ")
        assert bus_reason in slcan_bus.fault_reason
        if dev_status == Status.OK:
            assert set(seen) == {Status.OK}
        else:
            assert "CAN message 0x181 ForceSensor" in dev.stale_reason
        assert remote.command("recover") == "ok recover" and remote.command("flags 0") == "ok flags 0"
        wait_until(lambda: slcan_bus.end_of_scan(0.0) == Status.OK and dev.read(0.0) == Status.OK, 5.0,
                   what="bus and device OK again")
    finally:
        dev.close()


GARBLED = [b"t18211\r", b"\xff\xfe\x00noise\r", b"tXYZ0\r", b"FZZ\r", b"T1FFFFFFF9\r", b"t7FF8" + b"0" * 15 + b"\r"]
"""Garbled lines an adapter may send (none ends in BEL, which would also count as a refusal)."""


def test_garbled_lines_between_good_frames_are_counted_and_the_run_completes(remote, tmp_path):
    """A whole run (hilsplc.Session, real-time clock) on the slcan adapter of the emulator's process while the
    adapter sends garbled lines between its good frames: the run ends by its duration, the force sensor's frames
    keep arriving (every scan reads Fx = 4.33 N), and can0 counts each garbled line as one malformed_frame warning
    (python-can's own parser raised ValueError at the first one, and the run faulted: "CAN adapter failed")."""
    import random
    import threading

    import hilsplc

    station = Path(__file__).resolve().parents[3] / "stations" / "can-dbc-example.yaml"
    session = hilsplc.Session(station, overrides=[
        "devices.can0.interface=slcan", f"devices.can0.channel={remote.port}", "devices.can0.bitrate=null",
        "devices.can0.options={sleep_after_open: 0}", "devices.force.max_age=1 s",   # margins of a loaded machine
        "scan.overrun={max_consecutive: 1000, max_scan_periods: 100}", "scan.clock=realtime"])
    exe = session.executive(tmp_path / "run", duration=4.0)
    result: list[hilsplc.RunResult] = []
    runner = threading.Thread(target=lambda: result.append(exe.run()))
    runner.start()
    rng = random.Random(16)
    injected = 0
    try:
        wait_until(lambda: exe.state.scans >= 3 or not runner.is_alive(), 20.0, what="the first scans")
        for _ in range(40):
            line = rng.choice(GARBLED)
            assert remote.command(f"inject {line.hex()}") == f"ok inject {line.hex()}"
            injected += 1
            time.sleep(rng.uniform(0.0, 0.04))
    finally:
        runner.join(60)
    r = result[0]
    assert r.ended == "duration", r.reason
    s = r.summary
    assert s["device_warnings"]["can0"] == {"malformed_frame": injected}, s["device_warnings"]
    assert s["device_counts"]["force"]["fault"] == 0 and s["device_counts"]["force"]["ok"] >= 30
    with (tmp_path / "run" / "scan.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == s["scans"] and [float(row["F_hat[N]"]) for row in rows] == [pytest.approx(4.33)] * len(rows)

"""stations/cia402-example.yaml: checked without hardware, run in a hilsplc process against two emulated
drives behind a fake slcan adapter, and SIGKILLed: the drives must stop by themselves (consumer heartbeat)."""
from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from hilsplc.testing import wait_until
from hilsplc_can.slcan_emulator import SlcanAdapter
from hilsplc_cia402.emulator import ENABLED, QUICK_STOP, DriveEmulator

ROOT = Path(__file__).resolve().parents[3]
STATION = ROOT / "stations" / "cia402-example.yaml"

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a pty")


LOADED = ["--set", "scan.overrun.grace_scans=50", "--set", "scan.overrun.max_scan_periods=100",
          "--set", "scan.overrun.max_consecutive=100",
          *(arg for drive in ("wheel", "carriage") for arg in ("--set", f"devices.{drive}.watchdog=1 s",
                                                                "--set", f"devices.{drive}.stale_limit=1 s",
                                                                "--set", f"devices.{drive}.sdo_timeout=1 s"))]
"""The margins of a loaded test machine for a run, where hilsplc or the emulated drives (threads of the test
process) stall for 0.1 s and more now and then: overruns in the first 0.5 s are counted but never fault, and
an overrun, a run of them, a drive's heartbeat (``watchdog``), its TPDOs and its SDO answers may each be 1 s late (the
station's limits are for a quiet rig computer). The drives' own ``consumer_heartbeat`` stays the station's."""


def slcan_args(port: str) -> list[str]:
    return ["--set", "devices.can0.interface=slcan", "--set", f"devices.can0.channel={port}",
            "--set", "devices.can0.options={sleep_after_open: 0}"]


def start_turning(adapter: SlcanAdapter, wheel: DriveEmulator, carriage: DriveEmulator,
                  tmp_path: Path) -> subprocess.Popen[str]:
    """A 60 s ``hilsplc run`` of the station over slcan, returned once both drives turn."""
    proc = subprocess.Popen([sys.executable, "-m", "hilsplc", "run", STATION, "--duration", "60", "--out",
                             tmp_path / "run", *slcan_args(adapter.port), *LOADED], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        wait_until(lambda: wheel.state == ENABLED and wheel.velocity > 1000 and carriage.velocity > 1000
                   or proc.poll() is not None, 30.0, what="both drives turning")
    except AssertionError:
        proc.kill()
        proc.wait(10)
        raise
    assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
    return proc


@pytest.fixture
def drives(request):
    channel = f"cia402-station-{request.node.name}"
    with SlcanAdapter(channel) as adapter, DriveEmulator(channel, 2) as wheel, DriveEmulator(channel, 3) as carriage:
        yield adapter, wheel, carriage


def test_check_validates_the_example_without_hardware():
    r = subprocess.run([sys.executable, "-m", "hilsplc", "check", STATION], capture_output=True, text=True,
                       timeout=60, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert "wheel (cia402.drive), carriage (cia402.drive)" in r.stdout


@pytest.mark.realtime
@pytest.mark.slow
def test_a_run_over_slcan_drives_both_with_one_sync_per_scan(drives, tmp_path):
    adapter, wheel, carriage = drives
    out = tmp_path / "run"
    # on a loaded machine hilsplc may also be silent longer than the drives' 0.3 s consumer heartbeat
    consumer = [arg for drive in ("wheel", "carriage") for arg in ("--set", f"devices.{drive}.consumer_heartbeat=2 s")]
    r = subprocess.run([sys.executable, "-m", "hilsplc", "run", STATION, "--duration", "1", "--out", out,
                        *slcan_args(adapter.port), *LOADED, *consumer], capture_output=True, text=True, timeout=60,
                       cwd=ROOT)
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["devices"]["wheel"]["serial"] == 0x1234 and summary["device_warnings"] == {}
    assert summary["safe_state"]["wheel"] == {"safe": "done", "deactivate": "done", "close": "done"}
    with (out / "scan.csv").open() as f:
        rows = list(csv.DictReader(f))
    # one SYNC per scan (as many as rows: 100 scans, less any a loaded machine skipped), and one per
    # period the priming waited (the drives' first reads are STALE until a TPDO answers a SYNC: the
    # priming's end-of-scan actions send it)
    waits = summary["priming"]["waits"]
    assert waits >= 1 and summary["priming"]["reads"] == {"wheel": waits + 1, "carriage": waits + 1}
    assert len(rows) == summary["scans"] and summary["scans"] + summary["skipped_scans"] >= 100
    assert wheel.syncs == len(rows) + waits and carriage.syncs == len(rows) + waits and len(rows) > 50
    assert float(rows[-1]["omega[rad/s]"]) == pytest.approx(0.174533, rel=1e-3)
    assert float(rows[-1]["v[m/s]"]) == pytest.approx(0.005, rel=1e-3)
    assert wheel.target == 0 and wheel.consumer_ms == 0                # safe, then disarmed


@pytest.mark.realtime
@pytest.mark.slow
def test_after_sigkill_the_drives_stop_within_their_consumer_heartbeat(drives, tmp_path):
    adapter, wheel, carriage = drives
    proc = start_turning(adapter, wheel, carriage, tmp_path)
    try:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        consumer = 0.3
        wait_until(lambda: wheel.velocity == 0.0 and carriage.velocity == 0.0, consumer + 2.0,  # + a loaded machine
                   what=lambda: f"both stopped (wheel {wheel.velocity}, carriage {carriage.velocity})")
        assert wheel.heartbeat_expired and wheel.state == QUICK_STOP and carriage.state == QUICK_STOP
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)


@pytest.mark.realtime
@pytest.mark.slow
def test_the_reset_command_clears_a_fault_without_a_run(request):
    channel = f"cia402-station-{request.node.name}"
    with SlcanAdapter(channel) as adapter, DriveEmulator(channel, 2, faults=["fault"]) as wheel:
        def reset(device: str) -> subprocess.CompletedProcess[str]:
            return subprocess.run([sys.executable, "-m", "hilsplc_cia402.reset", STATION, device,
                                   *slcan_args(adapter.port)], capture_output=True, text=True, timeout=60, cwd=ROOT)
        r = reset("wheel")
        assert r.returncode == 0, r.stderr
        assert "wheel: node 2: fault reset" in r.stdout and wheel.state == 0x40 and wheel.error_code == 0
        assert "is not in FAULT (SWITCH ON DISABLED): nothing to reset" in reset("wheel").stdout
        r = reset("can0")
        assert r.returncode == 1
        assert "'can0': a can.bus, not a cia402.drive (cia402 drives: wheel, carriage)" in r.stderr
        assert "Traceback" not in r.stderr


def test_hilsplc_safe_stops_a_drive_in_fault_through_safe_open(request):
    channel = f"cia402-station-{request.node.name}"
    with SlcanAdapter(channel) as adapter, DriveEmulator(channel, 2, faults=["fault"]) as wheel, \
            DriveEmulator(channel, 3) as carriage:
        wheel.target = carriage.target = 700
        r = subprocess.run([sys.executable, "-m", "hilsplc", "safe", STATION, *slcan_args(adapter.port)],
                           capture_output=True, text=True, timeout=60, cwd=ROOT)
        assert r.returncode == 0, r.stderr
        assert wheel.target == 0 and carriage.target == 0 and wheel.controlword == 0 and carriage.state == 0x40
        assert wheel.tpdo_maps_written == 0                              # safe_open mapped nothing


@pytest.mark.realtime
@pytest.mark.slow
def test_an_adapter_unplugged_mid_run_is_a_fault_and_no_hang(drives, tmp_path):
    adapter, wheel, carriage = drives
    proc = start_turning(adapter, wheel, carriage, tmp_path)
    try:
        adapter.close()                                                    # the pty goes away
        _, err = proc.communicate(timeout=30)
        assert proc.returncode == 3, err
        assert "Traceback" not in err and "devices.can0: the CAN adapter failed" in err, err
        assert "safe outputs NOT confirmed on carriage, wheel" in err             # honest: no SDO confirmed it
        wait_until(lambda: wheel.velocity == 0.0 and carriage.velocity == 0.0, 2.0,
                   what="both drives stopped (consumer heartbeat)")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)

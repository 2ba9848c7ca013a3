"""The example station: checked without opening the bus, refused with file:line:col for a bad DBC unit, and run
against the emulator in another process behind a fake slcan adapter."""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from hilsplc_can_dbc.emulator import EXAMPLE_DBC

from .test_slcan import Remote

ROOT = Path(__file__).resolve().parents[3]
STATION = ROOT / "stations" / "can-dbc-example.yaml"


def hilsplc(*args: object, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hilsplc", *map(str, args)], capture_output=True, text=True,
                          timeout=120, cwd=cwd)


def test_check_accepts_the_example_station():
    r = hilsplc("check", STATION)
    assert r.returncode == 0, r.stderr
    assert "force (dbc.device)" in r.stdout and "F_hat[N]" in r.stdout


def test_check_refuses_a_dbc_unit_hilsplc_cannot_convert_naming_file_line_and_signal(tmp_path):
    (tmp_path / "odd.dbc").write_text(EXAMPLE_DBC.read_text().replace('[-300|300] "N" Rig\n SG_ Fy',
                                                                      '[-300|300] "lbf" Rig\n SG_ Fy'))
    text = STATION.read_text().replace("../plugins/hilsplc-can-dbc/hilsplc_can_dbc/example.dbc", "odd.dbc")
    (tmp_path / "station.yaml").write_text(text)
    r = hilsplc("check", tmp_path / "station.yaml")
    assert r.returncode != 0 and "Traceback" not in r.stderr
    line = next(k for k, t in enumerate(text.splitlines(), 1) if t.strip().startswith("inputs:"))
    assert f"station.yaml:{line}:" in r.stderr
    assert "devices.force.inputs" in r.stderr
    sg = next(k for k, t in enumerate((tmp_path / "odd.dbc").read_text().splitlines(), 1) if t.startswith(" SG_ Fx "))
    assert f"odd.dbc:{sg}:42: message ForceSensor signal Fx has unit 'lbf', which hilsplc cannot convert" in r.stderr


@pytest.mark.realtime
@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a pty")
def test_runs_against_the_emulator_over_slcan(tmp_path):
    remote = Remote("--set", "ForceSensor.Fx=4.33", "--set", "ForceSensor.Fz=60")
    try:
        out = tmp_path / "run"
        r = hilsplc("run", STATION, "--duration", "2", "--out", out, "--set", "devices.can0.interface=slcan",
                    "--set", f"devices.can0.channel={remote.port}",
                    "--set", "devices.can0.options={sleep_after_open: 0}", "--set", "devices.can0.bitrate=null")
    finally:
        remote.close()
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["versions"]["hilsplc-can-dbc"] == "0.1.0"
    info = summary["devices"]["force"]
    assert info["received"] == {"0x181": "ForceSensor"} and info["bad_dlc"] == 0 and info["frames"] > 100
    with (out / "scan.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 20
    assert all(float(row["F_hat[N]"]) == pytest.approx(4.33) for row in rows), [row["F_hat[N]"] for row in rows]
    assert all(float(row["Fz[N]"]) == pytest.approx(60.0) for row in rows)


@pytest.mark.realtime
@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a pty")
def test_a_sensor_that_stops_mid_run_faults_the_run_quoting_the_message(tmp_path):
    from hilsplc.testing import wait_until
    remote = Remote("--set", "ForceSensor.Fx=4.33")
    out = tmp_path / "run"
    try:
        run = subprocess.Popen([sys.executable, "-m", "hilsplc", "run", str(STATION), "--duration", "60", "--out",
                                str(out), "--set", "devices.can0.interface=slcan",
                                "--set", f"devices.can0.channel={remote.port}",
                                "--set", "devices.can0.options={sleep_after_open: 0}",
                                "--set", "devices.can0.bitrate=null"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        try:
            scan_csv = out / "scan.csv"
            wait_until(lambda: scan_csv.exists() and len(scan_csv.read_text().splitlines()) > 3, 30.0,
                       what="the run's first scans")
            assert remote.command("missing ForceSensor") == "ok missing ForceSensor"
            _, stderr = run.communicate(timeout=30)  # a hang guard: the stale fault ends the run in a few scans
        finally:
            if run.poll() is None:
                run.kill()
                run.communicate()
    finally:
        remote.close()
    assert run.returncode != 0 and "Traceback" not in stderr
    assert "devices.force" in stderr and "CAN message 0x181 ForceSensor (multiplexed signal" in stderr, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["devices"]["force"]["bad_dlc"] == 0


@pytest.mark.slow
def test_check_refuses_a_dbc_unit_the_station_does_not_expect(tmp_path):
    text = STATION.read_text()
    text = text.replace("../plugins/hilsplc-can-dbc/hilsplc_can_dbc/example.dbc", str(EXAMPLE_DBC))
    text = "\n".join(t for t in text.splitlines() if not t.strip().startswith("units:"))
    (tmp_path / "station.yaml").write_text(text)
    r = hilsplc("check", tmp_path / "station.yaml")
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert ("signal 'omega_cmd' is written by blocks.command in [rad/s] but read by devices.force in [deg/s]"
            in r.stderr), r.stderr


def _slcan(port: str) -> list[str]:
    return ["--set", "devices.can0.interface=slcan", "--set", f"devices.can0.channel={port}",
            "--set", "devices.can0.options={sleep_after_open: 0}", "--set", "devices.can0.bitrate=null"]


def _omega(remote: Remote) -> float | None:
    """The node's newest WheelCommand.omega_cmd [deg/s] (None before the first)."""
    line = remote.command("received WheelCommand")
    assert line.startswith("ok received WheelCommand "), line
    fields = dict(f.split("=") for f in line.split()[3:] if "=" in f)
    return float(fields["omega_cmd"]) if "omega_cmd" in fields else None


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a pty")
@pytest.mark.parametrize("fault", ["unplug", "bus_off", "kill the emulator", "missing ForceSensor"])
def test_a_safe_output_counts_as_written_only_when_the_adapter_acknowledged_it(tmp_path, fault):
    """The adapter unplugged, bus-off, the emulator killed: the stop frame never reaches the node, so the run says
    NOT confirmed for the device (exit 3, safe_state). A stale sensor (the bus fine): the stop reaches the node and
    the run says the safe outputs were written."""
    from hilsplc.testing import wait_until
    remote = Remote("--set", "ForceSensor.Fx=4.33", "--set", "ForceSensor.Fz=60")
    out = tmp_path / "run"
    try:
        run = subprocess.Popen([sys.executable, "-m", "hilsplc", "run", str(STATION), "--duration", "60", "--out",
                                str(out), *_slcan(remote.port)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        try:
            wait_until(lambda: _omega(remote) is not None, 30.0, what="the node to receive the wheel command")
            assert _omega(remote) == pytest.approx(10.0)                   # the station's 10 deg/s
            if fault == "kill the emulator":
                remote.proc.kill()
                remote.proc.wait(10)
            else:
                assert remote.command(fault) == f"ok {fault}"
            _, stderr = run.communicate(timeout=60)
        finally:
            if run.poll() is None:
                run.kill()
                run.communicate()
        summary = json.loads((out / "summary.json").read_text())
        safe = summary["safe_state"]["force"]["safe"]
        assert run.returncode == 3 and "Traceback" not in stderr, stderr
        if fault == "missing ForceSensor":
            assert safe == "done" and "(safe outputs written)" in stderr, stderr
            assert _omega(remote) == 0.0                                       # the stop did reach the node
            return
        assert safe.startswith("NOT confirmed: the safe values were not sent: message 0x201 WheelCommand"), safe
        assert "safe outputs written" not in stderr and "safe outputs NOT confirmed on force" in stderr, stderr
        assert "NOT confirmed on force" in summary["reason"]
        if fault == "bus_off":
            assert remote.command("recover") == "ok recover"
            assert _omega(remote) == pytest.approx(10.0)                   # the stop never left: still 10 deg/s
    finally:
        if remote.proc.poll() is None:
            remote.close()

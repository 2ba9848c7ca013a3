"""The stations: checked without opening anything, refused with file:line:col and the key for a bad map, and run
against the emulator in another process (RTU on a pty and TCP), the HILS loop of the paper for 10 s."""
from __future__ import annotations

import csv
import json
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from hilsplc.testing import EmulatorProcess

ROOT = Path(__file__).resolve().parents[3]
EXAMPLE = ROOT / "stations" / "modbus-example.yaml"
HILS = ROOT / "stations" / "sim-exp1-hils-modbus.yaml"
linux = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a pty")


def hilsplc(*args: object, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hilsplc", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


@pytest.mark.parametrize("station", [EXAMPLE, HILS], ids=["example", "hils"])
def test_check_accepts_the_stations(station):
    r = hilsplc("check", station)
    assert r.returncode == 0, r.stderr
    assert "(modbus.client)" in r.stdout and "F_hat[N]" in r.stdout


BAD = {
    "bad table": ("F_hat: {table: input,", "F_hat: {table: inputs,",
                  "devices.loadcell.inputs.F_hat.table: table 'inputs' is not one of coil, discrete, input, holding"),
    "bad type": ("type: int16, scale: 0.01", "type: int24, scale: 0.01",
                 "devices.loadcell.inputs.F_hat.type: type 'int24' is not one of"),
    "overlap": ("T_hat: {table: holding, address: 2,", "T_hat: {table: input, address: 0,",
                "devices.loadcell.inputs.T_hat.address: inputs.T_hat (input registers 0..1) overlaps inputs.F_hat "
                "(input register 0)"),
    "read-only output": ("omega_cmd: {table: holding,", "omega_cmd: {table: input,",
                         "devices.drive.outputs.omega_cmd.table: output 'omega_cmd' is on the read-only input table"),
    "unknown bus": ("    bus: mb\n    unit_id: 2", "    bus: mb2\n    unit_id: 2",
                    "devices.drive.bus: 'mb2' is not a modbus.client device of this station"),
    "unit twice": ("unit_id: 2", "unit_id: 1",
                   "devices.drive.unit_id: unit_id 1 is also device 'loadcell' on link 'mb'"),
    "safe outside": ("min: -2, max: 2, safe: 0", "min: -2, max: 2, safe: 3",
                     "devices.drive.outputs.omega_cmd.safe: safe 3 is outside min..max"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_check_refuses_a_bad_map_naming_file_line_and_key(tmp_path, case):
    old, new, message = BAD[case]
    text = EXAMPLE.read_text()
    assert old in text
    text = text.replace(old, new, 1)
    (tmp_path / "station.yaml").write_text(text)
    r = hilsplc("check", tmp_path / "station.yaml")
    assert r.returncode != 0 and "Traceback" not in r.stderr, r.stderr
    assert re.search(r"station\.yaml:\d+:\d+: " + re.escape(message), r.stderr), r.stderr


def test_rtu_without_a_port_is_refused(tmp_path):
    (tmp_path / "s.yaml").write_text(EXAMPLE.read_text().replace("    port: /dev/ttyUSB0", "", 1))
    r = hilsplc("check", tmp_path / "s.yaml")
    assert r.returncode != 0 and "devices.mb.port: transport rtu needs a port" in r.stderr, r.stderr


class Remote(EmulatorProcess):
    """``python -m hilsplc_modbus.emulator`` in its own process; commands on its stdin."""

    def __init__(self, *args: str):
        super().__init__("hilsplc_modbus.emulator", *args, ready=True, cwd=ROOT, ends_at_eof=False)


@pytest.fixture
def remote(request: pytest.FixtureRequest) -> Iterator[Remote]:
    r = Remote(*getattr(request, "param", ()))
    yield r
    r.close()


def rows(out: Path) -> list[dict[str, str]]:
    with (out / "scan.csv").open() as f:
        return list(csv.DictReader(f))


@linux
@pytest.mark.slow
@pytest.mark.realtime
@pytest.mark.parametrize("remote", [(), ("--tcp",)], ids=["rtu", "tcp"], indirect=True)
def test_the_example_runs_against_the_emulator(tmp_path, remote):
    link = (["--set", f"devices.mb.port={remote.port}"] if "/" in remote.port else
            ["--set", "devices.mb.transport=tcp", "--set", f"devices.mb.tcp_port={remote.port.split(':')[1]}"])
    out = tmp_path / "run"
    r = hilsplc("run", EXAMPLE, "--duration", "2", "--out", out, "--set", "devices.mb.timeout=200ms",
                "--set", "devices.loadcell.max_age=500ms", "--set", "devices.drive.max_age=500ms", *link)
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["versions"]["hilsplc-modbus"] == "0.1.0"
    assert summary["safe_state"]["drive"]["safe"] == "done"
    data = rows(out)
    assert len(data) == 200
    assert float(data[-1]["omega[rad/s]"]) == pytest.approx(0.1745, abs=2e-3)   # the drive follows 10 deg/s
    assert remote.command("get 2 holding 100 2") == "ok get 2 holding 100 2 = 0 0"   # safe: omega_cmd 0


@linux
@pytest.mark.slow
@pytest.mark.realtime
def test_a_silent_drive_faults_the_run_and_its_safe_outputs_are_not_confirmed(tmp_path, remote):
    from hilsplc.testing import wait_until
    out = tmp_path / "run"
    run = subprocess.Popen([sys.executable, "-m", "hilsplc", "run", str(EXAMPLE), "--duration", "60", "--out", str(out),
                            "--set", f"devices.mb.port={remote.port}", "--set", "devices.mb.timeout=200ms",
                            "--set", "devices.drive.max_age=500ms", "--set", "devices.loadcell.max_age=500ms"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        wait_until(lambda: (out / "scan.csv").exists() and len((out / "scan.csv").read_text().splitlines()) > 5,
                   60.0, what="the run's first scans")
        assert remote.command("silence on 2") == "ok silence on 2"
        _, stderr = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.kill()
            run.communicate()
    assert run.returncode == 3 and "Traceback" not in stderr, stderr
    assert "run ended by a fault: devices.drive" in stderr and "unit 2: no reply within 200 ms" in stderr, stderr
    assert "safe outputs NOT confirmed on drive" in stderr, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["safe_state"]["drive"]["safe"].startswith("NOT confirmed: the safe outputs of unit 2")


@linux
@pytest.mark.slow
@pytest.mark.realtime
def test_the_hils_loop_runs_10_s_through_modbus(tmp_path, remote):
    """Exp. 1 through the emulator's soil: the velocity settles near the paper's 1.56e-2 m/s."""
    out = tmp_path / "run"
    r = hilsplc("run", HILS, "--duration", "10", "--out", out, "--set", f"devices.mb.port={remote.port}",
                "--set", "devices.mb.timeout=200ms", "--set", "devices.force.max_age=500ms",
                "--set", "devices.wheel.max_age=500ms", "--set", "devices.carriage.max_age=500ms")
    assert r.returncode == 0, r.stderr
    data = rows(out)
    assert len(data) == 100
    v = [float(row["v[m/s]"]) for row in data[-20:]]
    assert 0.010 < sum(v) / len(v) < 0.021, v
    assert float(data[-1]["F_hat[N]"]) == pytest.approx(4.33, abs=1.0)

"""The command line as a user meets it: exit status, messages, signals, the Table 2 comparison."""
from __future__ import annotations

import json
import signal
import subprocess
import sys

import pytest
from conftest import ROOT

from hilsplc.testing import wait_until

STATIONS = ROOT / "stations"


# real-time tests on a shared CI machine: count overruns, never fault on them
TOLERANT = ("--set", "scan.overrun.max_scan_periods=1e6", "--set", "scan.overrun.max_consecutive=1000000000")


def rows_in(csv):
    """Lines in the run's scan.csv so far (the header included; 0 before it exists)."""
    return len(csv.read_text().splitlines()) if csv.exists() else 0


def hilsplc(*args, cwd=None, env=None, timeout=120):
    return subprocess.run([sys.executable, "-m", "hilsplc", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=timeout)


@pytest.mark.slow
def test_check_valid_station():
    r = hilsplc("check", STATIONS / "sim-exp1-hils.yaml")
    assert r.returncode == 0, r.stderr
    assert "is valid" in r.stdout and "v[m/s]" in r.stdout


@pytest.mark.slow
def test_check_invalid_station_exit_2_no_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("station: {name: x}\nscan:\n  period: 0.1\nblocks:\n  dyn:\n    type: hils.dynamics\n    d: 1.5\n")
    r = hilsplc("check", bad)
    assert r.returncode == 2
    assert r.stderr.strip() == f"hilsplc: error: {bad}:7:8: blocks.dyn.d: must be at most 1.0, got 1.5"
    assert "Traceback" not in r.stderr


@pytest.mark.slow
def test_run_invalid_command_line_exit_2():
    r = hilsplc("run", STATIONS / "sim-exp1-hils.yaml", "--clock", "sundial")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    r = hilsplc("run", STATIONS / "missing.yaml")
    assert r.returncode == 2 and "cannot read station file" in r.stderr


@pytest.mark.slow
def test_run_refuses_to_overwrite(tmp_path):
    (tmp_path / "keep.txt").write_text("data")
    r = hilsplc("run", STATIONS / "sim-exp1-hils.yaml", "--out", tmp_path, "--duration", "1")
    assert r.returncode == 2 and "exists and is not an empty directory" in r.stderr
    assert (tmp_path / "keep.txt").read_text() == "data"


@pytest.mark.slow
def test_run_fault_exit_3(tmp_path):
    out = tmp_path / "run"
    # a sensor that sees nothing: the station faults when the soil model cannot carry the load
    r = hilsplc("run", STATIONS / "sim-exp1-hils.yaml", "--out", out, "--duration", "2",
                "--set", "devices.testbed.W=1e6")
    assert r.returncode == 3, r.stderr
    assert "run ended by a fault" in r.stderr and "Traceback" not in r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended"] == "fault" and summary["exit_code"] == 3


@pytest.mark.slow
def test_plugins_lists_types_with_distribution():
    r = hilsplc("plugins", "--json")
    assert r.returncode == 0
    rows = {row["type"]: row for row in json.loads(r.stdout)}
    assert rows["hils.dynamics"]["distribution"] == "hilsplc"
    assert rows["sim.force_sensor"]["kind"] == "device"
    assert rows["serial.scale"]["distribution"] == "hilsplc-serial-scale"
    r = hilsplc("plugins", "--params")
    assert "d: float [1] 0.0<=x<=1.0 default 0.994" in r.stdout


@pytest.mark.slow
def test_exp1_hils_and_actual_compare(tmp_path):
    h, a = tmp_path / "hils", tmp_path / "actual"
    r1 = hilsplc("run", STATIONS / "sim-exp1-hils.yaml", "--out", h)
    r2 = hilsplc("run", STATIONS / "sim-exp1-actual.yaml", "--out", a)
    assert r1.returncode == 0 and r2.returncode == 0, r1.stderr + r2.stderr
    r = hilsplc("compare", h, a, "--json")
    assert r.returncode == 0, r.stderr
    c = json.loads(r.stdout)
    va, vh = c["actual"]["average_velocity"], c["hils"]["average_velocity"]
    # the paper: 1.56e-2 m/s actual, 1.58e-2 m/s HILS
    assert 1.3e-2 < va < 1.8e-2 and 1.3e-2 < vh < 1.8e-2
    assert c["average_relative_error"] < 0.05
    # the HILS feels a much larger force at t = dt than the self-propelled wheel (paper: 25.02 vs 2.55 N):
    # its carriage has not moved yet, while the free carriage is already near DP = F_D
    assert c["hils"]["max_force_at_dt"] > 15.0
    assert c["actual"]["max_force_at_dt"] < 4.33 + 1.0
    assert c["hils"]["max_force_at_dt"] > 3 * c["actual"]["max_force_at_dt"]
    text = hilsplc("compare", h, a).stdout
    assert "Average velocity at steady state" in text and "Average of relative error" in text


def test_compare_bad_run_dir(tmp_path):
    r = hilsplc("compare", tmp_path, tmp_path)
    assert r.returncode == 2 and "scan.csv" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.realtime
@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_signal_stops_a_realtime_run_safely(tmp_path, signum):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "hilsplc", "run", str(STATIONS / "sim-exp1-hils.yaml"),
                             "--clock", "realtime", "--duration", "60", "--set", "scan.period=0.01", *TOLERANT,
                             "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    csv = out / "scan.csv"
    wait_until(lambda: rows_in(csv) >= 20, 30, interval=0.05, what=lambda: f"20 rows in {csv}, {rows_in(csv)}")
    proc.send_signal(signum)
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 0, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended"] == "stopped" and summary["reason"] == signal.Signals(signum).name
    assert summary["clock"] == "realtime"
    rows = csv.read_text().splitlines()
    assert len(rows) - 1 == summary["scans"] >= 20
    # the simulated testbed moves on the real-time clock too (scan time from 0)
    col = rows[0].split(",").index("x[m]")
    assert float(rows[-1].split(",")[col]) > 0.0


@pytest.mark.realtime
@pytest.mark.slow
@pytest.mark.parametrize("writer", ["scan", "process"])
def test_sigkill_loses_no_completed_scan(tmp_path, writer):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "hilsplc", "run", str(STATIONS / "sim-exp1-hils.yaml"),
                             "--clock", "realtime", "--duration", "60", "--set", "scan.period=0.005", *TOLERANT,
                             "--set", f"record.csv_writer={writer}", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    csv = out / "scan.csv"
    wait_until(lambda: rows_in(csv) >= 50, 30, interval=0.02, what=lambda: f"50 rows in {csv}, {rows_in(csv)}")
    proc.kill()
    proc.wait(timeout=10)
    if writer == "process":  # the writer process writes the committed rows, then exits: the size settles
        sizes = [-1]
        wait_until(lambda: sizes.append(csv.stat().st_size) or sizes[-1] == sizes[-2], 10, interval=0.3,
                   what="the writer process to finish")
    lines = csv.read_text().splitlines()
    ncol = len(lines[0].split(","))
    assert len(lines) >= 50
    # every row that reached the file is complete, and scan times are consecutive slots
    assert all(len(line.split(",")) == ncol for line in lines[1:])
    times = [float(line.split(",")[0]) for line in lines[1:]]
    assert times[0] == 0.0 and all(b > a for a, b in zip(times, times[1:]))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended"] is None  # the process never got to write its final summary


@pytest.mark.slow
def test_safe_command():
    r = hilsplc("safe", STATIONS / "sim-exp1-hils.yaml")
    assert r.returncode == 0, r.stderr
    assert "safe outputs applied to every device" in r.stdout


@pytest.mark.realtime
@pytest.mark.slow
def test_a_station_with_a_hardware_plugin_runs_against_its_emulator(tmp_path):
    # the serial scale is found through its entry point and read every scan on the real-time clock
    from hilsplc_serial_scale.emulator import ScaleEmulator
    out = tmp_path / "run"
    with ScaleEmulator(position=12.5) as emu:
        r = hilsplc("run", STATIONS / "sim-exp1-hils-serial-scale.yaml", "--duration", "1", "--out", out,
                    "--set", f"devices.x_scale.port={emu.port}", *TOLERANT)
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["clock"] == "realtime"  # a hardware device: real time by default
    assert summary["versions"]["hilsplc-serial-scale"] == "0.1.0"
    rows = (out / "scan.csv").read_text().splitlines()
    col = rows[0].split(",").index("x[m]")
    assert float(rows[-1].split(",")[col]) == pytest.approx(0.0125)
    r = hilsplc("run", STATIONS / "sim-exp1-hils-serial-scale.yaml", "--clock", "virtual", "--duration", "1")
    assert r.returncode == 2 and "drive real hardware" in r.stderr

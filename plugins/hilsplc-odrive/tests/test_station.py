"""The station odrive-example: checked as shipped, and run two seconds against the emulator process over slcan."""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
STATION = ROOT / "stations" / "odrive-example.yaml"


LOADED = ("--set", "scan.overrun.grace_scans=50", "--set", "scan.overrun.max_scan_periods=100",
          "--set", "scan.overrun.max_consecutive=100", "--set", "devices.wheel.heartbeat_timeout=1 s",
          "--set", "devices.wheel.stale_limit=1 s")
"""The margins of a loaded test machine, where hilsplc or the emulator's process stalls for 0.1 s and more
now and then: overruns in the first 0.5 s are counted but never fault, and an overrun, a run of them, a
heartbeat and the encoder may each be 1 s late (the station's limits are for a quiet rig computer). What the
tests assert (the axis follows its command; an injected failure is the fault) does not depend on them."""


def hilsplc(*args: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hilsplc", *map(str, args)], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)


@pytest.mark.slow
def test_check_accepts_the_example_station():
    r = hilsplc("check", STATION)
    assert r.returncode == 0, r.stderr
    assert "wheel (odrive.axis)" in r.stdout


def test_check_refuses_a_watchdog_key_naming_the_line_and_the_odrivetool_settings(tmp_path):
    """CAN simple cannot arm the axis watchdog: the key is refused, not copied into the summary as if armed."""
    text = STATION.read_text().replace("    safe_state: idle", "    watchdog: 0.2 s\n    safe_state: idle")
    (tmp_path / "station.yaml").write_text(text)
    line = next(k for k, t in enumerate(text.splitlines(), 1) if t.strip().startswith("watchdog:"))
    r = hilsplc("check", tmp_path / "station.yaml")
    assert r.returncode == 2 and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert f"station.yaml:{line}:" in r.stderr and "devices.wheel.watchdog: odrive.axis cannot arm" in r.stderr
    assert ("odrv0.axis0.config.watchdog_timeout = 0.2; odrv0.axis0.config.enable_watchdog = True; "
            "odrv0.save_configuration()") in r.stderr


@pytest.mark.realtime
@pytest.mark.slow
def test_runs_two_seconds_with_the_wheel_following_its_command(tmp_path):
    emu = subprocess.Popen([sys.executable, "-m", "hilsplc_odrive.emulator", "--node", "1"],
                           stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        path = emu.stdout.readline().strip()
        out = tmp_path / "run"
        r = hilsplc("run", STATION, "--duration", "2", "--out", out, "--set", "devices.can0.interface=slcan",
                    "--set", f"devices.can0.channel={path}", "--set", "devices.can0.options.sleep_after_open=0",
                    *LOADED)
    finally:
        emu.stdin.close()
        emu.wait(timeout=10)
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["versions"]["hilsplc-odrive"] == "0.1.0"
    assert summary["safe_state"]["wheel"]["safe"] == "done"
    with (out / "scan.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert summary["ended"] == "duration" and len(rows) > 100  # 200 scans, less any skipped on a loaded machine
    late = rows[len(rows) // 2:]
    assert all(float(row["omega[rad/s]"]) == pytest.approx(float(row["omega_cmd[rad/s]"]), rel=1e-3) for row in late)
    assert all(float(row["wheel_axis_state[1]"]) == 8.0 for row in late)


@pytest.mark.realtime
@pytest.mark.slow
@pytest.mark.parametrize(("inject", "reasons"), [
    ("heartbeat off", ("no heartbeat from node 1 on bus 'can0' (slcan",)),
    ("unplug", ("the CAN adapter failed", "no heartbeat from node 1 on bus 'can0' (slcan")),
    ("flags 0xA0", ("devices.can0: the slcan adapter on /dev/", "reports error_passive, bus_error (status 0xA0)")),
])
def test_a_failure_mid_run_ends_it_with_a_fault_naming_it_and_no_traceback(tmp_path, inject, reasons):
    """The emulator stops its heartbeat, its adapter is unplugged or reports bus errors, while ``hilsplc run`` runs
    (bus errors with the frames still flowing: only can.bus's end-of-scan FAULT ends the run)."""
    from hilsplc.testing import wait_until
    emu = subprocess.Popen([sys.executable, "-m", "hilsplc_odrive.emulator", "--node", "1"],
                           stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    out = tmp_path / "run"
    try:
        path = emu.stdout.readline().strip()
        run = subprocess.Popen([sys.executable, "-m", "hilsplc", "run", str(STATION), "--duration", "30", "--out",
                                str(out), "--set", "devices.can0.interface=slcan", "--set",
                                f"devices.can0.channel={path}", "--set", "devices.can0.options.sleep_after_open=0",
                                *LOADED],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        wait_until(lambda: (out / "scan.csv").exists() and (out / "scan.csv").stat().st_size > 2000, 30.0,
                   what="the run to record some scans")
        emu.stdin.write(inject + "\n")
        emu.stdin.flush()
        _, err = run.communicate(timeout=30)
    finally:
        emu.stdin.close()
        emu.wait(timeout=10)
    assert run.returncode == 3, err
    assert any(r in err for r in reasons) and "Traceback" not in err, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended"] == "fault" and any(r in summary["reason"] for r in reasons), summary["reason"]
    assert summary["safe_state"]["wheel"]["close"] == "done"

"""The station sim-exp1-hils-leptrino: checked without opening the port, and run against the emulator."""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from hilsplc_leptrino.emulator import LeptrinoEmulator

ROOT = Path(__file__).resolve().parents[3]
STATION = ROOT / "stations" / "sim-exp1-hils-leptrino.yaml"

pytestmark = pytest.mark.skipif(not sys.platform.startswith(("linux", "darwin")), reason="needs a pty")


def hilsplc(*args: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hilsplc", *map(str, args)], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)


@pytest.mark.slow
def test_check_does_not_open_the_port():
    r = hilsplc("check", STATION, "--set", "devices.force.port=/dev/does-not-exist-leptrino")
    assert r.returncode == 0, r.stderr
    assert "force (leptrino.ft_sensor)" in r.stdout


@pytest.mark.realtime
@pytest.mark.slow
def test_runs_ten_seconds_on_the_real_time_clock_with_f_hat_from_the_sensor(tmp_path):
    out = tmp_path / "run"
    with LeptrinoEmulator((4.33, 0.0, 60.0, 0.0, 0.0, 0.0), rate=1200.0) as emu:
        # a loaded test machine may overrun now and then: count those, do not fault on them
        r = hilsplc("run", STATION, "--duration", "10", "--out", out, "--set", f"devices.force.port={emu.port}",
                    "--set", "scan.overrun.max_consecutive=1000", "--set", "devices.force.stale_limit=1 s")
        fx, fz = emu.forces[0], emu.forces[2]
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["clock"] == "realtime"
    assert summary["versions"]["hilsplc-leptrino"] == "0.1.0"
    info = summary["devices"]["force"]
    assert info["model"] == "PFS080YS102U6" and info["corrupt"] == 0 and info["samples"] > 1000
    with (out / "scan.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) + summary["skipped_scans"] == 100
    resolution = 200.0 / 10000
    assert all(abs(float(row["F_hat[N]"]) - 4.33) <= resolution for row in rows), [r["F_hat[N]"] for r in rows]
    assert all(float(row["F_hat[N]"]) == pytest.approx(fx) for row in rows)
    assert all(float(row["Fz[N]"]) == pytest.approx(fz) for row in rows)


def test_a_first_scan_later_than_max_age_after_the_last_sample_holds_the_sensor_s_force(tmp_path, caplog):
    import logging
    import time

    from hilsplc import Session, Status
    from hilsplc.testing import wait_until

    with LeptrinoEmulator((4.33, 0.0, 60.0, 0.0, 0.0, 0.0), rate=1200.0) as emu:
        session = Session(STATION, clock="realtime", overrides=[
            f"devices.force.port={emu.port}", "devices.force.max_age=30 ms", "devices.force.stale_limit=1 s",
            "scan.overrun.max_consecutive=1000"])
        assembly = session.assembly
        force = next(d for d in assembly.devices if d.name == "force")
        block = assembly.blocks[0]
        reset = block.reset

        def reset_while_the_sensor_pauses() -> None:  # after every activate, before the priming
            reset()
            emu.set_silent(True)
            wait_until(lambda: time.monotonic() - force._latest[2] > 0.1, 5.0, what="the last sample 100 ms old")

        read, first_reads = force.read, []

        def read_and_resume(t: float) -> Status:  # the sensor speaks again once its first read was made
            st = read(t)
            if not first_reads:
                first_reads.append(st)
                emu.set_silent(False)
            return st

        block.reset = reset_while_the_sensor_pauses
        force.read = read_and_resume  # type: ignore[method-assign]  # the plan binds it before the priming
        out = tmp_path / "run"
        with caplog.at_level(logging.INFO, logger="hilsplc"):
            result = session.run(out, duration=0.5)
        fx = emu.forces[0]
    assert result.exit_code == 0, result.reason
    assert first_reads == [Status.STALE]  # the first read came more than max_age after the last sample
    assert "inputs primed before the first scan: force OK at read " in caplog.text
    with (out / "scan.csv").open() as f:
        first = next(csv.DictReader(f))
    assert float(first["t[s]"]) == 0.0 and float(first["F_hat[N]"]) == pytest.approx(fx) != 0.0

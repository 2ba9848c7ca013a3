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

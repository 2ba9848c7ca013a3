"""End to end: the emulated rig in its own process, ``hilsplc run stations/emulated-rig.yaml`` through the real
plugins on the real-time clock for 10 s at 10 Hz and at 100 Hz, against the pure simulation
(``sim-exp1-hils.yaml`` on the virtual clock, same duration and period): the same Table 2 steady velocity
within 3 %, and no fault. Then SIGTERM: the emulator exits 0 and removes its links and its ports file."""
from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from hilsplc.analysis.compare import compare
from hilsplc.analysis.runs import load_run
from hilsplc.testing import wait_until

ROOT = Path(__file__).resolve().parents[3]
STATION = ROOT / "stations" / "emulated-rig.yaml"
SIMULATION = ROOT / "stations" / "sim-exp1-hils.yaml"
DURATION = 10.0

pytestmark = [pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a pty"),
              pytest.mark.realtime, pytest.mark.slow,
              pytest.mark.xdist_group("rig-emulator-end-to-end")]  # one emulator (the module's fixture) for both rates


class Emulator:
    """``python -m hilsplc_rig_emulator`` in a subprocess, with its links and ports file under ``where``."""

    def __init__(self, where: Path, *args: str):
        self.links, self.ports_file = where / "links", where / "ports.json"
        self.proc = subprocess.Popen([sys.executable, "-m", "hilsplc_rig_emulator", "--links", str(self.links),
                                      "--ports-file", str(self.ports_file), *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            wait_until(lambda: self.ports_file.exists() or self.proc.poll() is not None, 30.0,
                       what="the emulator's ports file")
        except AssertionError:
            self.kill()
            raise
        assert self.proc.poll() is None, self.proc.communicate()[1]
        self.ports: dict[str, Any] = json.loads(self.ports_file.read_text())

    def station_args(self) -> list[str]:
        """The ``--set`` options that point the station at this emulator's links."""
        links = self.ports["links"]
        keys = {"can": "devices.can0.channel", "leptrino": "devices.force.port", "x_scale": "devices.x_scale.port",
                "z_scale": "devices.z_scale.port"}
        return [arg for name, key in keys.items() for arg in ("--set", f"{key}={links[name]}")]

    def stop(self) -> tuple[int, str, str]:
        self.proc.send_signal(signal.SIGTERM)
        out, err = self.proc.communicate(timeout=20)
        return self.proc.returncode, out, err

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate(timeout=20)


@pytest.fixture(scope="module")
def emulator(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Emulator]:
    emu = Emulator(tmp_path_factory.mktemp("rig"))
    try:
        yield emu
    finally:
        emu.kill()


def hilsplc(*args: Any) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hilsplc", *map(str, args)], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)


LOAD_MARGIN = 1.0
"""Seconds of stall a loaded test machine may impose on hilsplc or the emulator's process without failing
the test (the test is about the steady velocity through the real plugins, not about the margins)."""


def rate_args(period: float) -> list[str]:
    """The station at ``period``, with the margins of a loaded machine (the station's own limits are for a
    quiet rig computer): one overrun, a run of overruns, a stale device, a drive heartbeat (``watchdog``) or
    hilsplc's heartbeat at the drives (``consumer_heartbeat``, 1.5 times) and a drive's answer to an SDO
    request at start-up (``sdo_timeout``) may each last :data:`LOAD_MARGIN` before the run faults; overruns
    in the first 0.5 s of start-up are counted but never fault."""
    args = ["--set", f"scan.period={period} s",
            "--set", f"scan.overrun.max_scan_periods={round(LOAD_MARGIN / period)}",
            "--set", f"scan.overrun.max_consecutive={round(LOAD_MARGIN / period)}",
            "--set", f"scan.overrun.grace_scans={round(0.5 / period)}"]
    return args + device_margins()


def device_margins() -> list[str]:
    """The devices' part of :func:`rate_args`: stale limits, drive heartbeats and SDO timeouts of LOAD_MARGIN."""
    args = []
    for device in ("can0", "force", "wheel", "carriage", "x_scale", "z_scale"):
        args += ["--set", f"devices.{device}.stale_limit={LOAD_MARGIN} s"]
    for drive in ("wheel", "carriage"):
        args += ["--set", f"devices.{drive}.watchdog={LOAD_MARGIN} s",
                 "--set", f"devices.{drive}.consumer_heartbeat={1.5 * LOAD_MARGIN} s",
                 "--set", f"devices.{drive}.sdo_timeout={LOAD_MARGIN} s"]
    return args


@pytest.mark.parametrize("period", [0.1, 0.01], ids=["10Hz", "100Hz"])
def test_the_emulated_rig_runs_experiment_1_at_the_simulations_steady_velocity(emulator, tmp_path, period):
    rig_run, sim_run = tmp_path / "rig", tmp_path / "sim"
    r = hilsplc("run", STATION, "--duration", DURATION, "--out", rig_run, *rate_args(period), *emulator.station_args())
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    s = hilsplc("run", SIMULATION, "--duration", DURATION, "--clock", "virtual", "--out", sim_run,
                "--set", f"scan.period={period} s", "-q")
    assert s.returncode == 0, s.stderr

    summary = json.loads((rig_run / "summary.json").read_text())
    assert summary["ended"] == "duration" and summary["fault"] is None and summary["clock"] == "realtime"
    assert {name: c["fault"] for name, c in summary["device_counts"].items()} == dict.fromkeys(
        ("can0", "force", "wheel", "carriage", "x_scale", "z_scale"), 0)
    assert summary["scans"] + summary["skipped_scans"] == pytest.approx(DURATION / period, abs=1)

    table = compare(load_run(rig_run), load_run(sim_run))
    assert table.v_actual == pytest.approx(1.54e-2, rel=0.02)               # the simulation's Exp. 1 (README)
    assert abs(table.v_hils - table.v_actual) / table.v_actual < 0.03, table.table()

    with (rig_run / "scan.csv").open() as f:
        last = list(csv.DictReader(f))[-1]
    assert float(last["F_hat[N]"]) == pytest.approx(4.33, abs=0.15)          # DP = F_D at steady state
    assert float(last["Fz[N]"]) == pytest.approx(60.0, abs=0.05)
    assert float(last["omega[rad/s]"]) == pytest.approx(0.174533, rel=1e-3)
    assert 0.02 < float(last["sinkage[m]"]) < 0.03
    # the x scale and the carriage encoder see the same motion over the second half of the run (about 78 mm;
    # the two readings come over different ports, a few ms apart on a quiet machine: up to LOAD_MARGIN / 5
    # apart, at the steady 15.5 mm/s, on a loaded one)
    with (rig_run / "scan.csv").open() as f:
        rows = list(csv.DictReader(f))
    moved_scale = float(rows[-1]["x[m]"]) - float(rows[len(rows) // 2]["x[m]"])
    moved_drive = float(rows[-1]["x_c[m]"]) - float(rows[len(rows) // 2]["x_c[m]"])
    assert moved_scale == pytest.approx(moved_drive, abs=0.0155 * LOAD_MARGIN / 5) and moved_drive > 0.07


def test_the_emulated_rig_with_the_sensor_in_a_1khz_task_matches_the_simulation(emulator, tmp_path):
    """stations/emulated-rig-1khz-sensor.yaml: the Leptrino read every 1 ms and averaged into the 10 Hz loop."""
    rig_run, sim_run = tmp_path / "rig1k", tmp_path / "sim"
    margins = ["--set", f"tasks.hils.overrun={{max_consecutive: {round(LOAD_MARGIN / 0.1)}, "
                        f"max_scan_periods: {round(LOAD_MARGIN / 0.1)}, grace_scans: 5}}",
               "--set", f"tasks.fast.overrun={{max_consecutive: {round(LOAD_MARGIN / 1e-3)}, "
                        f"max_scan_periods: {round(LOAD_MARGIN / 1e-3)}, grace_scans: 500}}", *device_margins()]
    r = hilsplc("run", ROOT / "stations" / "emulated-rig-1khz-sensor.yaml", "--duration", DURATION, "--out", rig_run,
                *margins, *emulator.station_args())
    assert r.returncode == 0, r.stderr
    s = hilsplc("run", SIMULATION, "--duration", DURATION, "--clock", "virtual", "--out", sim_run, "-q")
    assert s.returncode == 0, s.stderr
    summary = json.loads((rig_run / "summary.json").read_text())
    assert summary["ended"] == "duration" and summary["fault"] is None
    fast, hils = summary["tasks"]["fast"], summary["tasks"]["hils"]
    assert fast["scans"] + fast["skipped_scans"] == pytest.approx(DURATION / 1e-3, abs=1)
    assert hils["scans"] + hils["skipped_scans"] == pytest.approx(DURATION / 0.1, abs=1)
    table = compare(load_run(rig_run), load_run(sim_run))
    assert abs(table.v_hils - table.v_actual) / table.v_actual < 0.03, table.table()
    fast_run = load_run(rig_run, "fast")
    assert fast_run.columns["F_hat"][-1] == pytest.approx(4.33, abs=0.15)  # the mean of the last 100 samples
    assert fast_run.columns["Fz"][-1] == pytest.approx(60.0, abs=0.05)


def test_sigterm_stops_the_emulator_and_removes_its_links(tmp_path):
    emu = Emulator(tmp_path, "--print-every", "0.2")
    try:
        wait_until(lambda: all((emu.links / name).is_symlink() for name in emu.ports["links"]), 5.0, what="links")
        code, out, err = emu.stop()
    finally:
        emu.kill()
    assert code == 0, err
    lines = out.splitlines()
    assert lines[:5] == [f"{name} {emu.ports['links'][name]} -> {emu.ports['ptys'][name]}"
                         for name in ("leptrino", "can", "x_scale", "z_scale")] + ["ready"]
    assert all(line.startswith("t=") for line in lines[5:])
    assert list(emu.links.iterdir()) == [] and not emu.ports_file.exists()

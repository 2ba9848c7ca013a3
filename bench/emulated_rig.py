"""The emulated rig end to end: ``hilsplc run stations/emulated-rig.yaml`` against ``python -m hilsplc_rig_emulator``.

Starts the emulated rig (its own process, links in a temporary directory), then runs the station
through the real plugins on the real-time clock: at 100 Hz for ``--seconds`` (default 60; with the
100 Hz overrun limits of the station's comment) and at 10 Hz for ``--frames-seconds`` (default 20).
Prints, from each run's ``summary.json``: scan execution p50/p99/max [us], overruns, skipped scans,
how the run ended, the fault if any and the warnings; and the CAN frames per scan, counted by the
emulator on its side of the slcan adapter (its ``frames_from_master`` / ``frames_from_drives``
counters, read from its state lines every 0.5 s; the rate over the run's middle, from 3 s after
``hilsplc run`` started to 1 s before it ended, divided by the scan rate), beside hilsplc's own
``can.bus`` ``frames_sent`` per scan (the whole run, the drives' configure SDOs included).

    python bench/emulated_rig.py [--seconds 60] [--frames-seconds 20]
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from _common import ROOT, machine

STATION = ROOT / "stations" / "emulated-rig.yaml"
STATE = re.compile(r"frames_from_master=(\d+) frames_from_drives=(\d+)")


class Emulator:
    """The emulated rig in a subprocess; ``samples`` holds (monotonic time, from master, from drives)."""

    def __init__(self, where: Path):
        self.ports_file = where / "ports.json"
        self.proc = subprocess.Popen([sys.executable, "-m", "hilsplc_rig_emulator", "--links", str(where / "links"),
                                      "--ports-file", str(self.ports_file), "--print-every", "0.5"],
                                     stdout=subprocess.PIPE, text=True)
        self.samples: list[tuple[float, int, int]] = []
        threading.Thread(target=self._read, daemon=True).start()
        deadline = time.monotonic() + 60
        while not self.ports_file.exists():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"the emulator did not start (exit {self.proc.poll()})")
            time.sleep(0.05)
        self.links = json.loads(self.ports_file.read_text())["links"]

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            m = STATE.search(line)
            if m:
                self.samples.append((time.monotonic(), int(m.group(1)), int(m.group(2))))

    def frames_per_second(self, a: float, b: float) -> tuple[float, float]:
        """Frames per second from the master and from the drives between the first sample after ``a``
        and the last before ``b``."""
        inside = [s for s in self.samples if a <= s[0] <= b]
        if len(inside) < 2:
            raise SystemExit(f"too few emulator state lines between {a:.1f} and {b:.1f}: lengthen the run")
        (t0, m0, d0), (t1, m1, d1) = inside[0], inside[-1]
        return (m1 - m0) / (t1 - t0), (d1 - d0) / (t1 - t0)

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(20)


def run(emu: Emulator, out: Path, period: float, seconds: float) -> tuple[dict[str, Any], float, float]:
    """``hilsplc run`` of the station at ``period``; its summary and the monotonic start and end times."""
    keys = {"can": "devices.can0.channel", "leptrino": "devices.force.port", "x_scale": "devices.x_scale.port",
            "z_scale": "devices.z_scale.port"}
    args = [a for name, key in keys.items() for a in ("--set", f"{key}={emu.links[name]}")]
    args += ["--set", f"scan.period={period} s"]
    if period < 0.1:
        args += ["--set", f"scan.overrun.max_scan_periods={round(0.3 / period)}",
                 "--set", f"scan.overrun.grace_scans={round(0.5 / period)}"]
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "hilsplc", "run", str(STATION), "--duration", str(seconds),
                        "--out", str(out), "-q", *args], capture_output=True, text=True, cwd=ROOT)
    t1 = time.monotonic()
    if not (out / "summary.json").exists():
        raise SystemExit(f"hilsplc run failed (exit {r.returncode}): {r.stderr}")
    return json.loads((out / "summary.json").read_text()), t0, t1


def report(name: str, summary: dict[str, Any], emu: Emulator, t0: float, t1: float) -> None:
    ex = summary["timing"]["execution"]
    rate = 1.0 / summary["period"]
    fault = summary["fault"]
    fault_text = f"{fault['component']}: {fault['reason']}" if fault else "none"
    print(f"{name}: {summary['scans']} scans, skipped {summary['skipped_scans']}, overruns "
          f"{summary['timing']['overruns']} (longest run {summary['timing']['longest_consecutive_overruns']}), "
          f"ended: {summary['ended']}, fault: {fault_text}, "
          f"warnings: {summary['device_warnings'] or 'none'}")
    print(f"  scan execution p50/p99/max {ex['p50']:.1f}/{ex['p99']:.1f}/{ex['max']:.1f} us")
    master, drives = emu.frames_per_second(t0 + 3.0, t1 - 1.0)
    sent = summary["devices"]["can0"]["frames_sent"]
    print(f"  CAN frames per scan (the emulator's count, run middle): {master / rate:.2f} from hilsplc + "
          f"{drives / rate:.2f} from the drives = {(master + drives) / rate:.2f}; "
          f"hilsplc's can.bus frames_sent {sent} / {summary['scans']} scans = {sent / summary['scans']:.2f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="length of the 100 Hz run [s] (default 60)")
    ap.add_argument("--frames-seconds", type=float, default=20.0, help="length of the 10 Hz run [s] (default 20)")
    args = ap.parse_args()
    print(f"# emulated rig, stations/emulated-rig.yaml in real time ({machine()})")
    with tempfile.TemporaryDirectory(prefix="hilsplc-bench-rig-") as tmp:
        emu = Emulator(Path(tmp))
        try:
            for name, period, seconds in (("100 Hz", 0.01, args.seconds), ("10 Hz", 0.1, args.frames_seconds)):
                summary, t0, t1 = run(emu, Path(tmp) / f"run-{name.replace(' ', '')}", period, seconds)
                report(f"{name} for {seconds:g} s", summary, emu, t0, t1)
        finally:
            emu.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())

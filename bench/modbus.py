"""Modbus plugin costs: the scan thread's ``read()`` and ``write()`` at 100 Hz, and the samples per second the
link achieves against the line's limit.

Against the emulator in its own process (``python -m hilsplc_modbus.emulator``: RTU on a pty, replies paced to
the line time at 115,200 baud; and TCP on 127.0.0.1), with ``stations/modbus-example.yaml``'s load cell
(unit 1: F_hat, T_hat, the status word: three requests, the map is not contiguous) and drive (unit 2:
omega_cmd, a new value every scan, written with ``write_check: echo``; omega read), for ``--seconds`` each:

* ``read`` (the load cell's and the drive's) and ``write`` (the drive's) [us]: p50, p99 and max over the
  scans, paced as the executive paces (sleep, then spin to the deadline); target <= 30 us p99 each;
* the same with the link thread stopped (what ``read``/``write`` cost alone, with the scan thread asleep 10 ms
  between scans: cold caches), at 1 kHz with the link polling (warm caches), and a no-op method of the same
  shape under the same 100 Hz pacing (the floor of any call here), for comparison;
* the link's complete samples per second (the load cell's) and the line's limit: what the same requests
  (and the 100 Hz write) take on an RTU line at 115,200 baud 8N1 with the 3.5-character
  silences (1.75 ms above 19,200 baud) before every frame, computed from the frame lengths: the reads alone,
  and the reads plus the one write of the newest command each cycle (commands queued meanwhile coalesce:
  the link writes the newest); and the commands written per second.

    python bench/modbus.py [--seconds 10]
"""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from _common import pace, seconds_option
from hilsplc_modbus import ModbusClient, ModbusDevice
from hilsplc_modbus.wire import expected_reply, read_request, write_request

from hilsplc import Context, RealtimeClock

ROOT = Path(__file__).resolve().parents[1]
LOADCELL = {"bus": "mb", "unit_id": 1, "max_age": 0.1,
            "inputs": {"F_hat": {"table": "input", "address": 0, "type": "int16", "scale": 0.01, "unit": "N"},
                       "T_hat": {"table": "holding", "address": 2, "type": "float32", "unit": "N m"}},
            "status": {"table": "input", "address": 10, "fault_mask": 1, "stale_mask": 2}}
DRIVE = {"bus": "mb", "unit_id": 2, "max_age": 0.1, "write_check": "echo",
         "outputs": {"omega_cmd": {"table": "holding", "address": 100, "type": "int32", "scale": 0.001,
                                   "unit": "rad/s", "min": -2, "max": 2, "safe": 0}},
         "inputs": {"omega": {"table": "input", "address": 200, "type": "int32", "scale": 0.001, "unit": "rad/s"}}}
BAUD = 115200


def build(cls, name, params, lookup):  # type: ignore[no-untyped-def]  # a bench script, as the others
    ctx = Context(name=name, period=0.01, clock=RealtimeClock(), seed=0, station_dir=Path("."), lookup=lookup)
    return cls(name, cls.schema().validate(params, prefix=f"devices.{name}"), ctx)


def line_limit(loadcell: ModbusDevice, drive: ModbusDevice) -> tuple[float, float]:
    """(samples/s the line allows for the reads alone, and when every cycle also writes the newest command)."""
    char, gap = 10 / BAUD, 0.00175

    def t(pdu: bytes) -> float:
        return (len(pdu) + expected_reply(pdu)[0] + 6) * char + 2 * gap

    cycle = sum(t(pdu) for dev in (loadcell, drive) for pdu, *_ in dev._reads)
    w = drive.plan.writes[0]
    per_write = t(write_request(w.table, w.start, [0] * w.count))
    if drive.params["write_check"] == "readback":
        per_write += t(read_request(3, w.start, w.count))
    return 1.0 / cycle, 1.0 / (cycle + per_write)


def scans(link: dict, seconds: float, *, idle: bool = False, rate: float = 100.0) -> dict:
    mb = build(ModbusClient, "mb", {"timeout": 0.05, **link}, lambda n: None)
    loadcell = build(ModbusDevice, "loadcell", LOADCELL, lambda n: mb)
    drive = build(ModbusDevice, "drive", DRIVE, lambda n: mb)
    im1, im2 = [0.0, 0.0], [0.0, 0.0]
    loadcell.bind(im1, {"F_hat": 0, "T_hat": 1})
    drive.bind(im2, {"omega_cmd": 0, "omega": 1})
    for d in (loadcell, drive):
        d.link()
    for d in (mb, loadcell, drive):
        d.configure()
    for d in (mb, loadcell, drive):
        d.activate()
    if idle:                                          # the link thread stopped: read()/write() alone
        mb._stop.set()
        time.sleep(0.2)
        loadcell._max_age = drive._max_age = 1e9
    perf = time.perf_counter
    period = 1.0 / rate
    reads, writes, stale = [], [], 0
    try:
        s0, w0, t0 = loadcell.samples, drive.writes, time.monotonic()
        deadline = perf()
        n = int(seconds * rate)
        for k in range(n):
            deadline += period
            pace(deadline)
            a = perf()
            st = loadcell.read(0.0)
            b = perf()
            drive.read(0.0)
            c = perf()
            im2[0] = 0.5 + 1e-3 * (k % 100)          # a new command every scan
            drive.write(0.0)
            d = perf()
            reads += [b - a, c - b]
            writes.append(d - c)
            stale += st != 0
        elapsed = time.monotonic() - t0
        rate = (loadcell.samples - s0) / elapsed
        limit = line_limit(loadcell, drive)
        return {"reads": reads, "writes": writes, "rate": rate, "limit": limit, "stale": stale, "scans": n,
                "written": (drive.writes - w0) / elapsed,
                "mismatches": drive.mismatches, "timeouts": loadcell.timeouts + drive.timeouts}
    finally:
        for d in (drive, loadcell, mb):
            if not idle:
                d.safe()
        for d in (drive, loadcell, mb):
            d.deactivate()
        for d in (drive, loadcell, mb):
            d.close()


class _Floor:
    """A method of the shape of ``read`` that does almost nothing: what a call costs at this pace."""

    def __init__(self) -> None:
        self.image, self.values, self.slots = [0.0, 0.0], (1.0, 2.0), (0, 1)

    def read(self, t: float) -> int:
        image = self.image
        for slot, v in zip(self.slots, self.values):
            image[slot] = v
        return 0


def floor(seconds: float, rate: float = 100.0) -> list[float]:
    """The cost of :meth:`_Floor.read` per scan, paced as the scans (no link, no emulator)."""
    dev, perf, xs = _Floor(), time.perf_counter, []
    deadline = perf()
    for _ in range(int(seconds * rate)):
        deadline += 1.0 / rate
        pace(deadline)
        a = perf()
        dev.read(0.0)
        xs.append(perf() - a)
    return xs


def q(xs: list[float], p: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(p * len(xs)))] * 1e6


def main() -> None:
    seconds = seconds_option(__doc__, default=10.0)
    results = {}
    runs = (("RTU 115200 (pty)", [], {}), ("TCP 127.0.0.1", ["--tcp"], {}),
            ("RTU, link stopped", [], {"idle": True}), ("RTU at 1 kHz", [], {"rate": 1000.0}))
    for name, extra, how in runs:
        proc = subprocess.Popen([sys.executable, "-m", "hilsplc_modbus.emulator", "--baudrate", str(BAUD), *extra],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT)
        try:
            assert proc.stdout is not None
            port = proc.stdout.readline().strip()
            proc.stdout.readline()
            link = ({"transport": "tcp", "tcp_port": int(port.split(":")[1])} if extra else
                    {"transport": "rtu", "port": port, "baudrate": BAUD})
            results[name] = scans(link, seconds, **how)
        finally:
            proc.terminate()
            proc.wait(10)
    print(f"{'':18} {'read p50/p99/max [us]':>24} {'write p50/p99/max [us]':>24} {'samples/s':>10} "
          f"{'line limit (reads; +write)':>27} {'writes/s':>9}  stale/scans")
    for name, r in results.items():
        rd = f"{q(r['reads'], .5):.1f}/{q(r['reads'], .99):.1f}/{max(r['reads']) * 1e6:.0f}"
        wr = f"{q(r['writes'], .5):.1f}/{q(r['writes'], .99):.1f}/{max(r['writes']) * 1e6:.0f}"
        lim = f"{r['limit'][0]:.0f}; {r['limit'][1]:.0f}" if name.startswith("RTU") else "n/a (no line)"
        if "stopped" in name:
            lim, r["rate"], r["written"] = "-", 0.0, 0.0
        print(f"{name:18} {rd:>24} {wr:>24} {r['rate']:>10.0f} {lim:>27} {r['written']:>9.0f}  "
              f"{r['stale']}/{r['scans']}"
              f"  (timeouts {r['timeouts']}, write mismatches {r['mismatches']})")
    fl = floor(seconds)
    print(f"{'floor (a no-op)':18} {f'{q(fl, .5):.1f}/{q(fl, .99):.1f}/{max(fl) * 1e6:.0f}':>24}   (a 3-line method, "
          "the same 100 Hz pacing, no link, no emulator)")
    main_runs = [results[n] for n in ("RTU 115200 (pty)", "TCP 127.0.0.1")]
    print(f"100 Hz with the link polling (RTU and TCP together): read p99 "
          f"{q(sum((r['reads'] for r in main_runs), []), .99):.1f} us, write p99 "
          f"{q(sum((r['writes'] for r in main_runs), []), .99):.1f} us (target <= 30 us each)")


if __name__ == "__main__":
    main()

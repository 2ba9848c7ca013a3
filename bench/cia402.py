"""CiA 402 plugin costs: ``cia402.drive.read`` and ``write`` per scan against the emulator on the virtual bus.

A ``can.bus`` on python-can's ``virtual`` interface, one ``cia402.drive`` (node 2) enabled against
:class:`hilsplc_cia402.emulator.DriveEmulator` in the same process, scanned every 1 ms for
``--seconds`` like the executive (read, write, the bus's end of scan = the SYNC, then sleep to
0.3 ms before the deadline and spin the rest). Prints p50, p99 and max [us] of ``read`` and of
``write`` (target <= 50 us each), and how many scans were OK / STALE. ``write`` includes the RPDO
send through python-can; the max includes waits for the GIL held by the notifier and emulator
threads.

    python bench/cia402.py [--seconds 5]
"""
from __future__ import annotations

import time

import numpy as np
from _common import print_scan_costs, seconds_option

from hilsplc.testing import standalone
from hilsplc_can import CanBus
from hilsplc_cia402 import Cia402Drive
from hilsplc_cia402.emulator import DriveEmulator


def scan_costs(seconds: float) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Per-scan read and write times [s], and the OK and STALE counts, at 1 kHz."""
    channel = "bench-cia402"
    with DriveEmulator(channel, 2):
        bus, _, _ = standalone(CanBus, name="can0", period=0.001, interface="virtual", channel=channel)
        drive, image, slots = standalone(Cia402Drive, name="wheel", period=0.001, lookup=lambda n: bus,
                                         node_id=2, gear_ratio=100.0, watchdog=0.5)
        drive.link()
        bus.configure()
        try:
            drive.configure()
            drive.activate()
            image[slots["cmd"]] = 0.17
            n = int(seconds * 1000)
            reads, writes = np.empty(n), np.empty(n)
            statuses = np.empty(n, dtype=int)
            perf = time.perf_counter
            deadline = perf()
            for k in range(n):
                deadline += 0.001
                t = k * 0.001
                t0 = perf()
                s = drive.read(t)
                t1 = perf()
                drive.write(t)
                t2 = perf()
                bus.end_of_scan(t)
                reads[k], writes[k], statuses[k] = t1 - t0, t2 - t1, s
                _wait_until_deadline(deadline)
        finally:
            drive.safe()
            drive.deactivate()
            drive.close()
            bus.close()
    return reads, writes, int((statuses == 0).sum()), int((statuses == 1).sum())


def _wait_until_deadline(deadline: float) -> None:
    """Sleep to 0.3 ms before ``deadline``, spin the rest (as the executive does)."""
    rest = deadline - time.perf_counter() - 0.0003
    if rest > 0:
        time.sleep(rest)
    while time.perf_counter() < deadline:
        pass


def main() -> None:
    seconds = seconds_option(__doc__)
    reads, writes, ok, stale = scan_costs(seconds)
    print_scan_costs(seconds, {"read": reads, "write": writes})
    print(f"{ok} OK, {stale} STALE of {len(reads)} scans")


if __name__ == "__main__":
    main()

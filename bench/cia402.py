"""CiA 402 plugin costs: ``cia402.drive`` ``read``, ``write`` and the bus's ``end_of_scan`` per scan (virtual bus).

A ``can.bus`` on python-can's ``virtual`` interface, one ``cia402.drive`` (node 2) enabled against
:class:`hilsplc_cia402.emulator.DriveEmulator` in the same process, scanned every 1 ms for
``--seconds`` like the executive (read; write, which packs the RPDO and queues it; the bus's end
of scan, which sends the queued RPDO, then the SYNC and, every ``heartbeat`` interval, hilsplc's
heartbeat; then sleep to 0.3 ms before the deadline and spin the rest). Prints p50, p99 and max
[us] of ``read``, ``write`` (target <= 50 us each) and ``end_of_scan`` per scan and per frame it
sent, side by side, then the same end of scan with python-can's ``send`` a no-op (can.bus's and
the SYNC action's own part; the rest is the virtual interface's deep copy and queue put per
frame), and how many scans were OK / STALE. The max includes waits for the GIL held by the
notifier and emulator threads.

    python bench/cia402.py [--seconds 5]
"""
from __future__ import annotations

from _common import print_scan_costs, seconds_option, time_scans

from hilsplc.testing import standalone
from hilsplc_can import CanBus
from hilsplc_cia402 import Cia402Drive
from hilsplc_cia402.emulator import DriveEmulator


def scan_costs(seconds: float) -> tuple[dict, dict]:
    """The per-scan costs at 1 kHz (:func:`_common.time_scans`), with python-can's send and without."""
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
            scans = time_scans(seconds, drive.read, drive.write, bus)
            own = time_scans(min(seconds, 1.0), drive.read, drive.write, bus, noop_send=True)
        finally:
            drive.safe()
            drive.deactivate()
            drive.close()
            bus.close()
    return scans, own


def main() -> None:
    seconds = seconds_option(__doc__)
    scans, own = scan_costs(seconds)
    print_scan_costs(seconds, scans, own)
    status = scans["status"]
    print(f"{(status == 0).sum()} OK, {(status == 1).sum()} STALE of {len(status)} scans")


if __name__ == "__main__":
    main()

"""``python -m hilsplc_cia402.reset STATION DEVICE [--set KEY=VALUE ...]``: reset a drive in FAULT, no run.

Contract: loads the station (with the same ``--set`` overrides as ``hilsplc run``), opens only
DEVICE's ``can.bus`` and the drive itself with ``safe_open()`` (no PDO mapping, no identity
check), sends the fault reset (controlword 0x00, then a rising edge of bit 7) and waits at most
the drive's ``timeout`` for the statusword to leave FAULT; then closes both. Exit 0 when the fault
is cleared (or there was none), 1 with one line naming the station, device and reason otherwise
(a station error, an unknown device, a device that is not a ``cia402.drive``, no answer, a
fault that stays). No motion: the drive is left disabled (controlword 0x00).
"""
from __future__ import annotations

import argparse
import sys

from hilsplc import HilsError, Session

from . import cia402 as c
from .drive import Cia402Drive


def reset(station_path: str, device: str, overrides: list[str]) -> str:
    """Reset ``device`` of the station; return what was done. Raises HilsError for every failure."""
    assembly = Session(station_path, overrides=overrides, clock="realtime").assembly
    drives = {d.name: d for d in assembly.devices}
    drive = drives.get(device)
    if not isinstance(drive, Cia402Drive):
        what = "no device of that name" if drive is None else f"a {type(drive).TYPE}, not a cia402.drive"
        raise HilsError(f"{device!r}: {what} (cia402 drives: "
                        f"{', '.join(n for n, d in drives.items() if isinstance(d, Cia402Drive)) or 'none'})")
    drive.link()
    bus = drive.can
    assert bus is not None
    bus.configure()
    try:
        drive.safe_open()
        try:
            sw = drive._sdo_read(c.OBJ_STATUSWORD, None, "the statusword")
            if not c.is_fault(sw):
                return f"{device}: node {drive.node_id} is not in FAULT ({c.state_name(sw)}): nothing to reset"
            drive.fault_reset()
            return f"{device}: node {drive.node_id}: fault reset, now SWITCH ON DISABLED"
        except Exception as exc:  # an SdoFailure, a DeviceError
            raise HilsError(f"{device}: {exc}") from None
    finally:
        drive.close()
        bus.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hilsplc_cia402.reset",
                                 description="Reset a CiA 402 drive in FAULT without starting a run.")
    ap.add_argument("station")
    ap.add_argument("device")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a station value")
    args = ap.parse_args(argv)
    try:
        print(reset(args.station, args.device, args.set))
    except HilsError as exc:
        print(f"hilsplc_cia402.reset: {args.station}: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

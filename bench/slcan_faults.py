"""How long can.bus on slcan takes to report the fake adapter's faults, and what its status polling costs a send.

Detection: for each fault mode of :class:`hilsplc_can.slcan_emulator.SlcanAdapter` (``bus_off``,
``flags 0x80``: bus errors, ``drop_tx``, ``unplug``), ``--repeat`` times: a fresh adapter and a
``can.bus`` on slcan with its default ``status_poll`` (0.2 s) and ``max_bus_error_polls`` (3), one
scan every ``--period`` (``end_of_scan``, and a send as a device's write would), the fault injected,
then the wall time and the number of scans until ``end_of_scan`` returns FAULT. Printed: median
and max of each, beside the documented bound ``max_bus_error_polls x (status_poll + 0.1 s)``.

Send cost: median of 2,000 ``send()`` calls, one per millisecond, on python-can's own ``slcanBus`` and on
:class:`hilsplc_can.slcan.StatusSlcanBus` (its write lock), a Notifier reading the adapter's
acknowledgements of each, and their ratio.

    python bench/slcan_faults.py [--repeat 5] [--period 0.01]
"""
from __future__ import annotations

import argparse
import statistics
import time

import can
from _common import machine
from can.interfaces.slcan import slcanBus

from hilsplc import Status
from hilsplc.testing import standalone
from hilsplc_can import CanBus
from hilsplc_can.slcan import AdapterStatus, StatusSlcanBus
from hilsplc_can.slcan_emulator import SlcanAdapter

MODES = ("bus_off", "flags 0x80", "drop_tx", "unplug")


def detect(mode: str, period: float, n: int) -> tuple[float, int]:
    """Seconds and scans from the injection of ``mode`` to the bus's FAULT."""
    with SlcanAdapter(f"bench-slcan-{n}") as adapter:
        bus, _, _ = standalone(CanBus, name="can0", interface="slcan", channel=adapter.port,
                               options={"sleep_after_open": 0})
        bus.configure()
        try:
            frame = can.Message(arbitration_id=0x201, data=bytes(8), is_extended_id=False)
            deadline = time.monotonic()
            for _ in range(20):                       # settle: a few scans and status replies
                deadline += period
                bus.send(frame)
                bus.end_of_scan(0.0)
                time.sleep(max(0.0, deadline - time.monotonic()))
            {"bus_off": adapter.bus_off, "flags 0x80": lambda: adapter.set_status_flags(0x80),
             "drop_tx": adapter.drop_tx, "unplug": adapter.unplug}[mode]()
            t0 = time.monotonic()
            scans = 0
            while True:
                scans += 1
                deadline += period
                bus.send(frame)
                if bus.end_of_scan(0.0) == Status.FAULT:
                    return time.monotonic() - t0, scans
                if scans > 10_000:
                    raise SystemExit(f"{mode}: no FAULT after {scans} scans")
                time.sleep(max(0.0, deadline - time.monotonic()))
        finally:
            bus.close()


def send_cost(cls: type[slcanBus], port: str, failed: list[int], count: int = 2000) -> float:
    """Median seconds of a send; ``failed[0]`` counts the sends that timed out."""
    kwargs = {"status": AdapterStatus(port, lambda k, d: None), "status_poll": None} if cls is StatusSlcanBus else {}
    bus = cls(port, sleep_after_open=0, **kwargs)
    notifier = can.Notifier(bus, [], timeout=0.1)         # reads the adapter's acknowledgements, as can.bus does
    try:
        frame = can.Message(arbitration_id=0x201, data=bytes(8), is_extended_id=False)
        times = []
        for _ in range(count):
            t0 = time.perf_counter()
            try:
                bus.send(frame, timeout=0.005)
            except can.CanOperationError:                  # preempted past the 5 ms write timeout on a loaded VM
                failed[0] += 1
            times.append(time.perf_counter() - t0)
            time.sleep(0.001)                              # 1 kHz: the adapter keeps up, as on a rig
        return statistics.median(times)
    finally:
        notifier.stop()
        bus.shutdown()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--period", type=float, default=0.01, help="scan period [s]")
    args = ap.parse_args()
    print(machine())
    bound = 3 * (0.2 + 0.1)
    print(f"scan period {args.period * 1e3:g} ms; status_poll 0.2 s, max_bus_error_polls 3, max_send_errors 5; "
          f"documented bound for bus errors {bound:.2f} s")
    print(f"{'fault':12s} {'median s':>9s} {'max s':>7s} {'median scans':>13s} {'max scans':>10s}")
    n = 0
    for mode in MODES:
        results = []
        for _ in range(args.repeat):
            n += 1
            results.append(detect(mode, args.period, n))
        secs, scans = [r[0] for r in results], [r[1] for r in results]
        print(f"{mode:12s} {statistics.median(secs):9.3f} {max(secs):7.3f} {statistics.median(scans):13.0f} "
              f"{max(scans):10d}")
    with SlcanAdapter("bench-slcan-send") as adapter:
        failed = [0]
        plain = send_cost(slcanBus, adapter.port, failed)
        ours = send_cost(StatusSlcanBus, adapter.port, failed)
    print(f"send() median: slcanBus {plain * 1e6:.1f} us, StatusSlcanBus {ours * 1e6:.1f} us "
          f"(ratio {ours / plain:.2f}; {failed[0]} of 4000 sends timed out)")


if __name__ == "__main__":
    main()

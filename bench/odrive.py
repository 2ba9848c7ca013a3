"""ODrive plugin costs: the CAN simple decoder's throughput and the per-scan ``read`` and ``write``.

* ``decode``: frames/s through :func:`hilsplc_odrive.protocol.decode` for a mix of heartbeat and
  encoder-estimate payloads, best of 5;
* ``read`` / ``write``: the cost of ``odrive.axis`` ``read(t)`` and ``write(t)`` per scan, called
  every 1 ms for ``--seconds`` against the emulator on python-can's in-process ``virtual``
  interface (encoder estimates every 10 ms, heartbeat every 100 ms; target <= 50 us each);
  p50, p99 and max [us], and how many scans were OK. ``write`` includes the python-can send
  (a virtual bus: a deep copy of the frame and a queue put per receiver), and, separately, without
  it (the device's and can.bus's own part). The emulator's and the notifier's threads share the
  GIL with the loop, so the max includes waits for them.

    python bench/odrive.py [--seconds 5]
"""
from __future__ import annotations

import time
from pathlib import Path

import can
import numpy as np
from _common import print_scan_costs, seconds_option

from hilsplc_can import CanBus
from hilsplc_odrive import ODriveAxis
from hilsplc_odrive import protocol as p
from hilsplc_odrive.emulator import ODriveEmulator


def decode_rate(frames: int = 200_000) -> float:
    """Best of 5 throughputs [frames/s]."""
    payloads = [(p.HEARTBEAT, p.heartbeat(0, 8)), (p.ENCODER_ESTIMATES, p.encoder_estimates(1.0, 2.0))] * (frames // 2)
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for cmd, data in payloads:
            p.decode(cmd, data)
        best = min(best, time.perf_counter() - t0)
    return frames / best


def pace(deadline: float, spin: float = 0.0003) -> None:
    """Sleep to ``spin`` [s] before ``deadline`` (perf_counter time), then spin, as the executive does:
    a loop that only spins holds the GIL and starves the notifier and emulator threads."""
    rest = deadline - time.perf_counter() - spin
    if rest > 0:
        time.sleep(rest)
    while time.perf_counter() < deadline:
        pass


def scan_cost(seconds: float) -> tuple[np.ndarray, np.ndarray, int, float]:
    """Per-scan read and write times [s] at 1 kHz against the emulator, and the OK count of read."""
    from hilsplc import Context, RealtimeClock
    channel = f"bench-odrive-{time.monotonic_ns()}"
    raw = can.Bus(interface="virtual", channel=channel)
    emu = ODriveEmulator(raw, node_id=1).start()

    def ctx(name: str) -> Context:
        return Context(name=name, period=0.001, clock=RealtimeClock(), seed=0, station_dir=Path("."),
                       lookup=lambda n: bus)

    bus = CanBus("can0", CanBus.schema().validate({"interface": "virtual", "channel": channel}, prefix="devices.can0"),
                 ctx("can0"))
    axis = ODriveAxis("wheel", ODriveAxis.schema().validate({"node_id": 1}, prefix="devices.wheel"), ctx("wheel"))
    image = [0.0] * 5
    axis.bind(image, {"cmd": 0, "vel": 1, "pos": 2, "axis_state": 3, "axis_error": 4})
    bus.configure()
    try:
        axis.link()
        axis.configure()
        axis.activate()
        n = int(seconds * 1000)
        rt, wt = np.empty(n), np.empty(n)
        ok = 0
        read, write = axis.read, axis.write
        perf = time.perf_counter
        deadline = perf()
        for k in range(n):
            deadline += 0.001
            image[0] = 1.0
            t0 = perf()
            s = read(k * 0.001)
            t1 = perf()
            write(k * 0.001)
            t2 = perf()
            rt[k], wt[k] = t1 - t0, t2 - t1
            ok += s == 0
            pace(deadline)
        own = own_write_cost(axis, bus)
        axis.safe()
    finally:
        axis.close()
        bus.close()
        emu.stop()
        raw.shutdown()
    return rt, wt, ok, own


def own_write_cost(axis: ODriveAxis, bus: CanBus, n: int = 20_000) -> float:
    """Median ``write`` cost [s] with the python-can bus's ``send`` replaced by a no-op: the device's
    and can.bus's own part, without the virtual interface's copy of the frame for each receiver."""
    assert bus.bus is not None
    real = bus.bus.send
    bus.bus.send = lambda msg, timeout=None: None  # type: ignore[method-assign]
    try:
        times = np.empty(n)
        perf = time.perf_counter
        for k in range(n):
            t0 = perf()
            axis.write(0.0)
            times[k] = perf() - t0
    finally:
        bus.bus.send = real  # type: ignore[method-assign]
    return float(np.median(times))


def main() -> None:
    seconds = seconds_option(__doc__)
    print(f"decode: {decode_rate():,.0f} frames/s (heartbeat and encoder estimates)")
    rt, wt, ok, own = scan_cost(seconds)
    print_scan_costs(seconds, {"read": rt, "write": wt})
    print(f"read OK in {ok} of {len(rt)} scans; write without the virtual interface's send: p50 {own * 1e6:.1f} us")


if __name__ == "__main__":
    main()

"""ODrive plugin costs: the CAN simple decoder's throughput and the per-scan ``read`` and ``write``.

* ``decode``: frames/s through :func:`hilsplc_odrive.protocol.decode` for a mix of heartbeat and
  encoder-estimate payloads, best of 5;
* ``read`` / ``write`` / ``end_of_scan``: the cost of ``odrive.axis`` ``read(t)`` and ``write(t)``
  (which packs set input vel and queues it) and of the bus's ``end_of_scan(t)`` (which sends it)
  per scan, called every 1 ms for ``--seconds`` as the executive does, against the emulator on
  python-can's in-process ``virtual`` interface (encoder estimates every 10 ms, heartbeat every
  100 ms; target <= 50 us for read and write); p50, p99 and max [us] side by side, the end of
  scan per frame too, then the end of scan with python-can's send a no-op (can.bus's own part; the
  rest is the virtual interface's deep copy of the frame and queue put per receiver), and how many
  scans were OK. The emulator's and the notifier's threads share the GIL with the loop, so the max
  includes waits for them.

    python bench/odrive.py [--seconds 5]
"""
from __future__ import annotations

import time
from pathlib import Path

import can
from _common import print_scan_costs, seconds_option, time_scans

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


def scan_cost(seconds: float) -> tuple[dict, dict]:
    """The per-scan costs at 1 kHz against the emulator (:func:`_common.time_scans`), with python-can's
    send and without."""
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
        image[0] = 1.0
        scans = time_scans(seconds, axis.read, axis.write, bus)
        own = time_scans(min(seconds, 1.0), axis.read, axis.write, bus, noop_send=True)
        axis.safe()
    finally:
        axis.close()
        bus.close()
        emu.stop()
        raw.shutdown()
    return scans, own


def main() -> None:
    seconds = seconds_option(__doc__)
    print(f"decode: {decode_rate():,.0f} frames/s (heartbeat and encoder estimates)")
    scans, own = scan_cost(seconds)
    print_scan_costs(seconds, scans, own)
    print(f"read OK in {(scans['status'] == 0).sum()} of {len(scans['status'])} scans")


if __name__ == "__main__":
    main()

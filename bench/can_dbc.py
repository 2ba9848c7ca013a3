"""DBC plugin costs: the decoder's throughput and the per-scan ``read`` and ``write`` of ``dbc.device``.

* ``decoder``: frames/s through :class:`hilsplc_can_dbc.decoder.RxDecoder` (cantools decoding, the
  multiplexed ForceSensor of the example DBC), best of 5;
* ``read`` / ``write`` / ``end_of_scan``: the cost of ``dbc.device.read(t)`` and ``write(t)`` (which
  encodes WheelCommand in place and queues it) and of the bus's ``end_of_scan(t)`` (which sends it)
  per scan, called every 1 ms for ``--seconds`` as the executive does, on python-can's in-process
  ``virtual`` bus against the DBC emulator (the ForceSensor's two channels every 10 ms in;
  WheelCommand out every scan, with a command that changes every scan, so every write encodes)
  (target <= 50 us for read and write); p50, p99 and max [us] side by side, the end of scan per
  frame too, then the end of scan with python-can's send a no-op (can.bus's own part), and how many
  reads were OK or STALE. The max includes waits for the GIL held by the bus's Notifier thread and
  the emulator's thread.

    python bench/can_dbc.py [--seconds 5]
"""
from __future__ import annotations

import statistics
import time
from pathlib import Path

from _common import print_scan_costs, seconds_option, time_scans

from hilsplc_can_dbc.decoder import RxDecoder
from hilsplc_can_dbc.emulator import EXAMPLE_DBC, DbcEmulator

INPUTS = {"F_hat": "ForceSensor.Fx", "Fz": "ForceSensor.Fz"}
OUTPUTS = {"omega_cmd": "WheelCommand.omega_cmd"}


def _device(period: float, bus):  # type: ignore[no-untyped-def]  # a bench script, as the others
    from hilsplc import Context, RealtimeClock
    from hilsplc_can_dbc import DbcDevice
    ctx = Context(name="force", period=period, clock=RealtimeClock(), seed=0, station_dir=Path("."),
                  lookup=lambda n: bus)
    p = DbcDevice.schema().validate({"dbc": str(EXAMPLE_DBC), "inputs": INPUTS, "outputs": OUTPUTS,
                                     "units": {"omega_cmd": "rad/s"}}, prefix="devices.force")
    return DbcDevice("force", p, ctx)


def decoder_rate(frames: int = 100_000) -> float:
    dev = _device(0.001, None)
    m = dev.plan.rx[0].message
    data = [m.encode({"Channel": 0, "Fx": 4.33, "Fy": 0.0, "Status": 0}),
            m.encode({"Channel": 1, "Fz": 60.0, "Temperature": 25.0, "Status": 0})]
    best = float("inf")
    for _ in range(5):
        dec = RxDecoder(dev.plan.rx, tuple(dev.plan.inputs))
        t0 = time.perf_counter()
        for k in range(frames):
            dec.feed(0x181, False, data[k & 1])
        best = min(best, time.perf_counter() - t0)
        assert dec.frames == frames and dec.corrupt == 0
    return frames / best


def scan_cost(seconds: float, noop_send: bool = False) -> dict:
    """The per-scan costs at 1 kHz (:func:`_common.time_scans`), a new command every scan (so every write
    encodes); ``noop_send``: the python-can bus's own send replaced by a no-op."""
    from hilsplc.testing import standalone
    from hilsplc_can import CanBus
    channel = "bench-can-dbc"
    with DbcEmulator(EXAMPLE_DBC, channel=channel, values={"ForceSensor.Fx": 4.33, "ForceSensor.Fz": 60.0}):
        bus, _, _ = standalone(CanBus, name="can0", interface="virtual", channel=channel)
        bus.configure()
        dev = _device(0.001, bus)
        image = [0.0, 0.0, 0.0]
        dev.bind(image, {"omega_cmd": 0, "F_hat": 1, "Fz": 2})
        dev.link()
        try:
            dev.configure()
            dev.activate()

            def command(k: int) -> None:
                image[0] = 0.1 + 1e-4 * (k % 100)  # a new command every scan: every write encodes
            return time_scans(seconds, dev.read, dev.write, bus, before=command, noop_send=noop_send)
        finally:
            dev.safe()
            dev.close()
            bus.close()


def warm_write_cost(calls: int = 20_000) -> float:
    """Best of 5 medians [s] of ``write`` called back to back (warm caches, no pacing), a new command
    every call, python-can's send a no-op: the encode and queue alone, for comparison with the paced
    scans' write (whose p50 is mostly cache misses after the sleep)."""
    from hilsplc.testing import standalone
    from hilsplc_can import CanBus
    bus, _, _ = standalone(CanBus, name="can0", interface="virtual", channel="bench-can-dbc-warm")
    bus.configure()
    bus.bus.send = lambda msg, timeout=None: None  # type: ignore[method-assign, union-attr]
    dev = _device(0.001, bus)
    image = [0.0, 0.0, 0.0]
    dev.bind(image, {"omega_cmd": 0, "F_hat": 1, "Fz": 2})
    dev.link()
    dev.safe_open()     # listens only: no emulator here, nothing to wait for
    dev.activate()
    perf = time.perf_counter
    best = float("inf")
    try:
        for _ in range(5):
            times = []
            for k in range(calls):
                image[0] = 0.1 + 1e-4 * (k % 100)
                t0 = perf()
                dev.write(0.0)
                times.append(perf() - t0)
                bus.end_of_scan(0.0)
            best = min(best, statistics.median(times))
    finally:
        dev.close()
        bus.close()
    return best


def main() -> None:
    seconds = seconds_option(__doc__)
    print(f"decoder: {decoder_rate():,.0f} frames/s (the sensor sends 200 frames/s)")
    scans = scan_cost(seconds)
    print_scan_costs(seconds, scans, scan_cost(min(seconds, 1.0), noop_send=True))
    status = scans["status"]
    print(f"reads: {(status == 0).sum()} OK, {(status == 1).sum()} STALE of {len(status)} scans")
    print(f"write back to back (warm, no pacing, python-can's send a no-op): median {warm_write_cost() * 1e6:.2f} us")


if __name__ == "__main__":
    main()

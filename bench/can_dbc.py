"""DBC plugin costs: the decoder's throughput and the per-scan ``read`` and ``write`` of ``dbc.device``.

* ``decoder``: frames/s through :class:`hilsplc_can_dbc.decoder.RxDecoder` (cantools decoding, the
  multiplexed ForceSensor of the example DBC), best of 5;
* ``read`` / ``write``: the cost of ``dbc.device.read(t)`` and ``write(t)`` per scan, called every
  1 ms for ``--seconds`` on python-can's in-process ``virtual`` bus against the DBC emulator (the
  ForceSensor's two channels every 10 ms in; WheelCommand out every scan, with a command that
  changes every scan, so every write encodes) (target <= 50 us each); p50, p99 and max [us], and how
  many reads were OK or STALE. The max includes waits for the GIL held by the bus's Notifier thread
  and the emulator's thread.

    python bench/can_dbc.py [--seconds 5]
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from _common import print_scan_costs, seconds_option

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


def _sleep_until(deadline: float) -> float:
    """Sleep to 0.3 ms before ``deadline`` (perf_counter), then spin, as the executive does: a loop that
    only spins holds the GIL and starves the Notifier and emulator threads. Returns ``deadline``."""
    rest = deadline - time.perf_counter() - 0.0003
    if rest > 0:
        time.sleep(rest)
    while time.perf_counter() < deadline:
        pass
    return deadline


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


def scan_cost(seconds: float, send: bool = True) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Per-scan read and write times [s], and the OK and STALE read counts, at 1 kHz (``send=False``:
    the python-can bus's own send replaced by a no-op, to see the device's part of a write)."""
    from hilsplc import Status
    from hilsplc.testing import standalone
    from hilsplc_can import CanBus
    channel = "bench-can-dbc"
    with DbcEmulator(EXAMPLE_DBC, channel=channel, values={"ForceSensor.Fx": 4.33, "ForceSensor.Fz": 60.0}):
        bus, _, _ = standalone(CanBus, name="can0", interface="virtual", channel=channel)
        bus.configure()
        if not send:
            bus.bus.send = lambda msg, timeout=None: None  # type: ignore[method-assign, union-attr]
        dev = _device(0.001, bus)
        image = [0.0, 0.0, 0.0]
        dev.bind(image, {"omega_cmd": 0, "F_hat": 1, "Fz": 2})
        dev.link()
        try:
            dev.configure()
            dev.activate()
            n = int(seconds * 1000)
            reads = np.empty(n)
            writes = np.empty(n)
            ok = stale = 0
            read, write = dev.read, dev.write
            perf = time.perf_counter
            deadline = perf()
            for k in range(n):
                t = k * 0.001
                t0 = perf()
                s = read(t)
                t1 = perf()
                image[0] = 0.1 + 1e-4 * (k % 100)  # a new command every scan: every write encodes
                t2 = perf()
                write(t)
                reads[k], writes[k] = t1 - t0, perf() - t2
                ok += s == Status.OK
                stale += s == Status.STALE
                deadline = _sleep_until(deadline + 0.001)
        finally:
            dev.safe()
            dev.close()
            bus.close()
    return reads, writes, ok, stale


def main() -> None:
    seconds = seconds_option(__doc__)
    print(f"decoder: {decoder_rate():,.0f} frames/s (the sensor sends 200 frames/s)")
    reads, writes, ok, stale = scan_cost(seconds)
    print_scan_costs(seconds, {"read": reads, "write": writes})
    print(f"reads: {ok} OK, {stale} STALE of {len(reads)} scans")
    _, writes, _, _ = scan_cost(seconds, send=False)
    us = writes * 1e6
    print(f"write without python-can's virtual send: p50/p99/max {np.percentile(us, 50):.1f}/"
          f"{np.percentile(us, 99):.1f}/{us.max():.1f} us")


if __name__ == "__main__":
    main()

"""Leptrino plugin costs: the frame parser's throughput and the per-scan ``read`` at 1 kHz.

* ``parser``: frames/s through :class:`hilsplc_leptrino.protocol.Decoder`, best of 5, for a
  stream of 20-byte measurement frames fed in 4 KiB chunks, and the same stream with a stuffed
  DLE in every frame (target >= 200,000 frames/s; the sensor's maximum is 1.2 kHz);
* ``read``: the cost of ``leptrino.ft_sensor.read(t)`` per scan, called every 1 ms for
  ``--seconds`` against the emulator on a pty streaming at 1.2 kHz (target <= 30 us); p50, p99
  and max [us], and how many scans were OK or STALE. The max includes waits for the GIL
  that the reader thread holds while it decodes a chunk.

    python bench/leptrino.py [--seconds 5]
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from _common import machine

from hilsplc_leptrino import LeptrinoFTSensor
from hilsplc_leptrino import messages as msg
from hilsplc_leptrino.emulator import LeptrinoEmulator
from hilsplc_leptrino.protocol import Decoder, encode


def parser_rate(stuffed: bool, frames: int = 200_000) -> float:
    """Best of 5 throughputs [frames/s]."""
    counts = (0x1010, 2, 3, 4, 5, 6) if stuffed else (1, 2, 3, 4, 5, 6)
    stream = encode(msg.measurement_body(counts)) * frames
    chunks = [stream[i:i + 4096] for i in range(0, len(stream), 4096)]
    best = float("inf")
    for _ in range(5):
        d = Decoder()
        t0 = time.perf_counter()
        n = 0
        for c in chunks:
            n += len(d.feed(c))
        best = min(best, time.perf_counter() - t0)
        assert n == frames and d.error_count == 0
    return frames / best


def read_cost(seconds: float) -> tuple[np.ndarray, int, int]:
    """Per-scan read times [s], and the OK and STALE counts, at 1 kHz against the emulator.

    The loop sleeps to 0.3 ms before each deadline and spins the rest, as the executive does:
    a loop that only spins holds the GIL and starves the reader and emulator threads."""
    from hilsplc import Context, RealtimeClock  # here: one import order, hilsplc_leptrino first-party or not
    with LeptrinoEmulator((4.33, 0.0, 60.0, 0.0, 0.0, 0.0), rate=1200.0) as emu:
        ctx = Context(name="force", period=0.001, clock=RealtimeClock(), seed=0,
                              station_dir=Path("."), lookup=lambda n: None)
        p = LeptrinoFTSensor.schema().validate({"port": emu.port, "extra_ports": ["Fz"]}, prefix="devices.force")
        dev = LeptrinoFTSensor("force", p, ctx)
        image = [0.0, 0.0]
        dev.bind(image, {"F_hat": 0, "Fz": 1})
        dev.configure()
        try:
            dev.activate()
            n = int(seconds * 1000)
            times = np.empty(n)
            ok = stale = 0
            read = dev.read
            perf = time.perf_counter
            deadline = perf()
            for k in range(n):
                deadline += 0.001
                t0 = perf()
                s = read(k * 0.001)
                times[k] = perf() - t0
                ok += s == 0
                stale += s == 1
                rest = deadline - perf() - 0.0003
                if rest > 0:
                    time.sleep(rest)
                while perf() < deadline:
                    pass
        finally:
            dev.safe()
            dev.close()
    return times, ok, stale


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    print(machine())
    print(f"parser: {parser_rate(False):,.0f} frames/s plain, {parser_rate(True):,.0f} frames/s with a stuffed DLE "
          f"(target >= 200,000)")
    times, ok, stale = read_cost(args.seconds)
    us = times * 1e6
    print(f"read at 1 kHz for {args.seconds:g} s: p50/p99/max {np.percentile(us, 50):.1f}/"
          f"{np.percentile(us, 99):.1f}/{us.max():.1f} us (target <= 30 us); {ok} OK, {stale} STALE "
          f"of {len(us)} scans")


if __name__ == "__main__":
    main()

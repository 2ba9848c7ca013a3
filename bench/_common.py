"""Shared helpers of the benchmarks: load a station, run it, print a table."""
from __future__ import annotations

import platform
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hilsplc.assembly import build
from hilsplc.clock import VirtualClock
from hilsplc.executive import Executive
from hilsplc.plugins import load_registry
from hilsplc.record import Recorder
from hilsplc.station import load_station, parse_station


def reference_ms() -> float:
    """Best of 5 timings of a fixed pure-Python loop [ms]: how fast this machine is right now.

    Shared VMs change speed with their neighbours' load; the benchmarks print this beside
    their results so that runs can be compared (the results scale roughly with it)."""
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        x = 0
        for i in range(300_000):
            x += i & 7
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


def machine() -> str:
    import os
    return (f"{platform.python_implementation()} {platform.python_version()}, {os.cpu_count()} CPUs, "
            f"{platform.machine()}, {time.strftime('%Y-%m-%d %H:%M')}; reference loop {reference_ms():.1f} ms")


def station(path_or_text: str, overrides=(), registry=None):
    reg = registry or load_registry()
    if "\n" in path_or_text:
        return parse_station(path_or_text, reg, source="<bench>", overrides=overrides)
    return load_station(ROOT / path_or_text, reg, overrides)


def run(st, duration: float, *, clock=None, record: bool = True):
    """Run once; return (result, wall seconds)."""
    clock = clock or VirtualClock()
    assembly = build(st, clock)
    tmp = Path(tempfile.mkdtemp(prefix="hilsplc-bench-"))
    try:
        rec = (Recorder(tmp / "run", assembly.image, station_text=st.text, fsync_interval=0, format=st.record.format)
               if record else None)
        t0 = time.perf_counter()
        result = Executive(assembly, recorder=rec, duration=duration).run()
        return result, time.perf_counter() - t0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def median(xs):
    return statistics.median(xs)


def bare_scan(assembly):
    """The assembly's per-scan calls without the executive: ``scan(t)`` reads, updates, writes."""
    reads = [d.read for d in assembly.devices if d.has_read]
    updates = [b.update for b in assembly.blocks]
    writes = [d.write for d in assembly.devices if d.has_write]

    def scan(t: float) -> None:
        for f in reads:
            f(t)
        for f in updates:
            f(t)
        for f in writes:
            f(t)

    return scan


def seconds_option(doc: str, default: float = 5.0) -> float:
    """Parse ``--seconds`` (how long each per-scan cost loop runs) and print the machine line."""
    import argparse
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=default)
    seconds = ap.parse_args().seconds
    print(machine())
    return seconds


def print_scan_costs(seconds: float, costs: dict, target_us: float = 50.0) -> None:
    """One line per entry of ``costs`` (name -> array of per-call seconds): p50/p99/max at 1 kHz."""
    import numpy as np
    for name, times in costs.items():
        us = np.asarray(times) * 1e6
        print(f"{name} at 1 kHz for {seconds:g} s: p50/p99/max {np.percentile(us, 50):.1f}/"
              f"{np.percentile(us, 99):.1f}/{us.max():.1f} us (target <= {target_us:g} us)")

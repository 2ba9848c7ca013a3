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

from hilsplc import Session
from hilsplc.station.registry import load_registry
from hilsplc.station.spec import load_station, parse_station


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


def run(st, duration: float, *, clock: str = "virtual", record: bool = True):
    """Run once through the public API (hilsplc.Session); return (result, wall seconds)."""
    session = Session(st, clock=clock)
    tmp = Path(tempfile.mkdtemp(prefix="hilsplc-bench-"))
    try:
        exe = session.executive(duration=duration, record=False,
                                recorder=session.recorder(tmp / "run", fsync_interval=0) if record else None)
        t0 = time.perf_counter()
        result = exe.run()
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


def pace(deadline: float, spin: float = 0.0003) -> None:
    """Sleep to ``spin`` [s] before ``deadline`` (perf_counter time), then spin, as the executive does:
    a loop that only spins holds the GIL and starves the notifier and emulator threads."""
    rest = deadline - time.perf_counter() - spin
    if rest > 0:
        time.sleep(rest)
    while time.perf_counter() < deadline:
        pass


def time_scans(seconds: float, read, write, bus, before=None, noop_send: bool = False) -> dict:
    """Scan a CAN device every 1 ms for ``seconds`` as the executive does: ``read(t)``, ``write(t)``,
    then the can.bus's ``end_of_scan(t)`` (it sends the frames queued by ``write``, then its end-of-scan
    actions, e.g. the CANopen SYNC), then :func:`pace`. ``before(k)``, when given, runs first in scan
    ``k`` (untimed: the command of the scan). ``noop_send``: python-can's own ``send`` replaced by a
    no-op, to see can.bus's part of the flush without the interface's.

    Returns per-scan arrays: ``read``, ``write``, ``end_of_scan`` [s], ``frames`` (sent by that
    end_of_scan) and ``status`` (of read)."""
    import numpy as np
    n = int(seconds * 1000)
    out = {k: np.empty(n) for k in ("read", "write", "end_of_scan")}
    frames = np.empty(n, dtype=int)
    status = np.empty(n, dtype=int)
    end = bus.end_of_scan
    real = bus.bus.send
    if noop_send:
        bus.bus.send = lambda msg, timeout=None: None
    try:
        perf = time.perf_counter
        deadline = perf()
        for k in range(n):
            deadline += 0.001
            t = k * 0.001
            if before is not None:
                before(k)
            sent = bus.frames_sent
            t0 = perf()
            status[k] = read(t)
            t1 = perf()
            write(t)
            t2 = perf()
            end(t)
            t3 = perf()
            out["read"][k], out["write"][k], out["end_of_scan"][k] = t1 - t0, t2 - t1, t3 - t2
            frames[k] = bus.frames_sent - sent
            pace(deadline)
    finally:
        bus.bus.send = real
    out["frames"], out["status"] = frames, status
    return out


def print_scan_costs(seconds: float, scans: dict, own: dict | None = None, target_us: float = 50.0) -> None:
    """The per-scan costs of :func:`time_scans` side by side: p50/p99/max [us] of read, write, the
    bus's end_of_scan (per scan, and per frame it sent), and their sum; ``own`` (a ``noop_send`` run):
    the end_of_scan without python-can's send."""
    import numpy as np
    frames = scans["frames"]
    rows = {"read": scans["read"], "write": scans["write"], "end_of_scan (per scan)": scans["end_of_scan"],
            "end_of_scan (per frame)": scans["end_of_scan"][frames > 0] / frames[frames > 0],
            "read + write + end_of_scan": scans["read"] + scans["write"] + scans["end_of_scan"]}
    if own is not None:
        rows["end_of_scan without python-can's send"] = own["end_of_scan"]
    print(f"per-scan costs at 1 kHz for {seconds:g} s [us]   p50      p99      max   (target <= {target_us:g} us "
          f"for read and write)")
    for name, times in rows.items():
        us = np.asarray(times) * 1e6
        print(f"  {name:<40} {np.percentile(us, 50):7.1f}  {np.percentile(us, 99):7.1f}  {us.max():7.1f}")
    counts = np.bincount(frames)
    print("  frames sent per end_of_scan: " + ", ".join(f"{c} scans with {k}" for k, c in enumerate(counts) if c))

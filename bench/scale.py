"""The scan's cost against station size: N ``hils.limit`` blocks in a chain, side by side with a bare loop.

For each N (default 10, 100, 1,000 and 5,000), a generated station: ``hils.wheel_command`` writes
``s0``, then N ``hils.limit`` blocks each clamp the previous signal into the next (``s1`` ... ``sN``),
on the virtual clock. It runs for ``--scans`` scans without recording, with the CSV record (``csv``: rows
formatted on the scan thread, ``record.csv_writer: scan``; ``csv-p``: by the writer process, the default)
and with the MCAP record (when
the ``mcap`` package is there), and the same bound ``update`` methods
run in a bare Python loop in the same process. Printed per N and record format:

* ``loop``: wall time of the scan loop per scan, from its first wait for a deadline to its last
  (start-up and close excluded);
* ``blocks``: the bare loop's time per scan (the components' own calls);
* ``record``: the record phase's mean per scan from the run's own timing, less the same phase's mean
  without a record (the non-finite check of the image, and the stamp, which every scan has): the
  record's cost on the scan thread, per scan and per signal;
* ``executive``: loop minus bare loop minus record: what the executive adds around the calls, and that
  per component.

Targets (issue "Scale"): the executive's cost at most 3 us + 20 ns per component; the record's cost on
the scan thread at most 30 ns per signal.

    python bench/scale.py [--sizes 10,100,1000,5000] [--scans 2000] [--repeat 3] [--ring-bytes N]
"""
from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from _common import machine, median

from hilsplc.contract.clock import VirtualClock
from hilsplc.record import ring
from hilsplc.record.recorder import Recorder
from hilsplc.scan.executive import Executive
from hilsplc.scan.tasks import record_layout
from hilsplc.station.assembly import build
from hilsplc.station.registry import load_registry
from hilsplc.station.spec import mcap_missing, parse_station


def station_text(n: int, fmt: str = "csv") -> str:
    record = {"csv-p": "{format: csv, csv_writer: process}", "csv": "{format: csv, csv_writer: scan}"}.get(
        fmt, f"{{format: {fmt}}}")
    lines = ["station: {name: scale}", "scan: {period: 1 ms}", f"record: {record}", "blocks:",
             "  command: {type: hils.wheel_command, omega: 10 deg/s, signals: {omega_cmd: s0}}"]
    lines += [f"  lim{k}: {{type: hils.limit, signal: s{k - 1}, unit: rad/s, max: 1, output: s{k}}}"
              for k in range(1, n + 1)]
    return "\n".join(lines) + "\n"


def bare(assembly, scans: int) -> float:
    """Seconds per scan of the blocks' bound updates in a plain loop."""
    for b in assembly.blocks:
        b.reset()
    updates = [b.update for b in assembly.blocks]
    t0 = time.perf_counter()
    for k in range(scans):
        t = k * 0.001
        for f in updates:
            f(t)
    return (time.perf_counter() - t0) / scans


class _TimedClock(VirtualClock):
    """The virtual clock, noting when the loop first and last waited: the scan loop's own wall time."""

    first = last = 0.0
    waits = 0

    def sleep_until(self, deadline: float) -> None:
        now = time.perf_counter()
        if not self.waits:
            self.first = now
        self.last = now
        self.waits += 1
        super().sleep_until(deadline)


def one(n: int, fmt: str | None, scans: int, registry) -> dict:
    """One measurement: the loop's wall time per scan from its first wait to its last (start-up and close
    excluded), the record phase's mean, and the bare loop of the same bound methods."""
    st = parse_station(station_text(n, fmt or "csv"), registry, source="<scale>")
    tmp = Path(tempfile.mkdtemp(prefix="hilsplc-scale-"))
    try:
        clock = _TimedClock()
        assembly = build(st, clock)
        cols, tables = record_layout(assembly)
        rec = Recorder(tmp / "run", assembly.image, station_text=st.text, fsync_interval=0,
                       format="csv" if fmt == "csv-p" else fmt, columns=cols, tables=tables,
                       csv_writer=st.record.csv_writer) if fmt else None
        res = Executive(assembly, recorder=rec, duration=scans * st.scan.period).run()
        loop = (clock.last - clock.first) / (clock.waits - 1)
        record = res.summary["timing"]["phases"]["record"]["mean"] * 1e-6  # with no record: the check's
        b = bare(build(st, VirtualClock()), scans)
        return {"loop": loop, "bare": b, "record": record, "signals": len(assembly.image.names)}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="10,100,1000,5000")
    ap.add_argument("--scans", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--ring-bytes", type=int, default=0,
                    help="the writer processes' ring size (hilsplc.record.ring.RING_BYTES; 0: as it is)")
    args = ap.parse_args()
    if args.ring_bytes:
        ring.RING_BYTES = args.ring_bytes
    reg = load_registry()
    fmts: list[str | None] = [None, "csv", "csv-p"] + ([] if mcap_missing() else ["mcap"])
    print(f"# scale: N hils.limit blocks in a chain, virtual clock, {args.scans} scans a run, median of "
          f"{args.repeat}, ring {ring.RING_BYTES >> 10} KiB ({machine()})")
    print(f"{'N':>6s} {'record':>6s} {'loop/scan':>11s} {'blocks (bare)':>14s} {'record':>10s} {'per signal':>11s} "
          f"{'executive':>10s} {'per comp.':>10s}")
    misses: list[str] = []
    for n in (int(x) for x in args.sizes.split(",")):
        one(n, None, 200, reg)  # warm-up
        base = 0.0  # the record phase without a record (fmts[0] is None)
        for fmt in fmts:
            rs = [one(n, fmt, args.scans, reg) for _ in range(args.repeat)]
            loop, b, rec = (median([r[k] for r in rs]) for k in ("loop", "bare", "record"))
            if fmt is None:
                base, rec = rec, 0.0
            else:
                rec = max(0.0, rec - base)
            sigs = rs[0]["signals"]
            exe = loop - b - rec
            comps = n + 1
            print(f"{n:6d} {fmt or 'none':>6s} {loop * 1e6:9.1f}us {b * 1e6:12.1f}us {rec * 1e6:8.1f}us "
                  f"{rec / sigs * 1e9:9.0f}ns {exe * 1e6:8.1f}us {exe / comps * 1e9:8.0f}ns", flush=True)
            if fmt == "csv":
                continue  # record.csv_writer: scan, shown for comparison: the targets are the defaults'
            if exe > 3e-6 + 20e-9 * comps:
                misses.append(f"{n} {fmt or 'none'} executive {exe / comps * 1e9:.0f} ns a component")
            if fmt and rec / sigs > 30e-9:
                misses.append(f"{n} {fmt} record {rec / sigs * 1e9:.0f} ns a signal")
    print("targets: executive <= 3 us + 20 ns per component, record <= 30 ns per signal on the scan thread, for the "
          "default CSV writer (csv-p) and MCAP (csv: the scan thread's writer, for comparison)")
    print("result:", "PASS" if not misses else "BELOW TARGET at " + "; ".join(misses))


if __name__ == "__main__":
    main()

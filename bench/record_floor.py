"""The floor of the record's cost on the scan thread: what one call costs inside the scan loop.

``bench/scale.py``'s station (N ``hils.limit`` blocks in a chain, virtual clock) is run with its plan's
record row replaced, interleaved in the same repeats:

* ``none``: no row (the record phase is then the non-finite check and the stamp: the baseline);
* ``call``: a Python function that does nothing (the cost of calling the row at all);
* ``one pack``: one ``struct.pack_into`` of ``t`` and the values into the same slot every scan (one C
  call into memory that stays in the cache: the least that copying the image can cost);
* ``ring``: the real row of :class:`hilsplc.record.ring.Ring` (the CSV writer process's and MCAP's:
  the next slot of the ring, the check that the writer is not a whole ring behind, the commit).

Printed: each variant's record phase less the baseline, per scan and per signal.

    python bench/record_floor.py [--sizes 10,20,100,1000] [--scans 4000] [--repeat 7]
"""
from __future__ import annotations

import argparse
import struct

from _common import machine, median
from scale import station_text

from hilsplc.contract.clock import VirtualClock
from hilsplc.record.ring import DATA, Ring
from hilsplc.scan.executive import Executive
from hilsplc.station.assembly import build
from hilsplc.station.registry import load_registry
from hilsplc.station.spec import parse_station

VARIANTS = ("none", "call", "one pack", "ring")


def record_phase(st, variant: str, scans: int) -> float:
    """The record phase's mean [s] of one run with the row ``variant``."""
    plan_of = Executive._plan
    ring: list[Ring] = []

    def plan(ex):
        p = plan_of(ex)
        values = p._values
        if variant == "none":
            p.row = None
        elif variant == "call":
            p.row = lambda t: None
        else:
            ring.append(Ring(1 + len(values)))
            mm = ring[0].mm
            if variant == "ring":
                p.row = ring[0].bind_row(values, lambda: "the bench's ring is full")
            else:
                pack = struct.Struct(f"{1 + len(values)}d").pack_into

                def row(t: float) -> None:
                    pack(mm, DATA, t, *values)

                p.row = row
        return p

    Executive._plan = plan  # type: ignore[method-assign]
    try:
        res = Executive(build(st, VirtualClock()), recorder=None, duration=scans * st.scan.period).run()
    finally:
        Executive._plan = plan_of  # type: ignore[method-assign]
        for r in ring:
            r.close()
    return res.summary["timing"]["phases"]["record"]["mean"] * 1e-6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="10,20,100,1000")
    ap.add_argument("--scans", type=int, default=4000)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    reg = load_registry()
    print(f"# record floor: the row's cost in the scan loop, less the record phase without a row; "
          f"{args.scans} scans a run, median of {args.repeat} ({machine()})")
    print(f"{'N':>6s} {'signals':>8s} " + " ".join(f"{v:>20s}" for v in VARIANTS[1:]))
    for n in (int(x) for x in args.sizes.split(",")):
        st = parse_station(station_text(n, "csv"), reg, source="<record-floor>")
        runs: dict[str, list[float]] = {v: [] for v in VARIANTS}
        for _ in range(args.repeat):
            for v in VARIANTS:
                runs[v].append(record_phase(st, v, args.scans))
        base = median(runs["none"])
        signals = n + 1
        cells = []
        for v in VARIANTS[1:]:
            cost = median(runs[v]) - base
            cells.append(f"{cost * 1e9:8.0f} ns {cost / signals * 1e9:5.1f} ns/s")
        print(f"{n:6d} {signals:8d} " + " ".join(f"{c:>20s}" for c in cells), flush=True)
    print("ns/s: per signal. The target of issue 'Scale' is 30 ns a signal on the scan thread.")


if __name__ == "__main__":
    main()

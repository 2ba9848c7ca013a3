"""The cost of the executive itself per scan: no-op devices, ten trivial blocks (target: overhead <= 3 us).

Builds a station of two no-op devices (one input, one output) and ten blocks that each
copy one signal to the next, and runs it on the virtual clock without recording. The
same bound methods are also called in a bare Python loop, side by side in the same
process; the difference is what the executive adds (waiting, timing statistics, status
checks, overrun policy).

    python bench/executive_cost.py [--scans 200000] [--repeat 5]
"""
from __future__ import annotations

import argparse
import time
import timeit

from _common import bare_scan, machine, median, run, station

from hilsplc import Block, Device, Status, hookimpl
from hilsplc.station.registry import load_registry


class NoopIn(Device):
    """No-op input device."""
    TYPE = "bench.in"
    SIMULATED = True
    WRITES = {"s0": "1"}

    def read(self, t: float) -> Status:
        return Status.OK


class NoopOut(Device):
    """No-op output device."""
    TYPE = "bench.out"
    SIMULATED = True
    READS = {"s10": "1"}

    def write(self, t: float) -> Status:
        return Status.OK


class Copy(Block):
    """out = in."""
    TYPE = "bench.copy"
    READS = {"a": "1"}
    WRITES = {"b": "1"}

    def on_bind(self) -> None:
        self._i, self._o = self.slot["a"], self.slot["b"]

    def update(self, t: float) -> None:
        img = self.image
        img[self._o] = img[self._i]


class _Plugin:
    @hookimpl
    def hilsplc_device_types(self) -> list[type[Device]]:
        return [NoopIn, NoopOut]

    @hookimpl
    def hilsplc_block_types(self) -> list[type[Block]]:
        return [Copy]


STATION = ("station: {name: bench-noop}\nscan: {period: 0.001}\n"
           "devices:\n  i: {type: bench.in}\n  o: {type: bench.out}\nblocks:\n") + "".join(
    f"  b{k}: {{type: bench.copy, signals: {{a: s{k}, b: s{k + 1}}}}}\n" for k in range(10))


def bare_loop(assembly, scans: int) -> float:
    scan = bare_scan(assembly)
    t0 = time.perf_counter()
    for k in range(scans):
        scan(k * 0.001)
    return (time.perf_counter() - t0) / scans


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scans", type=int, default=200_000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    reg = load_registry({"bench": _Plugin()})
    st = station(STATION, registry=reg)
    from hilsplc.contract.clock import VirtualClock
    from hilsplc.station.assembly import build
    per_scan, bare, exec_p50 = [], [], []
    for _ in range(args.repeat):
        res, wall = run(st, args.scans * st.scan.period, record=False)
        per_scan.append(wall / res.scans)
        exec_p50.append(res.summary["timing"]["execution"]["p50"])
        bare.append(bare_loop(build(st, VirtualClock()), args.scans))
    total, base = median(per_scan) * 1e6, median(bare) * 1e6
    print(f"# executive cost per scan: 2 no-op devices + 10 copy blocks, virtual clock, no record ({machine()})")
    print(f"scans per run: {args.scans:,}; runs: {args.repeat}")
    print(f"executive, whole loop (wall / scans): median {total:.2f} us per scan")
    print(f"  of which the components themselves (bare loop of the same bound methods): {base:.2f} us")
    print(f"  executive overhead (difference): {total - base:.2f} us (target <= 3 us); scan execution p50 from "
          f"the run's own statistics: {median(exec_p50):.2f} us")
    image = build(st, VirtualClock()).image.values
    check = min(timeit.repeat(lambda: (s := sum(image)) - s, number=100_000, repeat=5)) / 100_000 * 1e6
    empty = min(timeit.repeat(lambda: None, number=100_000, repeat=5)) / 100_000 * 1e6
    print(f"  of which the non-finite check of the image ({len(image)} signals, one sum a scan): "
          f"{max(check - empty, 0.0):.3f} us")
    print("result:", "PASS" if total - base <= 3 else "ABOVE TARGET")


if __name__ == "__main__":
    main()

"""Virtual-clock throughput of sim-exp1-hils with recording (target: >= 50,000 scans/s on one core).

Runs the station for ``--duration`` seconds of station time, ``--repeat`` times, and prints
the median scans per second (wall), the times-real-time factor, the median per-phase
cost of one scan from the run's own timing statistics, and the simulated devices' share of it.
Then the record formats side by side, interleaved in the same repeats: ``record.format`` csv,
mcap and both, each with the median p50 of the record phase (the per-scan cost on the scan
thread), the median scans/s of the scan loop (``wall_time`` of the summary: until the end of the
run, before the record is closed) and the median time the record's close took (for MCAP:
waiting for the writer process, which encodes the rows on another core, to finish the file).

Then the multi-task example, ``sim-exp1-hils-1khz-sensor`` (the force sensor and its mean at 1 kHz,
the HILS loop at 10 Hz, both tables recorded): the median base ticks per second (target >= 40,000)
and each task's median execution p50.

    python bench/throughput.py [--duration 600] [--repeat 5]
"""
from __future__ import annotations

import argparse

from _common import machine, median, run, station

TARGET = 50_000  # scans/s with recording
TASKS_TARGET = 40_000  # base ticks/s of the 1 kHz + 10 Hz example with recording


def cost(res, wall: float) -> tuple[float, float, float]:
    """(record phase p50 [us], scans/s of the scan loop, seconds after the loop: the record's close)."""
    loop = res.summary["wall_time"]
    return res.summary["timing"]["phases"]["record"]["p50"], res.scans / loop, wall - loop


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=600.0, help="station time per run [s] (default 600 = 6000 scans)")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    st = station("stations/sim-exp1-hils.yaml")
    run(st, 10.0)  # warm-up: the soil table is built once per process
    formats = {f: station("stations/sim-exp1-hils.yaml", [f"record.format={f}"]) for f in ("mcap", "both")}
    rates, rates_norec, phases = [], [], []
    by_format: dict[str, list[tuple[float, float, float]]] = {"csv": [], "mcap": [], "both": []}
    for _ in range(args.repeat):
        res, wall = run(st, args.duration)
        rates.append(res.scans / wall)
        phases.append(res.summary["timing"])
        by_format["csv"].append(cost(res, wall))
        res2, wall2 = run(st, args.duration, record=False)
        rates_norec.append(res2.scans / wall2)
        for f, st_f in formats.items():
            res3, wall3 = run(st_f, args.duration)
            by_format[f].append(cost(res3, wall3))
    med = median(rates)
    print(f"# throughput: sim-exp1-hils, virtual clock ({machine()})")
    print(f"scans per run: {res.scans}; runs: {args.repeat} (interleaved with/without recording)")
    print(f"with recording:    median {med:,.0f} scans/s  (min {min(rates):,.0f}, max {max(rates):,.0f})"
          f"  = {med * st.scan.period:,.0f} x real time at {1 / st.scan.period:g} Hz; target >= {TARGET:,} scans/s")
    print(f"without recording: median {median(rates_norec):,.0f} scans/s")
    p = {k: median([t["phases"][k]["p50"] for t in phases]) for k in ("read", "blocks", "write", "record")}
    e = median([t["execution"]["p50"] for t in phases])
    print("median per-scan p50 [us]: execution {:.1f} = read {read:.1f} + blocks {blocks:.1f} + write {write:.1f} "
          "+ record {record:.1f} (+ timing)".format(e, **p))
    devs = {f"{name}.{ph}": median([t["devices"][name][ph]["mean"] for t in phases])
            for name, d in phases[0]["devices"].items() for ph in ("read", "write") if d[ph]["count"]}
    print(f"devices, median of the mean [us]: {sum(devs.values()):.1f} = "
          + " + ".join(f"{k} {v:.1f}" for k, v in devs.items()))
    print("record.format (medians of the runs): record phase p50 per scan, scan loop rate, close of the record")
    for f, xs in by_format.items():
        rec, loop, close = (median([x[k] for x in xs]) for k in range(3))
        print(f"  {f:5s} record {rec:5.1f} us/scan   loop {loop:9,.0f} scans/s   close {close * 1e3:6.0f} ms")
    print("result:", "PASS" if med >= TARGET else "BELOW TARGET")
    tasks(args)


def tasks(args: argparse.Namespace) -> None:
    """The 1 kHz + 10 Hz example: base ticks per second with recording (one tick = 1 ms of station time)."""
    st = station("stations/sim-exp1-hils-1khz-sensor.yaml")
    duration = min(args.duration, 120.0)
    run(st, 2.0)  # warm-up
    rates, fast, hils = [], [], []
    for _ in range(args.repeat):
        res, wall = run(st, duration)
        ticks = round(duration / st.scan.period)
        rates.append(ticks / wall)
        fast.append(res.summary["tasks"]["fast"]["timing"]["execution"]["p50"])
        hils.append(res.summary["tasks"]["hils"]["timing"]["execution"]["p50"])
    med = median(rates)
    print(f"# multi-task: sim-exp1-hils-1khz-sensor ({duration:g} s = {round(duration / st.scan.period):,} base ticks "
          f"per run, {args.repeat} runs, recording scan.csv and scan.fast.csv)")
    print(f"base ticks/s: median {med:,.0f} (min {min(rates):,.0f}, max {max(rates):,.0f}); target >= "
          f"{TASKS_TARGET:,}; execution p50: fast {median(fast):.1f} us, hils {median(hils):.1f} us")
    print("result:", "PASS" if med >= TASKS_TARGET else "BELOW TARGET")


if __name__ == "__main__":
    main()

"""Real-time loop at 10 Hz and 1 kHz against a naive ``time.sleep(period)`` loop, in the same run.

For each rate, three loops run one after the other for ``--seconds`` each, doing the same
work per cycle (one scan of sim-exp1-hils at that period: the simulated devices and the
paper's blocks, with recording for the executive):

* ``naive``: ``work(); time.sleep(period)``; lateness = wake - (sleep start + period);
  an overrun is a cycle whose period exceeds 1.5 periods; drift = how far its
  k-th wake is behind k periods after the start, at the end;
* ``executive, defaults``: the hilsplc executive on the real-time clock with no
  ``scan.realtime`` section: absolute phase-aligned deadlines, timer slack 1 ns, and the
  default sleep-then-spin through a margin the clock learns from its own oversleeps (the largest
  of the last 256 plus 20 us, at least 1 % of the period, at most ``min(0.3 * period, 2 ms)``);
  lateness = wake -
  deadline; the row gives the learned margin's range and the CPU its spin costs (margin / period);
* ``executive, spin 0``: the same with the spin turned off (``scan.realtime.spin: 0``);
* ``executive, old default spin 0.3 ms``: the fixed ``min(0.3 ms, 0.3 * period)`` of before;
* ``executive, spin S``: each ``--spins`` value;
* ``defaults+fifo``: the defaults with ``scan.realtime.fifo_priority`` too (SCHED_FIFO;
  needs root or CAP_SYS_NICE, else the executive warns and the row equals the defaults').

Then (``--tasks``, on by default) the multi-task example ``sim-exp1-hils-1khz-sensor`` (a 1 kHz task
and the 10 Hz HILS task on a 1 ms base tick) with the defaults: each task's lateness (its scan's
start minus its deadline: the 10 Hz task's includes the 1 kHz scan that runs before it in the
same tick), judged at the base tick (the 1 kHz task, the first of every tick) against the naive
1 kHz loop of the same run.

Targets at 10 Hz and at 1 kHz, for the defaults: p99 lateness at most 20 us, and at least 10x
lower than the naive loop in the same run; overruns are reported. Prints p50/p99/max lateness [us],
overrun counts, and the CPU time the hypervisor stole during each loop (from /proc/stat): on a
shared VM, stalls of the whole guest show up as overruns that no code in the guest can prevent.
The overrun policy is relaxed for the measurement (overruns are counted, never fault).

    python bench/realtime.py [--seconds 30] [--rates 10,1000] [--spins 0.0009] [--no-tasks]
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np
from _common import bare_scan, machine, run, station

from hilsplc.scan.timing import Stat
from hilsplc.station.assembly import build


def _default_timer_slack() -> None:
    """Undo the executive's 1 ns timer slack (prctl value 0 = the thread's default, 50 us)."""
    import ctypes
    try:
        ctypes.CDLL(None).prctl(29, 0, 0, 0, 0)  # PR_SET_TIMERSLACK
    except (OSError, AttributeError):
        pass


def naive_loop(st, seconds: float) -> dict:
    from hilsplc.contract.clock import VirtualClock  # the work itself: same assembly, its clock only for its devices
    period = st.scan.period
    clock = VirtualClock()
    assembly = build(st, clock)
    for d in assembly.devices:
        d.configure()
        d.activate()
    for b in assembly.blocks:
        b.reset()
    scan = bare_scan(assembly)
    _default_timer_slack()  # a naive loop does not tune the timer slack
    late, per = [], []
    overruns = 0
    n = int(seconds / period)
    start = prev = time.monotonic()
    for k in range(n):
        t = k * period
        clock.sleep_until(t)
        scan(t)
        before = time.monotonic()
        time.sleep(period)
        wake = time.monotonic()
        late.append(int((wake - (before + period)) * 1e9))
        per.append(int((wake - prev) * 1e9))
        if wake - prev > 1.5 * period:
            overruns += 1
        prev = wake
    for d in assembly.devices:
        d.safe()
        d.close()
    drift = (prev - start) - n * period
    stat = Stat()
    stat.add_many(np.array(late, np.int64))
    return {"lateness": stat.summary(), "overruns": overruns, "drift_ms": round(drift * 1e3, 1), "cycles": n}


def executive_loop(st, seconds: float) -> dict:
    result, _ = run(st, seconds, clock="realtime")
    tm = result.summary["timing"]
    return {"lateness": tm["lateness"], "overruns": tm["overruns"], "skipped": tm["skipped_scans"],
            "execution": tm["execution"], "cycles": result.scans, "warnings": result.summary["warnings"],
            "ended": result.ended, "margin": result.summary.get("spin_margin") or {}}


def steal_ms() -> float:
    """CPU time stolen by the hypervisor so far, all CPUs [ms] (Linux /proc/stat; 0 elsewhere)."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[8]) * 1000.0 / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def fmt(lat: dict) -> str:
    return f"{lat['p50']:9.1f} {lat['p99']:9.1f} {lat['max']:9.1f}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rates", default="10,1000")
    ap.add_argument("--spins", default="0.0009",
                    help="more spin windows [s] to compare (0.9 ms at 1 kHz is a near-continuous busy wait)")
    ap.add_argument("--fifo", type=int, default=50, help="SCHED_FIFO priority of the +fifo loop (0: skip it)")
    ap.add_argument("--no-tasks", dest="tasks", action="store_false", help="skip the multi-task loop")
    args = ap.parse_args()
    spins = [float(x) for x in args.spins.split(",") if x]
    print(f"# real-time loop, {args.seconds:g} s per loop ({machine()})")
    print(f"{'rate':>7s} {'loop':34s} {'p50 [us]':>9s} {'p99 [us]':>9s} {'max [us]':>9s} {'overruns':>9s}  notes")
    verdicts = []
    naive_p99: dict[float, float] = {}
    for rate in (float(r) for r in args.rates.split(",")):
        period = 1.0 / rate
        # measure, do not fault: a host stall must not end the measurement
        base = [f"scan.period={period!r}", "scan.overrun.max_scan_periods=1e6",
                "scan.overrun.max_consecutive=1000000000"]
        variants = [("defaults (learned margin)", base), ("spin 0", base + ["scan.realtime.spin=0"]),
                    ("old default spin 0.3 ms", base + [f"scan.realtime.spin={min(0.3e-3, 0.3 * period)!r}"])]
        variants += [(f"spin {sp * 1e3:g} ms", base + [f"scan.realtime.spin={sp!r}"]) for sp in spins if sp < period]
        if args.fifo:
            variants.append((f"defaults+fifo {args.fifo}", base + [f"scan.realtime.fifo_priority={args.fifo}"]))
        s0 = steal_ms()
        nv = naive_loop(station("stations/sim-exp1-hils.yaml", base), args.seconds)
        label = f"{rate:g} Hz"
        naive_p99[rate] = nv["lateness"]["p99"]
        print(f"{label:>7s} {'naive sleep':34s} {fmt(nv['lateness'])} {nv['overruns']:9d}  "
              f"drift {nv['drift_ms']} ms after {nv['cycles']} cycles; host steal {steal_ms() - s0:.0f} ms",
              flush=True)
        results = []
        for name, overrides in variants:
            s0 = steal_ms()
            r = executive_loop(station("stations/sim-exp1-hils.yaml", overrides), args.seconds)
            results.append((name, r))
            print(f"{'':>7s} {'executive, ' + name:34s} {fmt(r['lateness'])} {r['overruns']:9d}  "
                  f"{r['cycles']} scans, skipped {r['skipped']}, execution p50 {r['execution']['p50']:.1f} us, "
                  f"host steal {steal_ms() - s0:.0f} ms"
                  + (f", ended by {r['ended']}" if r["ended"] != "duration" else "")
                  + (f"; margin {r['margin']['min_us']:g}-{r['margin']['max_us']:g} us (end "
                     f"{r['margin']['margin_us']:g}), spin CPU {r['margin']['margin_us'] * 1e-4 / period:.2f} %"
                     if r["margin"].get("learned") else "")
                  + (f"; warnings: {r['warnings']}" if r["warnings"] else ""), flush=True)
        if results:  # every rate: the learned margin must fit 10 Hz and 1 kHz alike
            name, r = results[0]
            ratio = nv["lateness"]["p99"] / max(r["lateness"]["p99"], 1e-3)
            ok = ratio >= 10 and r["lateness"]["p99"] <= 20
            verdicts.append(ok)
            print(f"{'':>7s} {label}, executive with the defaults: p99 {r['lateness']['p99']:.1f} us "
                  "(target <= 20 us), "
                  f"naive p99 / p99 = {ratio:.1f}x (target >= 10x), overruns {r['overruns']}: "
                  f"{'PASS' if ok else 'BELOW TARGET'}")
    if args.tasks:
        verdicts.append(tasks_loop(args.seconds, naive_p99.get(1000.0)))
    if verdicts:
        print("result:", "PASS" if all(verdicts) else "BELOW TARGET")


def tasks_loop(seconds: float, naive: float | None) -> bool:
    """The 1 kHz + 10 Hz example on the real-time clock with the defaults; True when the base tick meets the targets."""
    relaxed = ["scan.overrun.max_scan_periods=1e6", "scan.overrun.max_consecutive=1000000000"]
    s0 = steal_ms()
    result, _ = run(station("stations/sim-exp1-hils-1khz-sensor.yaml", relaxed), seconds, clock="realtime")
    tasks = result.summary["tasks"]
    margin = result.summary.get("spin_margin") or {}
    for name, task in tasks.items():
        tm = task["timing"]
        print(f"{'tasks':>7s} {'executive, task ' + name + ' (' + format(task['period'], 'g') + ' s)':34s} "
              f"{fmt(tm['lateness'])} {task['overruns']:9d}  {task['scans']} scans, skipped {task['skipped_scans']}, "
              f"execution p50 {tm['execution']['p50']:.1f} us", flush=True)
    print(f"{'':>7s} base tick 1 ms: margin {margin.get('min_us', 0):g}-{margin.get('max_us', 0):g} us, host steal "
          f"{steal_ms() - s0:.0f} ms" + (f", ended by {result.ended}" if result.ended != "duration" else ""))
    p99 = tasks["fast"]["timing"]["lateness"]["p99"]
    ratio = naive / max(p99, 1e-3) if naive else float("nan")
    ok = p99 <= 20 and (naive is None or ratio >= 10)
    print(f"{'':>7s} multi-task, base tick (task fast): p99 {p99:.1f} us (target <= 20 us), naive 1 kHz p99 / p99 = "
          f"{ratio:.1f}x (target >= 10x): {'PASS' if ok else 'BELOW TARGET'}")
    return ok


if __name__ == "__main__":
    main()

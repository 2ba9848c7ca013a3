"""Real-time loop at 10 Hz and 1 kHz against a naive ``time.sleep(period)`` loop, in the same run.

For each rate, three loops run one after the other for ``--seconds`` each, doing the same
work per cycle (one scan of sim-exp1-hils at that period: the simulated devices and the
paper's blocks, with recording for the executive):

* ``naive``: ``work(); time.sleep(period)``; lateness = wake - (sleep start + period);
  an overrun is a cycle whose period exceeds 1.5 periods; drift = how far its
  k-th wake is behind k periods after the start, at the end;
* ``executive``: the hilsplc executive on the real-time clock, sleeping to absolute
  phase-aligned deadlines (timer slack 1 ns); lateness = wake - deadline;
* ``executive+spin``: the same with ``scan.realtime.spin`` (sleep to deadline - spin,
  then busy-wait).

Targets at 1 kHz: p99 lateness of the executive at least 5x lower than the naive loop,
and zero overruns. Prints p50/p99/max lateness [us] and overrun counts.

    python bench/realtime.py [--seconds 30] [--rates 10,1000] [--spin 0.0003]
"""
from __future__ import annotations

import argparse
import math
import time

from _common import machine, run, station
from hilsplc.clock import RealtimeClock
from hilsplc.plant import build
from hilsplc.timing import Stat


def _default_timer_slack() -> None:
    """Undo the executive's 1 ns timer slack (prctl value 0 = the thread's default, 50 us)."""
    import ctypes
    try:
        ctypes.CDLL(None).prctl(29, 0, 0, 0, 0)  # PR_SET_TIMERSLACK
    except (OSError, AttributeError):
        pass


def naive_loop(st, seconds: float) -> dict:
    from hilsplc.clock import VirtualClock  # the work itself: same plant, its clock only for its devices
    period = st.scan.period
    clock = VirtualClock()
    plant = build(st, clock)
    for d in plant.devices:
        d.configure()
        d.activate()
    for b in plant.blocks:
        b.reset()
    reads = [d.read for d in plant.devices if d.has_read]
    updates = [b.update for b in plant.blocks]
    writes = [d.write for d in plant.devices if d.has_write]
    _default_timer_slack()  # a naive loop does not tune the timer slack
    late, per = Stat(), Stat()
    overruns = 0
    n = int(seconds / period)
    start = prev = time.monotonic()
    for k in range(n):
        t = k * period
        clock.sleep_until(t)
        for f in reads:
            f(t)
        for f in updates:
            f(t)
        for f in writes:
            f(t)
        before = time.monotonic()
        time.sleep(period)
        wake = time.monotonic()
        late.add(wake - (before + period))
        per.add(wake - prev)
        if wake - prev > 1.5 * period:
            overruns += 1
        prev = wake
    for d in plant.devices:
        d.safe()
        d.close()
    drift = (prev - start) - n * period
    return {"lateness": late.summary(), "overruns": overruns, "drift_ms": round(drift * 1e3, 1), "cycles": n}


def executive_loop(st, seconds: float, spin: float) -> dict:
    result, _ = run(st, seconds, clock=RealtimeClock(spin=spin))
    tm = result.summary["timing"]
    return {"lateness": tm["lateness"], "overruns": tm["overruns"], "skipped": tm["skipped_scans"],
            "execution": tm["execution"], "cycles": result.scans, "warnings": result.summary["warnings"],
            "ended": result.ended}


def fmt(lat: dict) -> str:
    return f"{lat['p50']:9.1f} {lat['p99']:9.1f} {lat['max']:9.1f}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rates", default="10,1000")
    ap.add_argument("--spin", type=float, default=0.0003, help="spin window of the executive+spin loop [s]")
    args = ap.parse_args()
    print(f"# real-time loop, {args.seconds:g} s per loop ({machine()})")
    print(f"{'rate':>7s} {'loop':16s} {'p50 [us]':>9s} {'p99 [us]':>9s} {'max [us]':>9s} {'overruns':>9s}  notes")
    verdicts = []
    for rate in (float(r) for r in args.rates.split(",")):
        period = 1.0 / rate
        overrides = [f"scan.period={period!r}"]
        st = station("stations/sim-exp1-hils.yaml", overrides)
        st_spin = station("stations/sim-exp1-hils.yaml", overrides + [f"scan.realtime.spin={args.spin!r}"])
        nv = naive_loop(st, args.seconds)
        ex = executive_loop(st, args.seconds, 0.0)
        es = executive_loop(st_spin, args.seconds, args.spin)
        label = f"{rate:g} Hz"
        print(f"{label:>7s} {'naive sleep':16s} {fmt(nv['lateness'])} {nv['overruns']:9d}  "
              f"drift {nv['drift_ms']} ms after {nv['cycles']} cycles")
        for name, r in (("executive", ex), (f"executive+spin", es)):
            print(f"{'':>7s} {name:16s} {fmt(r['lateness'])} {r['overruns']:9d}  "
                  f"{r['cycles']} scans, skipped {r['skipped']}, execution p50 {r['execution']['p50']:.1f} us"
                  + (f"; warnings: {r['warnings']}" if r["warnings"] else ""))
        if rate >= 1000:
            best = min(ex, es, key=lambda r: r["lateness"]["p99"])
            ratio = nv["lateness"]["p99"] / max(best["lateness"]["p99"], 1e-3)
            ok = ratio >= 5 and best["overruns"] == 0
            verdicts.append(ok)
            which = "executive+spin" if best is es else "executive"
            print(f"{'':>7s} 1 kHz: naive p99 / {which} p99 = {ratio:.1f}x (target >= 5x), "
                  f"{which} overruns {best['overruns']} (target 0): {'PASS' if ok else 'BELOW TARGET'}")
    if verdicts:
        print("result:", "PASS" if all(verdicts) else "BELOW TARGET")


if __name__ == "__main__":
    main()

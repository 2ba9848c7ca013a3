"""The paper's Experiment 4 on the simulated testbed: does the steady velocity fall with d?

Runs ``stations/sim-exp4-hils-w5.yaml`` and ``-w15.yaml`` for d = 0.990 ... 0.998 (a sweep on the
virtual clock, 60 s each, deterministic) and prints, for every run, two steady velocities side by
side:

* ``steady_mean``: the mean over the steady window that ``hilsplc compare`` detects (from the time
  the velocity last leaves 10 % of its final mean), which starts later for a slower-settling d;
* ``v_ss(last 10 s)``: :func:`hilsplc.analysis.metrics.transient_metrics`' steady velocity, the mean
  over the fixed last 10 s, which does not depend on where steady state starts;

and the settling time (2 %), the overshoot and the diverged flag. The README's Exp. 4 sentences
quote this script's output::

    python examples/exp4_trend.py [--duration 60] [--jobs 2]
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from hilsplc.analysis.metrics import transient_metrics
from hilsplc.analysis.runs import load_run
from hilsplc.analysis.sweep import Axis, sweep

ROOT = Path(__file__).resolve().parent.parent
D_VALUES = ("0.990", "0.992", "0.994", "0.996", "0.998")


def fmt(x: object, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    print(f"{'station':18s} {'d':>6s} {'steady from [s]':>16s} {'steady_mean':>12s} {'v_ss(last 10 s)':>16s} "
          f"{'t_settle [s]':>13s} {'overshoot':>10s} {'diverged':>9s}")
    with tempfile.TemporaryDirectory() as tmp:
        for w in (5, 15):
            name = f"sim-exp4-hils-w{w}"
            rows = sweep(str(ROOT / "stations" / f"{name}.yaml"), [Axis("blocks.dynamics.d", D_VALUES)],
                         duration=args.duration, out=Path(tmp) / name, jobs=args.jobs)
            for d, row in zip(D_VALUES, rows):
                m = transient_metrics(load_run(row["run"]))
                print(f"{name:18s} {d:>6s} {fmt(row.get('steady_start'), '.1f'):>16s} "
                      f"{fmt(row.get('steady_mean'), '.4e'):>12s} {fmt(m['steady_velocity'], '.4e'):>16s} "
                      f"{fmt(m['settling_time'], '.1f'):>13s} {fmt(m['overshoot'], '.2%'):>10s} "
                      f"{fmt(m['diverged'], ''):>9s}")


if __name__ == "__main__":
    main()

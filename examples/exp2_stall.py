"""Experiment 2's stall regime: which constant-force springs the simulated wheel pulls, and where the carriage ends.

Runs every Exp. 2 station pair (``stations/sim-exp2-{hils,actual}-<load>.yaml``, 3.9 ... 46.1 N)
with the spring as a cable (``slack: true`` / ``F_load_slack: true``, the default) and as the
former spring that pulls behind its attach point (``false``), and prints per run how it ended
(``ok`` or the fault's component), the end time, the carriage position ``x`` and the velocity
``v`` at the end and the lowest ``x`` reached. Deterministic (virtual clock, seeded stations).

    python examples/exp2_stall.py [--duration 60] [--markdown]
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from _experiments import ROOT, arguments, run_recorded

from hilsplc.station.registry import load_registry
from hilsplc.station.spec import load_station

LOADS = ("3.9", "9.8", "19.6", "28.4", "38.3", "46.1")
SLACK_KEY = {"hils": "blocks.load.slack", "actual": "devices.testbed.F_load_slack"}


def main() -> None:
    args = arguments(__doc__)
    reg = load_registry()
    tmp = Path(tempfile.mkdtemp(prefix="exp2-stall-"))
    if args.markdown:
        print("| load | run | spring | ended | at t | x at the end | v at the end | lowest x |")
        print("|---|---|---|---|---|---|---|---|")
    for load in LOADS:
        for mode in ("actual", "hils"):
            for slack in ("true", "false"):
                st = load_station(ROOT / f"stations/sim-exp2-{mode}-{load}.yaml", reg, [f"{SLACK_KEY[mode]}={slack}"])
                out = tmp / f"{mode}-{load}-{slack}"
                result, run = run_recorded(st, args.duration, out)
                x, v = run.signal("x"), run.signal("v")
                fault = result.fault or {}
                ended = "ok" if result.exit_code == 0 else f"fault: {fault.get('component', '?')}"
                spring = "cable (slack)" if slack == "true" else "pulls behind"
                cells = (f"{load} N", mode, spring, ended, f"{run.t[-1]:.1f} s", f"{x[-1]:+.3f} m",
                         f"{v[-1]:+.2e} m/s", f"{float(np.min(x)):+.3f} m")
                print("| " + " | ".join(cells) + " |" if args.markdown else "  ".join(f"{c:>14s}" for c in cells),
                      flush=True)


if __name__ == "__main__":
    main()

"""The numbers of docs/whatif.md: replay against the closed-loop what-if, for a change of d inside the loop.

Records ``stations/sim-exp1-hils.yaml`` at its d = 0.994 and afresh at d = 0.990 (the "real run at that
d"), then from the d = 0.994 record makes, at d = 0.990: the replay (``hilsplc replay``: the recorded
force fed to the blocks, open loop), the what-if on the recorded soil and the what-if on the soil
calibrated from the record (``hilsplc whatif``, ``--calibrate``: closed loop on the simulated testbed).
Prints each one's Table 2 comparison with the fresh run (``hilsplc compare``: the average relative error of
v at steady state, the steady velocities) and the replay's warning. Deterministic (virtual clock, seed 1).

    python examples/whatif_numbers.py [--duration 60] [--out DIR]
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a checkout: hence the noqa: E402 below

from hilsplc.analysis.compare import compare  # noqa: E402
from hilsplc.analysis.replay import replay  # noqa: E402
from hilsplc.analysis.runs import load_run  # noqa: E402
from hilsplc.analysis.whatif import whatif  # noqa: E402
from hilsplc.session import Session, station_path  # noqa: E402
from hilsplc.station.registry import load_registry  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0, help="station time of every run [s] (default 60)")
    ap.add_argument("--out", help="keep the runs here (default: a temporary folder)")
    args = ap.parse_args()
    logging.basicConfig(format="  warning: %(message)s", level=logging.WARNING)
    reg = load_registry(lazy=False)
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(args.out or tmp)
        d = ["blocks.dynamics.d=0.990"]
        dur = [f"scan.duration={args.duration:g}"]
        for name, sets in (("record-d0.994", dur), ("fresh-d0.990", [*dur, *d])):
            Session(station_path("sim-exp1-hils.yaml"), overrides=sets, registry=reg).run(base / name)
        rec, fresh = base / "record-d0.994", base / "fresh-d0.990"
        print(f"sim-exp1-hils, {args.duration:g} s: recorded at d = 0.994, each at d = 0.990 against a fresh run "
              "at d = 0.990 (hilsplc compare)")
        replay(rec, d, base / "replay", reg)
        whatif(rec, d, base / "whatif", reg)
        whatif(rec, d, base / "whatif-calibrated", reg, calibrate=True)
        print(f"{'':34s} {'error of v':>11s} {'v steady [m/s]':>15s} {'fresh [m/s]':>12s} {'F at t = dt':>12s}")
        for label, run in (("fresh d = 0.994 (as recorded)", rec), ("replay (open loop)", base / "replay"),
                           ("whatif, recorded soil", base / "whatif"),
                           ("whatif --calibrate", base / "whatif-calibrated")):
            c = compare(load_run(run), load_run(fresh)).as_dict()
            print(f"{label:34s} {100 * c['average_relative_error']:10.2f} % {c['hils']['average_velocity']:15.4e} "
                  f"{c['actual']['average_velocity']:12.4e} {c['hils']['max_force_at_dt']:10.2f} N")
        fit = json.loads((base / "whatif-calibrated" / "summary.json").read_text())["whatif"]["fit"]["soil"]
        f_dt = compare(load_run(fresh), load_run(fresh)).as_dict()["actual"]["max_force_at_dt"]
        print("calibrated soil: " + ", ".join(f"{k} {fit[k]:.4g}" for k in ("phi", "n", "k_phi", "K"))
              + f"; the fresh run's force at t = dt: {f_dt:.2f} N")


if __name__ == "__main__":
    main()

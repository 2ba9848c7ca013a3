"""The calibration of docs/calibration.md: fixed-slip runs on a soil with known parameters, then ``hilsplc calibrate``.

    python tools/calibrate_demo.py [--out DIR] [--noise 0.05]     # about 10 s

Makes 21 runs of ``stations/sim-calibration.yaml`` (20 s each, virtual clock) on a soil that differs
from Toyoura sand (``phi`` 35 deg, ``n`` 1.6, ``k_phi`` 1.3 times, ``K`` 0.7 times), at the loads
40, 60 and 90 N and the slips 0.05 to 0.8, with the force sensor's noise (``--noise`` N), and fits
them from Toyoura sand with ``hilsplc calibrate`` (the default ``--fit phi,n,k_phi,K``). Prints the
true values, the command's table and each fitted value's error against the truth; writes the runs,
``fitted.yaml`` and ``fit.png`` (with matplotlib) under ``--out`` (default: a temporary folder).
Then fits the W = 60 N runs at slips up to 0.2 alone, to show the warnings of runs that do not
excite every parameter.
"""
from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

TRUE = {"phi": 35.0, "n": 1.6, "k_phi": round(122.7 * 1.3, 6), "K": round(0.0283 * 0.7, 8)}
SLIPS = (0.05, 0.1, 0.2, 0.3, 0.45, 0.6, 0.8)
LOADS = (40, 60, 90)


def main() -> None:
    from hilsplc.analysis.figure_kit import matplotlib_missing
    from hilsplc.cli import main as hilsplc
    from hilsplc.scan.stop import StopRequest
    from hilsplc.session import Session
    from hilsplc.sim.soil_file import load_soil

    ap = argparse.ArgumentParser()
    ap.add_argument("--out", help="folder for the runs and the fitted soil (default: a temporary one)")
    ap.add_argument("--noise", type=float, default=0.05, help="the force sensor's noise [N] (default 0.05)")
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="hilsplc-calibrate-"))
    station = ROOT / "stations" / "sim-calibration.yaml"
    r_omega = 0.1 * math.radians(10.0)
    runs = []
    for W in LOADS:
        for s in SLIPS:
            d = out / f"W{W}-s{s}"
            sets = [f"devices.testbed.W={W}", f"blocks.carriage_command.v={r_omega * (1 - s)}",
                    f"devices.force.noise={args.noise}", *(f"devices.testbed.{k}={v}" for k, v in TRUE.items())]
            res = Session(station, overrides=sets).executive(d, duration=20.0).run()
            if res.exit_code:
                raise SystemExit(f"{d}: {res.summary.get('reason')}")
            runs.append(str(d))
    print(f"# {len(runs)} runs of stations/sim-calibration.yaml, 20 s each: loads {', '.join(map(str, LOADS))} N, "
          f"slips {', '.join(map(str, SLIPS))}; force noise {args.noise} N")
    print("# the soil they were made on: " + ", ".join(f"{k} {v:g}" for k, v in TRUE.items()))
    fitted = out / "fitted.yaml"
    plot = [] if matplotlib_missing() else ["--plot", str(out / "fit.png")]
    print("$ hilsplc calibrate RUNS... -o fitted.yaml")
    code = hilsplc(["calibrate", *runs, "-o", str(fitted), *plot], stop=StopRequest())
    if code:
        raise SystemExit(code)
    soil = load_soil(str(fitted), out)
    print("error against the truth: " + ", ".join(
        f"{k} {100 * (getattr(soil, 'phi_deg' if k == 'phi' else k) / v - 1):+.3f} %" for k, v in TRUE.items()))
    low = [d for d in runs if d.split("/")[-1].startswith("W60-") and float(d.split("-s")[-1]) <= 0.2]
    print("$ hilsplc calibrate (the W = 60 N runs at slips up to 0.2 only)")
    hilsplc(["calibrate", *low], stop=StopRequest())
    print(f"# runs and fitted.yaml in {out}")


if __name__ == "__main__":
    main()

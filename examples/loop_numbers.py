"""Numbers of the paper's loop on the simulated Toyoura sand, from the station's own model.

A thin wrapper over :mod:`hilsplc.analysis.stability` (``hilsplc stability`` prints the full table,
for every damping form and at fractions of the scan period). Prints, for a station
(default stations/sim-exp1-hils.yaml): the steady slip where the drawbar pull equals
F_D (+ F_vir), the steady velocity, the soil's slope dDP/ds there, its velocity
stiffness c_s = (dDP/ds) / (r omega), the loop gain g = c_s dt / m, and for the paper's
and the effective-mass forms the closed-loop poles and the stability range of d (one
scan of delay, lags neglected; see docs/physics.md and docs/blocks-damping.md):

    paper:           z^2 - (1 - d - g) z - d = 0       stable iff 0 < g < 2 (1 - d)
    effective_mass:  z = 1 - (1 - d) g                 stable iff d > 1 - 2/g; deadbeat at d = 1 - 1/g

    python examples/loop_numbers.py [STATION.yaml] [--set KEY=VALUE ...]
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a checkout: hence the noqa: E402 below

from hilsplc.analysis.linear import critical, loop_gain, poles, stable_range  # noqa: E402
from hilsplc.analysis.loop import station_loop  # noqa: E402
from hilsplc.analysis.operating_point import model_operating_point  # noqa: E402
from hilsplc.station.registry import load_registry  # noqa: E402
from hilsplc.station.spec import load_station  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("station", nargs="?", default=str(Path(__file__).resolve().parent.parent /
                                                      "stations/sim-exp1-hils.yaml"))
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args()
    st = load_station(args.station, load_registry(), args.set)
    loop = station_loop(st)
    op = model_operating_point(loop)
    bed = loop.testbed
    assert bed is not None
    dt, m, d = loop.dt, loop.m, loop.d
    g = loop_gain(op.c_s, dt, m)
    print(f"station {st.name}: r = {bed['r']} m, W = {bed['W']} N, omega = {loop.omega} deg/s "
          f"(r omega = {op.r_omega:.4e} m/s), F_D = {loop.F_D} N, F_vir = {loop.F_vir} N, m = {m} kg, "
          f"dt = {dt} s, d = {d}")
    print(f"steady slip where DP = F_D + F_vir: s = {op.slip:.4f}; steady velocity r omega (1 - s) = "
          f"{op.v:.4e} m/s")
    print(f"soil slope dDP/ds = {op.slope:.1f} N; velocity stiffness c_s = {op.c_s:.0f} N s/m; "
          f"loop gain g = c_s dt / m = {g:.2f}")
    paper = poles("paper", g, d)
    rho_p = max(abs(paper))
    print(f"paper form (Eq. 3):     poles {', '.join(f'{z.real:.4f}' for z in paper)}; spectral radius {rho_p:.4f} -> "
          f"{'stable' if rho_p < 1 else 'UNSTABLE'}; stable only for g < 2 (1 - d) = {2 * (1 - d):.4f}")
    z = poles("effective_mass", g, d)[0].real
    rng = stable_range("effective_mass", g, d)
    crit = critical("effective_mass", g, d)
    print(f"effective-mass form:    pole {z:.4f} -> {'stable' if abs(z) < 1 else 'UNSTABLE'}; "
          f"stable for d > {rng.lo:.4f}; deadbeat at d = {crit.value:.4f}; time constant "
          f"{(dt / -math.log(abs(z))) if 0 < abs(z) < 1 else float('nan'):.2f} s")


if __name__ == "__main__":
    main()

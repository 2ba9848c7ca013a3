"""Numbers of the paper's loop on the simulated Toyoura sand, from the station's own model.

Prints, for a station (default stations/sim-exp1-hils.yaml): the steady slip where the
drawbar pull equals F_D (+ F_vir), the steady velocity, the soil's slope dDP/ds there,
its velocity stiffness c_s = (dDP/ds) / (r omega), the loop gain g = c_s dt / m, and for
both damping forms of the dynamics block the closed-loop poles and the stability range
of d (one scan of delay, lags neglected; see docs/physics.md):

    paper:           z^2 - (1 - d - g) z - d = 0       stable iff 0 < g < 2 (1 - d)
    effective_mass:  z = 1 - (1 - d) g                 stable iff d > 1 - 2/g; deadbeat at d = 1 - 1/g

    python examples/loop_numbers.py [STATION.yaml] [--set KEY=VALUE ...]
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hilsplc.plugins import load_registry  # noqa: E402
from hilsplc.sim.soil import SlipCurve, SoilParams, WheelGeometry  # noqa: E402
from hilsplc.station import load_station  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("station", nargs="?", default=str(Path(__file__).resolve().parent.parent /
                                                      "stations/sim-exp1-hils.yaml"))
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args()
    st = load_station(args.station, load_registry(), args.set)
    bed = next(d for d in st.devices if d.type.name == "sim.testbed").params
    dyn = next(b for b in st.blocks if b.type.name == "hils.dynamics").params
    cmd = next(b for b in st.blocks if b.type.name == "hils.wheel_command").params
    loads = [b.params["F_vir"] for b in st.blocks if b.type.name == "hils.constant_load"]
    f_vir = loads[0] if loads else 0.0
    soil = SoilParams(c=bed["c"], phi_deg=bed["phi"], n=bed["n"], k_c=bed["k_c"], k_phi=bed["k_phi"],
                      rho=bed["rho"], K=bed["K"], a0=bed["a0"], a1=bed["a1"], kappa=tuple(bed["kappa"]))
    curve = SlipCurve.build(WheelGeometry(bed["r"], bed["b"]), soil, bed["W"])
    dt, m, d, f_d = st.scan.period, dyn["m"], dyn["d"], dyn["F_D"]
    r_omega = bed["r"] * math.radians(cmd["omega"])
    s_ss = curve.slip_at(f_d + f_vir)
    slope = curve.slope(s_ss)
    c_s = slope / r_omega
    g = c_s * dt / m
    print(f"station {st.name}: r = {bed['r']} m, W = {bed['W']} N, omega = {cmd['omega']} deg/s "
          f"(r omega = {r_omega:.4e} m/s), F_D = {f_d} N, F_vir = {f_vir} N, m = {m} kg, dt = {dt} s, d = {d}")
    print(f"steady slip where DP = F_D + F_vir: s = {s_ss:.4f}; steady velocity r omega (1 - s) = "
          f"{r_omega * (1 - s_ss):.4e} m/s")
    print(f"soil slope dDP/ds = {slope:.1f} N; velocity stiffness c_s = {c_s:.0f} N s/m; loop gain g = c_s dt / m = {g:.2f}")
    paper = np.roots([1.0, -(1 - d - g), -d])
    rho_p = max(abs(paper))
    print(f"paper form (Eq. 3):     poles {', '.join(f'{z:.4f}' for z in paper)}; spectral radius {rho_p:.4f} -> "
          f"{'stable' if rho_p < 1 else 'UNSTABLE'}; stable only for g < 2 (1 - d) = {2 * (1 - d):.4f}")
    z = 1 - (1 - d) * g
    print(f"effective-mass form:    pole {z:.4f} -> {'stable' if abs(z) < 1 else 'UNSTABLE'}; "
          f"stable for d > {1 - 2 / g:.4f}; deadbeat at d = {1 - 1 / g:.4f}; time constant "
          f"{(dt / -math.log(abs(z))) if 0 < abs(z) < 1 else float('nan'):.2f} s")


if __name__ == "__main__":
    main()

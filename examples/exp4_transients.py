"""Experiment 4's transients: which testbed dynamics give the paper's overshoot that falls as d rises.

Runs the Exp. 4 HILS stations (``stations/sim-exp4-hils-w5.yaml`` and ``-w15.yaml``) for every d
of the paper (0.990 ... 0.998) under candidate settings of the simulated testbed (``--set``
overrides, so every candidate is an option a station can set), and prints for each run the
overshoot of the HILS velocity, ``(max v - v_ss) / v_ss`` with ``v_ss`` the mean of the last
12 s, next to what ``hilsplc stability``'s linear model with the lags predicts for the same
station: the overshoot of the linearised loop (``hilsplc.analysis.lags.lag_matrix``, the
testbed's servo and force lags in its sub-steps) started from rest. The force sensor's noise
is set to 0 in every candidate (``devices.force.noise=0``) so that the overshoot is the
dynamics' own (the shipped 0.05 N adds peaks of about 0.1 % of ``v_ss``: the first row).

    python examples/exp4_transients.py [--duration 60] [--markdown]

Then, for the same candidates, Experiment 1's Table 2 rows of the HILS (``sim-exp1-hils`` against
``sim-exp1-actual`` under the same settings, the sensor noise as shipped): a candidate that gives
Exp. 4's overshoot must not lose Exp. 1's large force at t = dt (the paper: 25.02 N).

``--markdown`` prints the tables of ``docs/experiments-physics.md``. Deterministic (virtual
clock, seeded stations): the same checkout prints the same numbers.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from _experiments import ROOT, arguments, run_recorded

from hilsplc.analysis.compare import compare
from hilsplc.analysis.lags import lag_matrix, overshoot_from_rest
from hilsplc.analysis.linear import loop_gain
from hilsplc.analysis.loop import station_lags, station_loop
from hilsplc.analysis.operating_point import model_operating_point
from hilsplc.station.registry import load_registry
from hilsplc.station.spec import Station, load_station

DS = ("0.990", "0.992", "0.994", "0.996", "0.998")
QUIET = ["devices.force.noise=0"]
CANDIDATES: tuple[tuple[str, list[str]], ...] = (
    ("shipped, sensor noise 0.05 N", []),
    ("shipped (force_lag 0.05 s, tau_servo 0.05 s)", QUIET),
    ("force_lag 0.5 s", QUIET + ["devices.testbed.force_lag=0.5"]),
    ("force_lag 1 s", QUIET + ["devices.testbed.force_lag=1"]),
    ("force_lag 2 s", QUIET + ["devices.testbed.force_lag=2"]),
    ("tau_servo 0.5 s", QUIET + ["devices.testbed.tau_servo=0.5"]),
    ("tau_servo 1 s", QUIET + ["devices.testbed.tau_servo=1"]),
)


def overshoot_of_run(station: Station, duration: float, out: Path) -> tuple[float, float]:
    """``(overshoot [-], v_ss [m/s])`` of one run of ``station`` recorded into ``out``."""
    _, run = run_recorded(station, duration, out)
    t, v = run.t, run.signal("v")
    v_ss = float(np.mean(v[t > t[-1] - 12.0]))
    return (float(np.max(v)) - v_ss) / v_ss, v_ss


def overshoot_of_model(station: Station, scans: int) -> float:
    """Overshoot [-] of the linearised loop with the lags (the stability tool's model) from rest."""
    loop = station_loop(station)
    op = model_operating_point(loop)
    lags = station_lags(loop)
    tau_servo, tau_force, substep = (0.0, 0.0, None) if lags is None else (lags.tau_servo, lags.tau_force,
                                                                           lags.substep)
    M = lag_matrix(loop.form, loop_gain(op.c_s, loop.dt, loop.m), loop.d, 0.0, loop.dt, tau_servo, tau_force,
                   substep)
    return overshoot_from_rest(M, scans)


def table2(reg: object, sets: list[str], duration: float, out: Path) -> tuple[float, float, float]:
    """Exp. 1 under the candidate ``sets``: ``(v_hils [m/s], error [-], F_hat at t = dt [N])``."""
    runs = [run_recorded(load_station(ROOT / f"stations/{name}.yaml", reg, sets), duration, out / name)[1]
            for name in ("sim-exp1-hils", "sim-exp1-actual")]
    c = compare(*runs)
    return c.v_hils, c.relative_error, c.f_max_hils


def main() -> None:
    args = arguments(__doc__)
    reg = load_registry()
    tmp = Path(tempfile.mkdtemp(prefix="exp4-transients-"))
    k = 0
    if args.markdown:
        print("| testbed setting | omega | overshoot, run: d = " + " / ".join(DS) + " | linear model with the lags |")
        print("|---|---|---|---|")
    for label, sets in CANDIDATES:
        for w in ("5", "15"):
            path = ROOT / f"stations/sim-exp4-hils-w{w}.yaml"
            runs, model = [], []
            for d in DS:
                st = load_station(path, reg, sets + [f"blocks.dynamics.d={d}"])
                k += 1
                os_run, v_ss = overshoot_of_run(st, args.duration, tmp / f"run{k}")
                runs.append(os_run)
                model.append(overshoot_of_model(st, int(round(args.duration / st.scan.period))))
            text_run = " / ".join(f"{100 * max(x, 0.0):.2f}" for x in runs)
            text_model = " / ".join(f"{100 * x:.2f}" for x in model)
            if args.markdown:
                print(f"| {label} | {w} deg/s | {text_run} % | {text_model} % |")
            else:
                print(f"{label:46s} {w:>2s} deg/s  run [%]: {text_run:40s} model [%]: {text_model}"
                      f"   v_ss {v_ss:.4e} m/s", flush=True)
    print()
    if args.markdown:
        print("| testbed setting | Exp. 1 HILS steady velocity | average relative error | F_hat at t = dt |")
        print("|---|---|---|---|")
    for label, sets in CANDIDATES[1:]:
        k += 1
        v, err, f = table2(reg, [x for x in sets if x not in QUIET], args.duration, tmp / f"exp1-{k}")
        if args.markdown:
            print(f"| {label} | {v:.3e} m/s | {100 * err:.2f} % | {f:.2f} N |")
        else:
            print(f"Exp. 1, {label:46s} v_hils {v:.3e} m/s  error {100 * err:.2f} %  F_hat(t = dt) {f:.2f} N",
                  flush=True)


if __name__ == "__main__":
    main()

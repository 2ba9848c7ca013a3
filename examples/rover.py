"""Rover-level HILS: run the rover stations, print the numbers of docs/rover.md and draw its figures.

    python examples/rover.py [--out runs/rover] [--figures docs/rover]

Runs (virtual clock) ``sim-rover-4wd-flat`` with ``h_cg = 0`` against ``sim-rover-4wd-flat-virtual``
(one wheel on the simulated testbed against every wheel virtual), ``sim-rover-4wd-flat`` as shipped
(the fixed rig load's mismatch), ``sim-rover-4wd-slope`` (the 0-20 deg ramp with the load actuator)
and ``sim-rover-6wd-bar``; finds the all-virtual rover's gradeability by bisection over runs on
constant slopes and compares it with :func:`hilsplc.sim.loaded_soil.gradeability`. Prints every
number docs/rover.md quotes and writes the figures (small PNGs) into ``--figures``.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
from _experiments import ROOT, run_recorded

from hilsplc.analysis.experiments import rover_figures as rf
from hilsplc.analysis.runs import Run
from hilsplc.sim.loaded_soil import gradeability, velocity_stiffness
from hilsplc.sim.soil import SoilParams, WheelGeometry
from hilsplc.station.registry import load_registry
from hilsplc.station.spec import load_station

M4 = 24.4732  # the 4-wheel stations' mass [kg]


def run(reg: object, name: str, out: Path, overrides: list[str] | None = None, label: str = "") -> Run:
    st = load_station(ROOT / "stations" / f"{name}.yaml", reg, overrides or [])  # type: ignore[arg-type]
    _, rec = run_recorded(st, st.scan.duration, out / (label or name))
    return rec


def steady(r: Run, signal: str = "v", window: float = 5.0) -> float:
    return float(np.mean(r.signal(signal)[r.t > r.t[-1] - window]))


def climbs(reg: object, out: Path, deg: float) -> bool:
    sets = ["blocks.body.terrain_x=[0]", f"blocks.body.terrain_slope=[{deg}]", "blocks.load.F_vir=0",
            "scan.duration=40"]
    return steady(run(reg, "sim-rover-4wd-flat-virtual", out, sets, label=f"grade-{deg:.4f}")) > 0.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "rover", help="where the runs are recorded")
    ap.add_argument("--figures", type=Path, default=ROOT / "docs" / "rover", help="where the PNGs go")
    args = ap.parse_args()
    reg, out, fig = load_registry(), args.out, args.figures

    hils = run(reg, "sim-rover-4wd-flat", out, ["blocks.body.h_cg=0"], label="flat-hcg0")
    virtual = run(reg, "sim-rover-4wd-flat-virtual", out)
    v_ss = steady(virtual)
    dv = np.abs(hils.signal("v") - virtual.signal("v"))
    print("flat sand, wheel 1 on the testbed vs all four virtual (h_cg = 0):")
    print(f"  steady v: {steady(hils):.5e} m/s (testbed) vs {v_ss:.5e} m/s (virtual), "
          f"difference {abs(steady(hils) - v_ss) / v_ss * 100:.2g} %")
    print(f"  transient: largest |v - v_virtual| {dv.max():.3e} m/s = {dv.max() / v_ss * 100:.2f} % of the "
          f"steady v, at t = {hils.t[int(np.argmax(dv))]:.1f} s")

    flat = run(reg, "sim-rover-4wd-flat", out)
    mean, largest = rf.load_mismatch(flat) or (math.nan, math.nan)
    print(f"flat sand, h_cg = 0.1 m, the rig's load fixed at 60 N: W_err mean {mean:.2f} N, max |W_err| "
          f"{largest:.2f} N; steady W_1 {steady(flat, 'W_1'):.2f} N, W_3 {steady(flat, 'W_3'):.2f} N")

    direct = gradeability(WheelGeometry(0.10, 0.10), SoilParams(), M4, 4)
    lo, hi = math.floor(direct) - 1.0, math.floor(direct) + 2.0
    if not (climbs(reg, out, lo) and not climbs(reg, out, hi)):
        raise SystemExit(f"gradeability: the bracket {lo}..{hi} deg does not hold the limit")
    while hi - lo > 0.01:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if climbs(reg, out, mid) else (lo, mid)
    print(f"gradeability of the 4-wheel rover (h_cg = 0): {0.5 * (lo + hi):.2f} deg from runs (to 0.01 deg), "
          f"{direct:.2f} deg from the soil model")

    slope = run(reg, "sim-rover-4wd-slope", out)
    at20 = {"implicit": float(np.interp(20.0, slope.t, slope.signal("v")))}
    for d in (0.994, 0.95, 0.8):
        em = run(reg, "sim-rover-4wd-slope", out, ["blocks.body.form=effective_mass", f"blocks.body.d={d}"],
                 label=f"slope-effective-mass-{d}")
        at20[f"effective_mass d = {d}"] = float(np.interp(20.0, em.t, em.signal("v")))
    print("0-20 deg ramp, v at t = 20 s: " + ", ".join(f"{k} {v:.4f} m/s" for k, v in at20.items()))
    geom, soil = WheelGeometry(0.10, 0.10), SoilParams()
    for name, n, deg, pull in (("sim-rover-4wd-flat", 4, 10.0, 4.33), ("sim-rover-4wd-slope (flat)", 4, 60.0, 0.0),
                               ("sim-rover-4wd-slope (20 deg)", 4, 60.0, 60.0 * math.sin(math.radians(20.0))),
                               ("sim-rover-6wd-bar", 6, 30.0, 0.0)):
        s, c = velocity_stiffness(geom, soil, 60.0, 0.10 * math.radians(deg), pull)
        print(f"c_v of {name}: {n} x dDP/ds / (r omega) at s = {s:.3f}: {n * c:.0f} N s/m")
    late = slope.t > 10.0
    print(f"0-20 deg ramp: x_rover {slope.signal('x_rover')[-1]:.2f} m after {slope.t[-1] + 0.1:.0f} s, final v "
          f"{slope.signal('v')[-1]:.4f} m/s, pitch {math.degrees(slope.signal('theta')[-1]):.1f} deg; W_cmd "
          f"{slope.signal('W_cmd').min():.1f}..{slope.signal('W_cmd').max():.1f} N; |F_hat - DP_model| after "
          f"10 s max {np.max(np.abs(slope.signal('F_hat') - slope.signal('DP_model'))[late]):.3f} N")

    learn = run(reg, "sim-rover-4wd-learn", out, ["scan.duration=70"])
    info = json.loads((out / "sim-rover-4wd-learn" / "summary.json").read_text())["blocks"]["wheels"]["soil_learning"]
    by60 = [u for u in info["updates"] if u["t"] <= 60.0][-1]
    virtual = run(reg, "sim-rover-4wd-learn", out, [
        "scan.duration=70", "blocks.body.hardware_wheel=null", "blocks.wheels.wheels=[1, 2, 3, 4]",
        "blocks.wheels.model_wheel=null", "blocks.wheels.learn=[]",
        "blocks.wheels.soils={sand: {K: 0.03679, k_phi: 159.51}}"], label="learn-all-virtual")
    w = (learn.t >= 55.0) & (learn.t < 60.0)
    late = learn.t >= 60.0
    dv = float(np.max(np.abs(learn.signal("v")[late] - virtual.signal("v")[late]) / virtual.signal("v")[late]))
    print(f"learning the soil (true K 0.03679 m, k_phi 159.51): first refit at {info['updates'][0]['t']:g} s; at "
          f"{by60['t']:g} s K {by60['values']['K']:.5f} m (+-{by60['stderr']['K']:.1e}), k_phi "
          f"{by60['values']['k_phi']:.2f} (+-{by60['stderr']['k_phi']:.2f}), from {by60['samples']} samples; "
          f"F_hat {learn.signal('F_hat')[w].mean():.3f} N against DP_model {learn.signal('DP_model')[w].mean():.3f} N "
          f"over 55..60 s; v against the all-virtual rover on the true soil after 60 s: largest difference "
          f"{100 * dv:.3f} %")

    bar = run(reg, "sim-rover-6wd-bar", out)
    first = {i: float(bar.t[np.argmax(bar.signal(f"F_obs_{i}") > 0.0)]) for i in (4, 5, 6)}
    v_before = float(np.mean(bar.signal("v")[(bar.t > first[4] - 5.0) & (bar.t < first[4])]))
    v_between = float(np.mean(bar.signal("v")[(bar.t >= first[4]) & (bar.t < first[6])]))
    print(f"6-wheel bar: v before the bar {v_before:.4f} m/s; the right side's front, middle and rear wheels "
          f"meet it at {first[4]:.1f}, {first[5]:.1f}, {first[6]:.1f} s: front to rear {first[6] - first[4]:.1f} s, "
          f"wheelbase / v = {0.6 / v_before:.1f} s; mean v between the front's and the rear's contact "
          f"{v_between:.4f} m/s ({'faster' if v_between > v_before else 'slower'} than before the bar)")
    peak = float(np.max(bar.signal("F_hat")))
    print(f"  rig wheel's peak F_hat {peak:.1f} N against the model's {float(np.max(bar.signal('DP_model'))):.1f} N "
          f"(the model has no bar)")

    written = [
        rf.plot_velocity({"wheel 1 on the testbed": hils, "every wheel virtual": virtual}, fig / "flat-velocity.png"),
        rf.plot_velocity({"0-20 deg ramp": slope, "6 wheels, bar": bar}, fig / "velocity.png"),
        rf.plot_wheels(slope, fig / "slope-wheels.png"),
        rf.plot_wheels(bar, fig / "bar-wheels.png"),
        rf.plot_loads(slope, fig / "slope-loads.png"),
        rf.plot_loads(bar, fig / "bar-loads.png"),
        rf.plot_hardware_force(bar, fig / "bar-hardware-force.png"),
        rf.plot_hardware_force(flat, fig / "flat-hardware-force.png"),
    ]
    print("figures:", ", ".join(str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(p) for p in written))


if __name__ == "__main__":
    main()

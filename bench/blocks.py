"""The cost per scan of each built-in block (target < 5 us each; < 20 us for the adaptive damper;
< 50 us for a six-wheel rover with five virtual wheels, both rover blocks together).

Every block type registered by hilsplc's own ``blocks`` entry point is built with the
example parameters below (defaults otherwise), bound to a process image whose input
signals change every call, and its ``update(t)`` timed over ``--calls`` calls, best of
``--repeat`` (the minimum is the cost; noise only adds). The dynamics block is timed once
per damping form.

The rover case (``rover: 6 wheels, 5 virtual``) runs ``rover.virtual_wheels`` and
``rover.body`` of a rocker-bogie rover over a bar on one process image, the physics moving
as in a run (the rig's wheel a constant 5 N), times ``--calls`` scans one by one and prints the
p50 and p99 of the best of ``--repeat`` such runs (the one with the lowest p99: on a shared
machine a preempted scan is the neighbours' cost, not the blocks').

    python bench/blocks.py [--calls 100000] [--repeat 5]
"""
from __future__ import annotations

import argparse
import statistics
import time

from _common import machine

from hilsplc.contract.clock import RealtimeClock, VirtualClock
from hilsplc.station.assembly import build
from hilsplc.station.registry import load_registry
from hilsplc.station.spec import parse_station
from hilsplc.testing import standalone

# Parameters for types whose defaults are not enough (required parameters), or that
# select the interesting path. Keys: block type, or "type:label" for variants.
EXAMPLES: dict[str, dict] = {
    "hils.wheel_command": {"omega": 10.0},
    "hils.wheel_profile": {"omega": 10.0, "ramp": 1.0, "brake": 500.0},
    "hils.carriage_profile": {"v": 0.01, "ramp": 1.0},
    "hils.load": {"F": 9.8},
    "hils.load:table over position": {"profile": "table", "over": "position",
                                      "points": [[0.01 * k, 0.5 * k] for k in range(50)]},
    "hils.spring_load": {"F": 9.8, "travel": 1.0},
    "hils.disturbance": {"shape": "sine", "amplitude": 1.0, "frequency": 0.5},
    "hils.disturbance:noise": {"shape": "noise", "std": 1.0, "cutoff": 2.0, "order": 2},
    "hils.disturbance:impulse": {"shape": "impulse", "area": 1.0, "at": 0.5},
    "hils.obstacle": {"x0": 1.05, "r": 0.10, "W": 60.0, "mu": 0.8},  # x ~ 1 m: the wheel is on the edge
    "hils.limit": {"signal": "v", "unit": "m/s", "min": -0.05, "max": 0.05, "rate": 0.1},
    "hils.divergence_guard": {"max_abs": 10.0, "amplitude": 0.05},
    "rover.body": {"M": 36.7, "wheel_x": [0.3, 0.0, -0.3, 0.3, 0.0, -0.3], "form": "effective_mass",
                   "suspension": "rocker_bogie", "bogie_x": [-0.15, -0.15], "h_cg": 0.15},
    "rover.virtual_wheels": {"wheels": [2, 3, 4, 5, 6]},  # inputs near 1: loads below the grid (the cheap path)
    "hils.mean": {"signal": "F_raw", "unit": "N", "output": "F_mean", "window": 0.1},
    "hils.lowpass": {"signal": "F_raw", "unit": "N", "output": "F_lp", "f_c": 5.0},
    "hils.hold": {"signal": "F_raw", "unit": "N", "output": "F_held"},
}
LIMITS = {"default": 5.0, "hils.dynamics:adaptive": 20.0, "rover.body": 50.0, "rover.virtual_wheels": 50.0,
          "rover: 6 wheels, 5 virtual (p99)": 50.0}

ROVER = """
station: {name: bench-rover}
scan: {period: 1 ms}
blocks:
  command: {type: hils.wheel_command, omega: 30 deg/s}
  rig: {type: hils.constant_load, F_vir: 5 N, signals: {F_vir: F_hat}}
  wheels: {type: rover.virtual_wheels, wheels: [2, 3, 4, 5, 6], bar_x0: 0.32 m, model_wheel: 1,
          model_omega: omega_cmd}
  body: {type: rover.body, M: 36.7 kg, I_pitch: 2.0, h_cg: 0.15 m, wheel_x: [0.3, 0.0, -0.3, 0.3, 0.0, -0.3],
         suspension: rocker_bogie, bogie_x: [-0.15, -0.15], terrain_x: [0.0, 2.0], terrain_slope: [0, 10],
         form: effective_mass, hardware_wheel: 1, W_fixed: 60 N}
"""


LEARN = ROVER.replace("model_omega: omega_cmd}", "model_omega: omega_cmd, learn: [K, k_phi], learn_every: 1 s,\n"
                                                  "          learn_sinkage: h_model}")
"""The rover with its virtual wheels learning the soil from the rig's wheel (a refit every second, in the worker
thread: the real-time clock's way)."""


def time_rover(reg, calls: int, text: str = ROVER, clock: object | None = None) -> tuple[float, float]:
    """(p50, p99) [s] of one scan of the rover's two blocks (module docstring), timed scan by scan."""
    assembly = build(parse_station(text, reg, source="bench-rover"), clock or VirtualClock())
    blocks = [b for b in assembly.blocks if b.name in ("command", "rig")]
    rover = [b for b in assembly.blocks if b.name in ("wheels", "body")]
    for b in assembly.blocks:
        b.reset()
    period = 1e-3
    costs = [0.0] * calls
    clock = time.perf_counter
    for k in range(calls):
        t = k * period
        for b in blocks:
            b.update(t)
        t0 = clock()
        for b in rover:
            b.update(t)
        costs[k] = clock() - t0
    costs.sort()
    return statistics.median(costs), costs[int(0.99 * (calls - 1))]


def variants(reg):
    for name, info in sorted(reg.blocks.items()):
        if info.plugin.name != "blocks":
            continue
        if name == "hils.dynamics":
            forms = next(p.choices for p in info.cls.PARAMS if p.name == "form")
            for form in forms:
                yield f"{name}:{form}", info.cls, {**EXAMPLES.get(f"{name}:{form}", {}), "form": form}
        else:
            extra = [k for k in EXAMPLES if k.startswith(name + ":")]
            yield name, info.cls, EXAMPLES.get(name, {})
            for key in extra:
                yield key, info.cls, EXAMPLES[key]


def time_block(cls, params: dict, calls: int, repeat: int, period: float = 0.01) -> float:
    blk, image, slot = standalone(cls, period, seed=1, **params)
    ports = blk.ports()
    reads = [slot[n] for n in ports.reads]
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for k in range(calls):
            t = k * period
            for i in reads:  # inputs move a little every scan (as a rig's would)
                image[i] = 1.0 + 1e-3 * (k % 7)
            blk.update(t)
        el = (time.perf_counter() - t0) / calls
        best = min(best, el)
    # subtract the cost of the harness itself (the loop and the input writes)
    t0 = time.perf_counter()
    for k in range(calls):
        t = k * period
        for i in reads:
            image[i] = 1.0 + 1e-3 * (k % 7)
    harness = (time.perf_counter() - t0) / calls
    return max(0.0, best - harness)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--calls", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    reg = load_registry()
    print(f"# cost of update() per scan, best of {args.repeat} x {args.calls:,} calls ({machine()})")
    print(f"{'block':40s} {'us/scan':>8s} {'target':>7s}")
    failed = []
    for label, cls, params in variants(reg):
        try:
            cost = time_block(cls, params, args.calls, args.repeat) * 1e6
        except Exception as exc:  # a block this bench cannot build: say so, do not hide it
            print(f"{label:40s} {'error':>8s}  {type(exc).__name__}: {exc}")
            failed.append(label)
            continue
        limit = LIMITS.get(label, LIMITS["default"])
        ok = cost < limit
        if not ok:
            failed.append(label)
        print(f"{label:40s} {cost:8.2f} {'< ' + format(limit, 'g'):>7s}{'' if ok else '  ABOVE TARGET'}")
    p50, p99 = (x * 1e6 for x in min((time_rover(reg, args.calls) for _ in range(args.repeat)),
                                     key=lambda pair: pair[1]))
    label = "rover: 6 wheels, 5 virtual (p99)"
    ok = p99 < LIMITS[label]
    if not ok:
        failed.append(label)
    print(f"{'rover: 6 wheels, 5 virtual (p50)':40s} {p50:8.2f}")
    print(f"{label:40s} {p99:8.2f} {'< 50':>7s}{'' if ok else '  ABOVE TARGET'}")
    base = p99
    _, p99 = (x * 1e6 for x in min((time_rover(reg, args.calls, LEARN, RealtimeClock())
                                     for _ in range(args.repeat)), key=lambda pair: pair[1]))
    label = "rover learning: p99 added by learn"
    ok = p99 - base < 20.0
    if not ok:
        failed.append(label)
    print(f"{'rover: 6 wheels, 5 virtual, learning (p99)':40s} {p99:8.2f}")
    print(f"{label:40s} {p99 - base:8.2f} {'< 20':>7s}{'' if ok else '  ABOVE TARGET'}")
    print("result:", "PASS" if not failed else f"ABOVE TARGET or not measured: {', '.join(failed)}")


if __name__ == "__main__":
    main()

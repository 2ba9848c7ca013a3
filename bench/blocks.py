"""The cost per scan of each built-in block (target < 5 us each; < 20 us for the adaptive damper).

Every block type registered by hilsplc's own ``blocks`` entry point is built with the
example parameters below (defaults otherwise), bound to a process image whose input
signals change every call, and its ``update(t)`` timed over ``--calls`` calls, best of
``--repeat`` (the minimum is the cost; noise only adds). The dynamics block is timed once
per damping form.

    python bench/blocks.py [--calls 100000] [--repeat 5]
"""
from __future__ import annotations

import argparse
import time

from _common import machine

from hilsplc.plugins import load_registry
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
}
LIMITS = {"default": 5.0, "hils.dynamics:adaptive": 20.0}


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
    print("result:", "PASS" if not failed else f"ABOVE TARGET or not measured: {', '.join(failed)}")


if __name__ == "__main__":
    main()

"""Wall time of the paper's experiments run as sweeps (targets: Exp. 4 < 1 s, 1,000 points < 20 s on 2 cores).

Two measurements, each the median of ``--repeat`` (3) runs, each in a fresh Python process
(``python -c``: the time counted starts after the imports, as in a script that sweeps):

* **Experiment 4, whole**: for each wheel speed (5 and 15 deg/s) the actual run
  (``stations/sim-exp4-actual-w<w>.yaml``, :func:`hilsplc.analysis.batch.run_station`) and a
  sweep of ``stations/sim-exp4-hils-w<w>.yaml`` over d = 0.990, 0.992, ..., 0.998 against it
  (:func:`hilsplc.analysis.sweep.sweep` with ``against``), 120 s each: 2 actual + 10 HILS runs
  (the actual run does not depend on d, so it runs once per speed), ``--jobs`` workers;
* **1,000 points**: ``sim-exp4-hils-w15`` over d = 0.950 ... 0.999 (50 values) x omega = 5 ... 24 deg/s
  (20 values), 120 s each, ``--jobs`` workers (default 2: the cores of this machine); also through
  the command line (``hilsplc sweep``: interpreter start, the validation of every combination, the runs).

    python bench/experiments.py [--repeat 3] [--jobs 2] [--points 1000]
    python bench/experiments.py --phases   # where the time of one point goes, in this process

``--phases`` runs 20 points of the grid one after the other in this process (after 3 to warm up)
and prints the median of each phase of a point, and what the runs no longer do per point: a full
``gc.collect()``, loading the plugin registry, parsing the station's YAML, reading ``scan.csv`` back.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

from _common import ROOT, machine, median

EXP4_TARGET = 1.0
SWEEP_TARGET = 20.0

EXP4 = """
import json, sys, tempfile, time
from pathlib import Path
from hilsplc.analysis.batch import run_station
from hilsplc.analysis.sweep import Axis, sweep
root, jobs = Path(sys.argv[1]), int(sys.argv[2])
d_values = ("0.990", "0.992", "0.994", "0.996", "0.998")
with tempfile.TemporaryDirectory() as tmp:
    t0 = time.perf_counter()
    rows = []
    for w in (5, 15):
        actual = Path(tmp) / f"actual-w{w}"
        run_station(str(root / f"stations/sim-exp4-actual-w{w}.yaml"), (), 120.0, actual)
        rows += sweep(str(root / f"stations/sim-exp4-hils-w{w}.yaml"), [Axis("blocks.dynamics.d", d_values)],
                      duration=120.0, out=Path(tmp) / f"hils-w{w}", against=str(actual), jobs=jobs)
    wall = time.perf_counter() - t0
    print(json.dumps({"wall": wall, "runs": len(rows) + 2, "ended": sorted({r["ended"] for r in rows})}))
"""

GRID = """
import json, sys, tempfile, time
from pathlib import Path
from hilsplc.analysis.sweep import Axis, sweep
root, jobs, points = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
n_d = min(50, points)
d = tuple(f"{0.950 + k * 0.001:.3f}" for k in range(n_d))
omega = tuple(f"{5 + k} deg/s" for k in range(max(1, points // n_d)))
with tempfile.TemporaryDirectory() as tmp:
    t0 = time.perf_counter()
    rows = sweep(str(root / "stations/sim-exp4-hils-w15.yaml"),
                 [Axis("blocks.dynamics.d", d), Axis("blocks.command.omega", omega)],
                 duration=120.0, out=Path(tmp) / "grid", jobs=jobs)
    wall = time.perf_counter() - t0
    print(json.dumps({"wall": wall, "runs": len(rows), "ended": sorted({r["ended"] for r in rows})}))
"""


def _cpu() -> float:
    """CPU seconds (user + system) of the finished child processes (and theirs, once reaped)."""
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def in_fresh_process(code: str, *args: str) -> dict:
    cpu = _cpu()
    r = subprocess.run([sys.executable, "-c", code, str(ROOT), *args], capture_output=True, text=True, check=True)
    result = json.loads(r.stdout.strip().splitlines()[-1])
    result["cpu"] = _cpu() - cpu  # the whole process tree, imports included
    return result


def cli_grid(jobs: int, points: int) -> float:
    n_d = min(50, points)
    n_w = max(1, points // n_d)
    d = ",".join(f"{0.950 + k * 0.001:.3f}" for k in range(n_d))
    omega = ",".join(f"{5 + k} deg/s" for k in range(n_w))
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "hilsplc", "sweep", str(ROOT / "stations/sim-exp4-hils-w15.yaml"),
               "--vary", f"blocks.dynamics.d={d}", "--vary", f"blocks.command.omega={omega}",
               "--duration", "120", "--out", os.path.join(tmp, "grid"), "--jobs", str(jobs)]
        t0 = time.perf_counter()
        subprocess.run(cmd, capture_output=True, check=True)
        return time.perf_counter() - t0


def phases() -> None:
    """The median time of each phase of one 120 s point (see the module docstring)."""
    import gc
    from pathlib import Path

    from hilsplc.analysis import batch, sweep
    from hilsplc.analysis.runs import load_run
    from hilsplc.record.recorder import Recorder
    from hilsplc.scan.executive import Executive
    from hilsplc.station import spec as station
    from hilsplc.station.registry import load_registry
    from hilsplc.station.yamlsrc import loads

    spent: dict[str, list[float]] = {}

    def timed(owner: object, name: str, label: str) -> None:
        fn = getattr(owner, name)

        def wrapper(*a: object, **k: object) -> object:
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent.setdefault(label, []).append(time.perf_counter() - t0)

        setattr(owner, name, wrapper)

    batch.warm_up()
    timed(station, "load_station", "station (parsed once, copied)")
    timed(Recorder, "open", "record: open (first summary, header)")
    timed(Executive, "_scan_loop", "scan loop (1,200 scans)")
    timed(Executive, "_shut_down", "shutdown (safe, deactivate, close)")
    timed(Executive, "_finish", "final summary and record close")
    timed(sweep, "summarise", "sweep row (metrics, in memory)")
    path = str(ROOT / "stations/sim-exp4-hils-w15.yaml")
    total = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(23):
            t0 = time.perf_counter()
            sweep._one((path, (f"blocks.dynamics.d=0.99{k % 10}",), 120.0, f"{tmp}/r{k}", None, "v"))
            total.append(time.perf_counter() - t0)
        reads = []
        for k in range(3, 13):
            t0 = time.perf_counter()
            load_run(f"{tmp}/r{k}")
            reads.append(time.perf_counter() - t0)
        read_back = median(reads)
    print(f"# one 120 s point of sim-exp4-hils-w15, median of 20 in one process ({machine()})")
    for label, xs in spent.items():
        print(f"  {label:40s} {median(xs[3:]) * 1e3:7.2f} ms")
    print(f"  {'whole point':40s} {median(total[3:]) * 1e3:7.2f} ms")
    t0 = time.perf_counter()
    gc.collect()
    collect = time.perf_counter() - t0
    t0 = time.perf_counter()
    load_registry()
    reg = time.perf_counter() - t0
    text = Path(path).read_text()
    t0 = time.perf_counter()
    loads(text, path)
    parse = time.perf_counter() - t0
    print(f"no longer per point: gc.collect() {collect * 1e3:.1f} ms, plugin registry {reg * 1e3:.1f} ms, "
          f"station YAML {parse * 1e3:.1f} ms, scan.csv read back {read_back * 1e3:.1f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--points", type=int, default=1000, help="points of the grid sweep (a multiple of 50)")
    ap.add_argument("--no-cli", action="store_true", help="skip the command-line timing of the grid")
    ap.add_argument("--phases", action="store_true", help="only: where the time of one point goes")
    args = ap.parse_args()
    if args.phases:
        phases()
        return
    print(f"# experiments as sweeps, 120 s runs, {args.jobs} workers ({machine()})")
    exp4 = [in_fresh_process(EXP4, str(args.jobs)) for _ in range(args.repeat)]
    w = [r["wall"] for r in exp4]
    print(f"Exp. 4 whole ({exp4[0]['runs']} runs: 2 actual + 2 sweeps of 5 d, ended {exp4[0]['ended']}): "
          f"median {median(w):.2f} s (min {min(w):.2f}, max {max(w):.2f}); target < {EXP4_TARGET:g} s; "
          f"CPU of the process tree (imports included) median {median([r['cpu'] for r in exp4]):.2f} s")
    grid = [in_fresh_process(GRID, str(args.jobs), str(args.points)) for _ in range(args.repeat)]
    g = [r["wall"] for r in grid]
    print(f"{grid[0]['runs']}-point sweep (d x omega, ended {grid[0]['ended']}): median {median(g):.2f} s "
          f"(min {min(g):.2f}, max {max(g):.2f}) = {median(g) / grid[0]['runs'] * 1e3:.1f} ms a point; "
          f"target < {SWEEP_TARGET:g} s; CPU median {median([r['cpu'] for r in grid]):.1f} s = "
          f"{median([r['cpu'] for r in grid]) / grid[0]['runs'] * 1e3:.1f} ms a point")
    if not args.no_cli:
        c = [cli_grid(args.jobs, args.points) for _ in range(args.repeat)]
        print(f"the same through `hilsplc sweep` (start-up, validation, runs, table): median {median(c):.2f} s "
              f"(min {min(c):.2f}, max {max(c):.2f})")
    ok = median(w) < EXP4_TARGET and median(g) < SWEEP_TARGET
    print("result:", "PASS" if ok else "BELOW TARGET")


if __name__ == "__main__":
    main()

"""Wall time of ``hilsplc experiment all`` with every figure (target: under 30 s), and of its parts.

Each repeat runs, side by side in fresh processes: the whole command (30 runs of 60 s in
parallel, the four tables, the nine figures), the command with ``--no-figures``, and the
figures alone drawn again from the first command's run directories as the command draws
them (one per worker process, matplotlib's import included). Prints the medians of
``--repeat`` (default 3) and the verdict.

    python bench/experiment_all.py [--repeat 3] [--jobs N]
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import ROOT, machine, median

TARGET = 15.0  # seconds for experiment all with every figure

FIGURES_ONLY = """
import sys, time
from pathlib import Path
t0 = time.perf_counter()
from hilsplc.analysis.experiments.catalog import EXPERIMENTS
from hilsplc.analysis.experiments.figures import draw_experiments
out = Path(sys.argv[1])
rows = {name: {r.key: {"ended": "duration"} for r in exp.runs} for name, exp in EXPERIMENTS.items()}
paths, errors = draw_experiments(list(EXPERIMENTS.values()), {name: out / name for name in EXPERIMENTS}, rows)
assert not errors, errors
print(sum(len(p) for p in paths.values()), time.perf_counter() - t0)
"""


def command(args: list[str]) -> float:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "hilsplc", *args], capture_output=True, text=True, cwd=ROOT)
    if r.returncode not in (0, 1):  # 1: a row failed the paper's bands (a verdict, not an error)
        raise SystemExit(f"hilsplc {' '.join(args)} exited {r.returncode}: {r.stderr[-2000:]}")
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--jobs", type=int, help="passed to hilsplc experiment (default: the number of CPUs)")
    args = ap.parse_args()
    jobs = ["--jobs", str(args.jobs)] if args.jobs else []
    print(f"# experiment all ({machine()})")
    whole, tables, figures = [], [], []
    count = 0
    for _ in range(args.repeat):
        tmp = Path(tempfile.mkdtemp(prefix="hilsplc-bench-exp-"))
        try:
            whole.append(command(["experiment", "all", "--out", str(tmp / "full"), *jobs]))
            tables.append(command(["experiment", "all", "--no-figures", "--out", str(tmp / "tables"), *jobs]))
            r = subprocess.run([sys.executable, "-c", FIGURES_ONLY, str(tmp / "full")], check=True,
                               capture_output=True, text=True, cwd=ROOT)
            n, seconds = r.stdout.split()
            count, _ = int(n), figures.append(float(seconds))
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    print(f"repeats: {args.repeat}")
    print(f"experiment all, every figure:  median {median(whole):.1f} s  (min {min(whole):.1f}, max {max(whole):.1f});"
          f" target < {TARGET:g} s")
    print(f"experiment all --no-figures:   median {median(tables):.1f} s")
    print(f"the {count} figures alone, from the records: median {median(figures):.1f} s")
    print(f"result: {'PASS' if median(whole) < TARGET else 'BELOW TARGET'}")


if __name__ == "__main__":
    main()

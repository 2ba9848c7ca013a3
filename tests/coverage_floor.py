"""Check the coverage that the last ``pytest --cov`` run measured: at least 90 % overall and
80 % in every module (subprocesses and the sweep's worker processes included).

    python tests/coverage_floor.py [--total 90] [--module 80]

Prints the total and the lowest modules; exits 1 naming every module under its floor.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import coverage

ROOT = Path(__file__).resolve().parent.parent


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--total", type=float, default=90.0)
    ap.add_argument("--module", type=float, default=80.0)
    args = ap.parse_args()
    cov = coverage.Coverage(data_file=str(ROOT / ".coverage"), config_file=str(ROOT / "pyproject.toml"))
    cov.load()
    data = cov.get_data()
    rows = []
    for path in sorted(data.measured_files()):
        _, statements, _, missing, _ = cov.analysis2(path)
        if statements:
            rows.append((100.0 * (len(statements) - len(missing)) / len(statements), len(statements),
                         len(missing), Path(path).resolve().relative_to(ROOT)))
    if not rows:
        print("coverage_floor: no coverage data (run pytest --cov first)", file=sys.stderr)
        return 1
    n = sum(r[1] for r in rows)
    total = 100.0 * (n - sum(r[2] for r in rows)) / n
    low = [r for r in rows if r[0] < args.module]
    print(f"coverage: {total:.1f} % of {n} statements in {len(rows)} modules (floor {args.total:g} %); "
          f"lowest: " + ", ".join(f"{p} {c:.1f} %" for c, _, _, p in sorted(rows)[:3]))
    for c, _, _, p in low:
        print(f"coverage_floor: {p}: {c:.1f} % is under the per-module floor of {args.module:g} %", file=sys.stderr)
    if total < args.total:
        print(f"coverage_floor: {total:.1f} % overall is under the floor of {args.total:g} %", file=sys.stderr)
    return 1 if low or total < args.total else 0


if __name__ == "__main__":
    sys.exit(main())

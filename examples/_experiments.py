"""What the experiment scripts of ``examples/`` share: their command line and one recorded run.

``run_recorded`` runs a loaded station on the virtual clock into a run directory and returns how
it ended and the record, as ``hilsplc run`` would (without the CLI); ``arguments`` parses the
scripts' common ``--duration`` and ``--markdown``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # run from a checkout: hence the noqa: E402 below

from hilsplc import Session  # noqa: E402
from hilsplc.analysis.compare import load_run  # noqa: E402
from hilsplc.analysis.runs import Run  # noqa: E402
from hilsplc.scan.executive import RunResult  # noqa: E402
from hilsplc.station.spec import Station  # noqa: E402


def arguments(doc: str) -> argparse.Namespace:
    """``--duration`` (station time per run, default 60 s) and ``--markdown`` (tables for the docs)."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="station time per run [s]")
    ap.add_argument("--markdown", action="store_true", help="print the tables of docs/experiments-physics.md")
    return ap.parse_args()


def run_recorded(station: Station, duration: float, out: Path) -> tuple[RunResult, Run]:
    """Run ``station`` for ``duration`` s on the virtual clock, recorded into ``out``."""
    session = Session(station, clock="virtual")
    result = session.executive(duration=duration, recorder=session.recorder(out, fsync_interval=0)).run()
    return result, load_run(out)

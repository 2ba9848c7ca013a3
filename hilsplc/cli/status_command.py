"""``hilsplc status``: a running or finished run, from its ``status.json`` and ``summary.json``."""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

from hilsplc.errors import UsageError
from hilsplc.scan.executive import EXIT_OK
from hilsplc.scan.status import read_run
from hilsplc.scan.status_text import format_status
from hilsplc.scan.stop import StopNow, StopRequest


def cmd_status(args: argparse.Namespace) -> int:
    """Print the run's status; ``--watch``: again every ``--interval`` until the run ends, or until a stop
    signal (SIGINT, SIGTERM, SIGHUP: exit 0 within :data:`POLL` seconds, even while the run is live)."""
    stop: StopRequest | None = getattr(args, "stop", None)
    if not (math.isfinite(args.interval) and args.interval > 0):
        raise UsageError(f"must be a positive number of seconds, got {args.interval}", option="--interval")
    tty = sys.stdout.isatty()
    try:
        while True:
            run = read_run(args.run_dir)
            if args.json:
                print(json.dumps(run, indent=None if args.watch else 2, default=str), flush=True)
            else:
                print(("\033[H\033[J" if args.watch and tty else "") + format_status(run), flush=True)
            if not args.watch or run.get("state") == "ended" or run.get("alive") is False:
                return EXIT_OK
            if not tty and not args.json:
                print(flush=True)
            if _stopped_while_waiting(stop, args.interval):
                return EXIT_OK
    except (KeyboardInterrupt, StopNow):
        return EXIT_OK


POLL = 0.05
"""Seconds between two looks at the stop request while ``--watch`` waits for its next refresh."""


def _stopped_while_waiting(stop: StopRequest | None, interval: float) -> bool:
    """Wait ``interval`` seconds, or less if a stop signal comes: whether one came. The stop handlers
    (:mod:`hilsplc.scan.stop`) only record a request, and ``time.sleep`` resumes after a signal, so
    the wait looks at the request every :data:`POLL` seconds."""
    end = time.monotonic() + interval
    while True:
        if stop is not None and stop.requested:
            return True
        left = end - time.monotonic()
        if left <= 0:
            return False
        time.sleep(min(POLL, left))


def add_parsers(sub: Any) -> None:
    """Add ``status`` to the subparsers ``sub`` of ``hilsplc``."""
    stt = sub.add_parser("status", help="show a running or finished run (status.json, summary.json)")
    stt.add_argument("run_dir", help="run directory, or a folder of runs (its newest run)")
    stt.add_argument("--watch", action="store_true", help="refresh until the run ends (or Ctrl-C, SIGTERM: exit 0)")
    stt.add_argument("--interval", type=float, default=1.0, metavar="S", help="--watch refresh period (default 1 s)")
    stt.add_argument("--json", action="store_true", help="print the status as JSON")
    stt.set_defaults(fn=cmd_status)

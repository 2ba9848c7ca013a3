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
from hilsplc.scan.status import format_status, read_run


def cmd_status(args: argparse.Namespace) -> int:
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
            time.sleep(args.interval)
    except KeyboardInterrupt:
        return EXIT_OK


def add_parsers(sub: Any) -> None:
    """Add ``status`` to the subparsers ``sub`` of ``hilsplc``."""
    stt = sub.add_parser("status", help="show a running or finished run (status.json, summary.json)")
    stt.add_argument("run_dir", help="run directory, or a folder of runs (its newest run)")
    stt.add_argument("--watch", action="store_true", help="refresh until the run ends (or Ctrl-C)")
    stt.add_argument("--interval", type=float, default=1.0, metavar="S", help="--watch refresh period (default 1 s)")
    stt.add_argument("--json", action="store_true", help="print the status as JSON")
    stt.set_defaults(fn=cmd_status)

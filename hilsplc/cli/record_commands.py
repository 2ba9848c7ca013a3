"""``hilsplc recover RUN_DIR``: make a run's ``scan.mcap`` readable again after its writer was killed.

See :mod:`hilsplc.record.recover`. Exit 0 when the file is complete (recovered or already
finished), 2 (one error line naming the file) when it cannot be recovered.
"""
from __future__ import annotations

import argparse
from typing import Any

from hilsplc.scan.executive import EXIT_OK


def cmd_recover(args: argparse.Namespace) -> int:
    from hilsplc.record.recover import recover_mcap

    r = recover_mcap(args.run_dir)
    if r.complete:
        print(f"{r.path}: complete (it has its footer): nothing to recover")
    else:
        tail = f"; the {r.dropped} bytes after them are in {r.path.parent / 'scan.mcap.tail'}" if r.dropped else ""
        print(f"{r.path}: recovered {r.messages} messages from the first {r.kept} bytes{tail}")
    return EXIT_OK


def add_parsers(sub: Any) -> None:
    """Add ``recover`` to the subparsers ``sub`` of ``hilsplc``."""
    rc = sub.add_parser("recover", help="make scan.mcap readable again after its writer was killed (a cgroup kill)")
    rc.add_argument("run_dir", help="run directory whose scan.mcap has no footer")
    rc.set_defaults(fn=cmd_recover)

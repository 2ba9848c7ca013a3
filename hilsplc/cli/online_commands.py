"""The online commands of ``hilsplc``: ``set``, ``force``, ``unforce`` (a running station, through its
control socket: :mod:`hilsplc.online.control`).

Exit status: 0 when every change was applied (each printed with the scan time from which it holds);
2 when one was refused (the message says why: not tunable, not in ``live.forceable``, out of bounds,
the run not scanning) or the run cannot be reached. The changes of one command are applied in order,
each at its own scan boundary; the first refusal stops the command (the changes before it hold).
"""
from __future__ import annotations

import argparse
from typing import Any

from hilsplc.cli.common import error
from hilsplc.contract.text import shown
from hilsplc.errors import UsageError
from hilsplc.online.control import request
from hilsplc.scan.executive import EXIT_INVALID, EXIT_OK


def _pairs(items: list[str], what: str) -> list[tuple[str, str]]:
    out = []
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise UsageError(f"expected {what}=VALUE, got {shown(item)}", option=what)
        out.append((key.strip(), value.strip()))
    return out


def _send(run_dir: str, msgs: list[dict[str, Any]]) -> int:
    for msg in msgs:
        reply = request(run_dir, msg)
        if not reply.get("ok"):
            error(f"{msg['op']} refused: {reply.get('error')}")
            return EXIT_INVALID
        new = reply.get("new")
        what = f"{reply.get('key')} = {new}" if msg["op"] != "unforce" else f"{reply.get('key')} unforced"
        print(f"{what} (was {reply.get('old')}), from t = {reply.get('t'):g} s (after scan {reply.get('scan')}); "
              f"source: {reply.get('source')}")
    return EXIT_OK


def cmd_set(args: argparse.Namespace) -> int:
    return _send(args.run_dir, [{"op": "set", "key": k, "value": v} for k, v in _pairs(args.assignments, "KEY")])


def cmd_force(args: argparse.Namespace) -> int:
    return _send(args.run_dir, [{"op": "force", "key": k, "value": v} for k, v in _pairs(args.assignments, "SIGNAL")])


def cmd_unforce(args: argparse.Namespace) -> int:
    return _send(args.run_dir, [{"op": "unforce", "key": s} for s in args.signals])


def add_parsers(sub: Any) -> None:
    """Add ``set``, ``force`` and ``unforce`` to the subparsers ``sub`` of ``hilsplc``."""
    s = sub.add_parser("set", help="change a tunable parameter of a running station (at the next scan boundary)")
    s.add_argument("run_dir", metavar="RUN_DIR")
    s.add_argument("assignments", nargs="+", metavar="KEY=VALUE", help="e.g. blocks.dynamics.d=0.99, or 12 N")
    s.set_defaults(fn=cmd_set)
    f = sub.add_parser("force", help="force a signal of live.forceable of a running station, every scan")
    f.add_argument("run_dir", metavar="RUN_DIR")
    f.add_argument("assignments", nargs="+", metavar="SIGNAL=VALUE")
    f.set_defaults(fn=cmd_force)
    u = sub.add_parser("unforce", help="release a forced signal of a running station")
    u.add_argument("run_dir", metavar="RUN_DIR")
    u.add_argument("signals", nargs="+", metavar="SIGNAL")
    u.set_defaults(fn=cmd_unforce)

"""``hilsplc plugins``: the device and block types and who provides them."""
from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from hilsplc.cli.common import stop_check
from hilsplc.contract.params import did_you_mean
from hilsplc.errors import UsageError
from hilsplc.scan.executive import EXIT_OK
from hilsplc.station.registry import TypeInfo, load_registry


def cmd_plugins(args: argparse.Namespace) -> int:
    reg = load_registry(interrupt=stop_check(args.stop))  # every plugin, each import bounded
    types = {**reg.devices, **reg.blocks}
    if args.type is not None:
        conflict = reg.conflict("device", args.type) or reg.conflict("block", args.type)
        if conflict is not None:
            raise UsageError(str(conflict), option="TYPE")
        if args.type not in types:
            raise UsageError(f"no device or block type {args.type!r}{did_you_mean(args.type, types)}", option="TYPE")
        types = {args.type: types[args.type]}
    infos = [t.describe() if args.params or args.type else
             {k: v for k, v in t.describe().items() if k in ("kind", "type", "distribution", "version", "summary")}
             for t in types.values()]
    if args.json:
        print(json.dumps(infos, indent=2))
    else:
        for kind in ("device", "block"):
            rows = sorted((i for i in infos if i["kind"] == kind), key=lambda i: i["type"])
            if rows:
                print(f"{kind} types:")
            for i in rows:
                print(f"  {i['type']:24s} {i['distribution'] + ' ' + i['version']:28s} {i['summary']}")
                if args.params or args.type:
                    _print_type(i, types[i["type"]])
    for broken in reg.broken:
        print(f"broken: {broken}", file=sys.stderr)
    for conflict in reg.conflicts:
        print(f"conflict: {conflict}", file=sys.stderr)
    for warning in reg.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    return EXIT_OK


def _print_type(info: dict[str, Any], t: TypeInfo) -> None:
    """The ``--params`` lines of one type: parameters, ports with units, the common keys."""
    for p in t.cls.PARAMS:
        print(f"      {p.describe()}")
    extra = " (they may depend on the parameters)" if info["ports_depend_on_params"] else ""
    for what in ("reads", "writes"):
        if info[what]:
            print(f"    {what}{extra}: " + ", ".join(f"{n} [{u}]" for n, u in info[what].items()))
    if info["ports_depend_on_params"] and not (info["reads"] or info["writes"]):
        print("    ports: set by the parameters (hilsplc check STATION prints a station's signals)")
    print("    common keys: " + ", ".join(info["common_keys"]))
    if info["kind"] == "device":
        flags = [f for f in ("simulated", "shared_resource") if info[f]]
        print(f"    safe_timeout {info['safe_timeout']:g} s" + (f"; {', '.join(flags)}" if flags else ""))


def add_parsers(sub: Any) -> None:
    """Add ``plugins`` to the subparsers ``sub`` of ``hilsplc``."""
    pl = sub.add_parser("plugins", help="list device and block types and who provides them")
    pl.add_argument("type", nargs="?", help="show this type only, with its parameters, ports and common keys")
    pl.add_argument("--params", action="store_true",
                    help="also list each type's parameters, ports with units and the common keys")
    pl.add_argument("--json", action="store_true")
    pl.set_defaults(fn=cmd_plugins)

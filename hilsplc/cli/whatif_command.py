"""``hilsplc whatif RUN_DIR``: a recorded run's station re-run closed loop on the simulated testbed.

Contract: the what-if is :func:`hilsplc.analysis.whatif.whatif` (its module docstring: what is re-run,
what is substituted for a rig's devices, the soil of ``--soil`` and ``--calibrate``, the run directory);
this module parses the command line, runs it and prints the station, how the what-if ended (its scans,
the soil it ran on, the devices substituted) and its run directory, for ``hilsplc compare``. Building the
parser imports no analysis (``hilsplc run`` never loads it). Exit status: the what-if run's (0 ended
normally, 3 a fault); 2 (a HilsError: UsageError naming the run directory, the option or the device
that cannot be substituted) when nothing was run.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from hilsplc.cli.common import command_registry
from hilsplc.errors import UsageError


def add_parsers(sub: Any) -> None:
    """Add ``whatif`` to the subparsers ``sub`` of ``hilsplc``."""
    sp = sub.add_parser("whatif", help="re-run a recorded run's station closed loop on the simulated testbed, with "
                                       "changes (where replay keeps the recorded inputs)")
    sp.add_argument("run_dir", help="the recorded run (of the simulated testbed or of a rig)")
    sp.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="override a value of the run's station (after the run's own overrides); repeatable")
    soil = sp.add_mutually_exclusive_group()
    soil.add_argument("--soil", help="run on this soil: a name of hilsplc's soils or a soil file")
    soil.add_argument("--calibrate", action="store_true",
                      help="run on the soil fitted to the record itself (its slip, load, force and sinkage)")
    sp.add_argument("--duration", type=float, metavar="S", help="station time [s] (default: the recorded run's)")
    sp.add_argument("--out", metavar="DIR", help="the what-if's run directory (default RUN_DIR/whatif-<UTC time>)")
    sp.set_defaults(fn=cmd_whatif)


def cmd_whatif(args: argparse.Namespace) -> int:
    from hilsplc.analysis.whatif import whatif

    if args.out is not None and Path(args.out).exists() and any(Path(args.out).iterdir()):
        raise UsageError(f"run directory {args.out} exists and is not empty", option="--out")
    code, out, s = whatif(Path(args.run_dir), args.set or (), Path(args.out) if args.out else None,
                          command_registry(args.stop, lazy=False), soil=args.soil, calibrate=args.calibrate,
                          duration=args.duration)
    w = s["whatif"]
    subs = "; ".join(f"{dev} -> {', '.join(new) or 'left out'}" for dev, new in w["substituted"].items())
    print(f"{s['station']}: what-if of {args.run_dir}, closed loop on the simulated testbed (soil: {w['soil']}"
          f"{'; ' + subs if subs else ''}): {s['scans']} scans, {s['duration']:g} s; "
          f"ended: {s['ended']}" + (f" ({s['reason']})" if s["reason"] else ""))
    if w["not_simulated"]:
        print("  not simulated (no block reads them): "
              + ", ".join(f"{x['signal']} ({x['device']})" for x in w["not_simulated"]))
    print(f"  record: {out}")
    return code

"""``python -m hilsplc_rig_emulator``: run the emulated rig until SIGTERM / SIGINT / SIGHUP.

Contract: starts :class:`~.rig.EmulatedRig` with the physics options (each ``sim.testbed``
parameter the rig uses, with its default and SI unit), prints one line per port
(``NAME LINK -> PTY``), then a line ``ready`` once the ports file (if any) is written, then, with
``--print-every S``, a state line every ``S`` seconds (:meth:`~.rig.EmulatedRig.state_line`).
A stop signal closes the rig (the links and the ports file are removed) and exits 0; an invalid
option or a rig that cannot start prints ``hilsplc-rig-emulator: error: ...`` on stderr and exits 2;
a physics thread that failed (:attr:`~.rig.EmulatedRig.failure`) is printed the same way, the rig is
closed and the exit status is 1.
The drives stop by themselves when hilsplc dies: their consumer heartbeat, which hilsplc arms.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from hilsplc import HilsError

from .physics import PHYSICS_PARAMS, RigParams, testbed_defaults, testbed_docs
from .rig import PORT_NAMES, DriveScaling, EmulatedRig

DEFAULT_LINKS = Path("/tmp/hilsplc-rig")


def _kappa(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.replace(",", " ").split())
    except ValueError:
        raise argparse.ArgumentTypeError(f"three numbers k2,k1,k0, got {text!r}") from None
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"three numbers k2,k1,k0, got {text!r}")
    return values


def make_parser() -> argparse.ArgumentParser:
    """The command line (the physics options from ``sim.testbed``'s declared parameters)."""
    ap = argparse.ArgumentParser(
        prog="python -m hilsplc_rig_emulator",
        description="The simulated single-wheel testbed served through the real protocols: a Leptrino sensor, "
                    "two CiA 402 drives behind a fake slcan adapter, two serial scales, each on a pseudo-terminal.")
    ap.add_argument("--links", type=Path, default=DEFAULT_LINKS,
                    help=f"directory of the port links {', '.join(PORT_NAMES)} (default {DEFAULT_LINKS})")
    ap.add_argument("--ports-file", type=Path, default=None, help="also write the ports as JSON to this file")
    ap.add_argument("--print-every", type=float, default=0.0, metavar="S",
                    help="print a state line every S seconds (default 0: none)")
    ap.add_argument("--step", type=float, default=0.001, help="physics step [s] (default 0.001)")
    ap.add_argument("--leptrino-rate", type=float, default=1200.0, help="Leptrino frames per second (default 1200)")
    ap.add_argument("--wheel-node", type=int, default=2, help="CANopen node id of the wheel drive (default 2)")
    ap.add_argument("--carriage-node", type=int, default=3, help="CANopen node id of the carriage drive (default 3)")
    scaling = DriveScaling()
    ap.add_argument("--carriage-lead", type=float, default=scaling.carriage_lead,
                    help=f"ball-screw lead [m per motor rev] (default {scaling.carriage_lead})")
    ap.add_argument("--carriage-counts-per-rev", type=int, default=scaling.carriage_counts_per_rev,
                    help=f"carriage encoder counts per motor rev (default {scaling.carriage_counts_per_rev})")
    ap.add_argument("--wheel-gear-ratio", type=float, default=scaling.wheel_gear_ratio,
                    help=f"motor revs per wheel rev (default {scaling.wheel_gear_ratio})")
    ap.add_argument("--wheel-counts-per-rev", type=int, default=scaling.wheel_counts_per_rev,
                    help=f"wheel encoder counts per motor rev (default {scaling.wheel_counts_per_rev})")
    physics = ap.add_argument_group("physics (sim.testbed's parameters and defaults, SI units)")
    defaults, docs = testbed_defaults(), testbed_docs()
    for name in PHYSICS_PARAMS:
        doc, unit = docs[name]
        default: Any = defaults[name]
        shown = ",".join(str(k) for k in default) if name == "kappa" else default
        physics.add_argument(f"--{name.replace('_', '-')}", dest=name, type=_kappa if name == "kappa" else float,
                             default=default, help=f"{doc} [{unit}] (default {shown})")
    return ap


def main(argv: list[str] | None = None) -> int:
    """Run the emulated rig until a stop signal; see the module docstring."""
    ap = make_parser()
    args = ap.parse_args(argv)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, lambda *_: stop.set())
    try:
        params = RigParams.from_mapping({name: getattr(args, name) for name in PHYSICS_PARAMS})
        scaling = DriveScaling(args.carriage_lead, args.carriage_counts_per_rev, args.wheel_gear_ratio,
                               args.wheel_counts_per_rev)
        rig = EmulatedRig(params, links=args.links, ports_file=args.ports_file, scaling=scaling,
                          wheel_node=args.wheel_node, carriage_node=args.carriage_node, step=args.step,
                          leptrino_rate=args.leptrino_rate).start()
    except (HilsError, ValueError) as exc:
        print(f"hilsplc-rig-emulator: error: {exc}", file=sys.stderr)
        return 2
    try:
        for name in PORT_NAMES:
            print(f"{name} {args.links / name} -> {rig.ptys[name]}", flush=True)
        print("ready", flush=True)
        poll = min(args.print_every, 0.5) if args.print_every > 0 else 0.5
        due = time.monotonic() + args.print_every
        while not stop.wait(poll):
            if rig.failure is not None:
                print(f"hilsplc-rig-emulator: error: {rig.failure}", file=sys.stderr)
                return 1
            if args.print_every > 0 and time.monotonic() >= due:
                due += args.print_every
                print(rig.state_line(), flush=True)
    finally:
        rig.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())

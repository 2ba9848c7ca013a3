"""What the ``hilsplc`` commands share: the error line, the registry, the station of a command.

Contract: every command function takes the parsed ``argparse.Namespace`` and returns an exit
status (:data:`~hilsplc.scan.executive.EXIT_OK`, ``EXIT_INVALID``, ``EXIT_FAULT``); it raises a
:class:`~hilsplc.errors.HilsError` for what the user must fix (:func:`hilsplc.cli.command.main` prints it
as one line and exits 2).
"""
from __future__ import annotations

import argparse
import logging
import sys

from hilsplc.contract.logs import configure_logging
from hilsplc.station.registry import Registry, load_registry
from hilsplc.station.spec import Station, load_station

log = logging.getLogger("hilsplc")


def error(msg: str) -> None:
    """Print ``hilsplc: error: MSG`` to stderr."""
    print(f"hilsplc: error: {msg}", file=sys.stderr)


def station_args(sp: argparse.ArgumentParser) -> None:
    """The STATION argument and ``--set KEY=VALUE`` of every command that takes a station."""
    sp.add_argument("station", help="station file (YAML)")
    sp.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="override a station value by dotted path (repeatable), e.g. blocks.dynamics.d=0.992")


def command_registry() -> Registry:
    """The plugin registry for a command: a warning per broken plugin and per type conflict (stderr); -v logs
    what loaded and the plugins' warnings (no declared contract range), which ``hilsplc plugins`` lists."""
    reg = load_registry()
    log.info("plugins: %s", ", ".join(f"{p.name} ({p.distribution} {p.version})" for p in reg.plugins) or "none")
    log.info("types: %d device, %d block", len(reg.devices), len(reg.blocks))
    for problem in reg.problems:
        print(f"hilsplc: warning: {problem}", file=sys.stderr)
    for warning in reg.warnings:
        log.info("plugin warning: %s", warning)
    return reg


def load_command_station(args: argparse.Namespace, reg: Registry) -> Station:
    """The station of ``args.station`` with the ``--set`` overrides, and its logging configured."""
    station = load_station(args.station, reg, overrides=args.set or ())
    configure_logging(args.verbose, station.log)
    log.info("station %r from %s (sha256 %s), %d overrides", station.name, station.source, station.digest[:12],
             len(station.overrides))
    return station

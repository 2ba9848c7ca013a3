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
from collections.abc import Callable

from hilsplc.contract.logs import configure_logging
from hilsplc.scan.stop import StopNow, StopRequest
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


def stop_check(stop: StopRequest | None) -> Callable[[], None] | None:
    """What a registry calls while it awaits a plugin's import: raises :class:`StopNow` once ``stop``
    was requested (SIGINT, SIGTERM), so a hung import never holds the command."""
    if stop is None:
        return None

    def check() -> None:
        if stop.requested:
            raise StopNow(stop.why)
    return check


def command_registry(stop: StopRequest | None = None, *, lazy: bool = True) -> Registry:
    """The plugin registry for a station command: lazy (only the plugins the station's types need are
    imported, when the station is loaded: :mod:`hilsplc.station.registry`; ``lazy=False``: every plugin),
    each import bounded and ended by ``stop``. A warning per broken plugin and per type conflict (stderr)
    when the station is loaded (:func:`load_command_station`); -v logs what loaded and the plugins'
    warnings (no declared contract range), which ``hilsplc plugins`` lists."""
    return load_registry(lazy=lazy, interrupt=stop_check(stop))


def _report(reg: Registry) -> None:
    log.info("plugins: %s", ", ".join(f"{p.name} ({p.distribution} {p.version})" for p in reg.plugins) or "none")
    log.info("types: %d device, %d block", len(reg.devices), len(reg.blocks))
    for problem in reg.problems:
        print(f"hilsplc: warning: {problem}", file=sys.stderr)
    for warning in reg.warnings:
        log.info("plugin warning: %s", warning)


def load_command_station(args: argparse.Namespace, reg: Registry) -> Station:
    """The station of ``args.station`` with the ``--set`` overrides, and its logging configured; the
    registry's problems (of the plugins loaded for it) are warnings on stderr, also when the station
    is refused."""
    try:
        station = load_station(args.station, reg, overrides=args.set or ())
    finally:
        _report(reg)
    configure_logging(args.verbose, station.log)
    log.info("station %r from %s (sha256 %s), %d overrides", station.name, station.source, station.digest[:12],
             len(station.overrides))
    return station

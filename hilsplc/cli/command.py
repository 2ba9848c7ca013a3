"""The ``hilsplc`` command: run, check, safe, plugins, unit, status, recover (the station and run commands);
set, force, unforce (a running station's online changes);
compare, metrics, stability, sweep, experiment, plot, replay, calibrate, whatif (the analysis commands).

Exit status: 0 the run ended normally (duration reached, or stopped by SIGINT/SIGTERM);
2 the station file or the command line is invalid (nothing was started); 3 the run was
ended by a fault (after safe outputs were written). User errors print one message
(``FILE:LINE:COL: KEY: message``), never a traceback.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
from collections.abc import Sequence
from typing import NoReturn

from hilsplc import __version__
from hilsplc.cli import (
    calibrate_command,
    online_commands,
    plugin_commands,
    record_commands,
    station_commands,
    status_command,
    whatif_command,
)
from hilsplc.cli.common import error
from hilsplc.contract.logs import configure_logging
from hilsplc.errors import HilsError
from hilsplc.scan.executive import EXIT_INVALID
from hilsplc.scan.stop import StopNow, StopRequest
from hilsplc.scan.stop import install as install_stop_handlers


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # argparse exits 2: keep it, with our prefix
        self.print_usage(sys.stderr)
        error(message)
        raise SystemExit(EXIT_INVALID)


def make_parser() -> argparse.ArgumentParser:
    """The parser of every ``hilsplc`` command (each subparser's ``fn`` runs the command)."""
    p = _Parser(prog="hilsplc", description="HILS of a rover wheel on soft soil, on a PLC-style scan cycle.")
    p.add_argument("--version", action="version", version=f"hilsplc {__version__}")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="log configure-time details to stderr: plugins, station, each device's configure and "
                        "activate time, real-time settings, the end of the run")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    station_commands.add_parsers(sub)
    plugin_commands.add_parsers(sub)
    status_command.add_parsers(sub)
    online_commands.add_parsers(sub)
    record_commands.add_parsers(sub)
    calibrate_command.add_parsers(sub)
    whatif_command.add_parsers(sub)
    from hilsplc.cli import analysis_commands  # light: each command imports its analysis when it runs
    analysis_commands.add_parsers(sub)
    return p


def main(argv: Sequence[str] | None = None, *, stop: StopRequest | None = None) -> int:
    """The ``hilsplc`` command. ``stop``: the request the stop signals set (``hilsplc.entry``
    installs the handlers first thing); without one, the handlers are installed here.

    A stop signal while a command other than ``run`` works ends it with status 130 (SIGINT),
    143 (SIGTERM) or 129 (SIGHUP); for ``run`` see :mod:`hilsplc.scan.stop`.
    """
    if stop is None:
        stop = StopRequest()
        install_stop_handlers(stop)
    try:
        args = make_parser().parse_args(argv)
    except StopNow:
        return _stopped(stop)
    args.stop = stop
    configure_logging(args.verbose)
    try:
        code = int(args.fn(args))
        # run and safe end safely on their own; a stop signal is how status --watch is meant to end
        if stop.requested and args.command not in ("run", "safe", "status"):
            return _stopped(stop)
        return code
    except HilsError as exc:  # UsageError, StationError, PluginError, CompareError, ...: nothing was started
        error(str(exc))
        return EXIT_INVALID
    except (KeyboardInterrupt, StopNow):  # e.g. Ctrl-C during a sweep (whose table of finished runs is written)
        return _stopped(stop)
    except BrokenPipeError:  # the reader went away (hilsplc plugins | head): nothing more to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE
    except OSError as exc:  # a path given on the command line that cannot be used
        error(f"{exc.filename or ''}: {exc.strerror or exc}")
        return EXIT_INVALID


def _stopped(stop: StopRequest) -> int:
    why = stop.why or "SIGINT"
    error(f"interrupted by {why}")
    first = why.split(",")[0]
    return 128 + int(getattr(signal.Signals, first, signal.SIGINT))


if __name__ == "__main__":
    sys.exit(main())

"""The ``hilsplc`` command: run, check, safe, plugins, unit, status, replay, compare, metrics, stability, sweep,
experiment, plot (the last six's parsers and code are the analysis package's).

Exit status: 0 the run ended normally (duration reached, or stopped by SIGINT/SIGTERM);
2 the station file or the command line is invalid (nothing was started); 3 the run was
ended by a fault (after safe outputs were written). User errors print one message
(``FILE:LINE:COL: KEY: message``), never a traceback.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import sys
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, NoReturn

from . import __version__
from .assembly import build
from .clock import RealtimeClock, VirtualClock
from .errors import HilsError, UsageError
from .executive import EXIT_FAULT, EXIT_INVALID, EXIT_OK, Executive
from .lifecycle import apply_safe_outputs
from .logs import configure_logging
from .notify import Notifier
from .params import did_you_mean
from .plugins import Registry, TypeInfo, load_registry
from .record import Recorder
from .report import describe_end
from .station import Station, check_runnable, load_station
from .status import StatusFile, TerminalLine
from .stop import StopNow, StopRequest
from .stop import install as install_stop_handlers
from .yamlsrc import bad_char, shown

log = logging.getLogger("hilsplc")


def _err(msg: str) -> None:
    print(f"hilsplc: error: {msg}", file=sys.stderr)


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


def cmd_check(args: argparse.Namespace) -> int:
    reg = command_registry()
    station = load_command_station(args, reg)
    check_runnable(station, station.default_clock, station.scan.duration, need_duration=False)
    clock = VirtualClock()
    assembly = build(station, clock)
    print(f"{station.source}: station {station.name!r} is valid")
    duration = "until stopped" if station.scan.duration is None else f"{station.scan.duration:g} s"
    print(f"  scan: period {station.scan.period:g} s, default clock {station.default_clock}, duration {duration}")
    print(f"  devices: {', '.join(f'{d.name} ({d.type.name})' for d in station.devices) or 'none'}")
    print(f"  blocks:  {', '.join(f'{b.name} ({b.type.name})' for b in station.blocks) or 'none'}")
    print("  signals: " + ", ".join(assembly.image.header()))
    return EXIT_OK


def cmd_safe(args: argparse.Namespace) -> int:
    reg = command_registry()
    station = load_command_station(args, reg)
    assembly = build(station, RealtimeClock())
    report = apply_safe_outputs(assembly)
    for line in report.problems:
        _err(line)
    unsafe = report.unsafe
    print(f"{station.name}: safe outputs applied to {len(assembly.devices) - len(unsafe)} of "
          f"{len(assembly.devices)} devices" if report.problems
          else f"{station.name}: safe outputs applied to every device")
    return EXIT_FAULT if report.problems else EXIT_OK


def cmd_plugins(args: argparse.Namespace) -> int:
    reg = load_registry()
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


def _run_dir(args: argparse.Namespace, station: Station) -> Path:
    if args.out:
        return Path(args.out)
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    base = Path(station.record.dir) / f"{station.name}-{stamp}"
    out, i = base, 1
    while out.exists():
        out, i = Path(f"{base}-{i}"), i + 1
    return out


def cmd_run(args: argparse.Namespace) -> int:
    reg = command_registry()
    station = load_command_station(args, reg)
    clock_name = args.clock or station.default_clock
    duration = args.duration if args.duration is not None else station.scan.duration
    check_runnable(station, clock_name, duration)
    if args.seed is not None and not 0 <= args.seed < 2**63:
        raise UsageError(f"must be a whole number from 0 to 2**63 - 1, got {args.seed}", option="--seed")
    if args.out and bad_char(args.out, key=True):
        raise UsageError(f"{bad_char(args.out, key=True)} in the path {shown(args.out)}", option="--out")
    clock = VirtualClock() if clock_name == "virtual" else RealtimeClock(spin=station.scan.realtime.spin)
    assembly = build(station, clock, seed=args.seed)
    out = _run_dir(args, station)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UsageError(f"run directory {out} exists and is not an empty directory", option="--out")
    recorder = Recorder(out, assembly.image, station_text=station.text, fsync_interval=station.record.fsync_interval,
                        format=station.record.format)
    stop: StopRequest = args.stop
    if stop.requested:  # a stop signal while the station was being loaded: nothing was opened
        print(f"{station.name}: stopped by {stop.why} before the run started (nothing was opened)", file=sys.stderr)
        return EXIT_OK
    seed = args.seed if args.seed is not None else station.seed
    exe = Executive(assembly, recorder=recorder, duration=duration, stop=stop, notifier=Notifier.from_env(),
                    summary_base={"command": sys.argv, "seed": seed},
                    observers=[StatusFile(out), TerminalLine(sys.stderr)])
    if not args.quiet:
        print(f"run {station.name!r} ({clock_name} clock, period {station.scan.period:g} s, "
              f"{'duration ' + format(duration, 'g') + ' s' if duration else 'until stopped'}) -> {out}",
              file=sys.stderr)
    result = exe.run()
    s = result.summary
    late = s["timing"]["lateness"]
    exe_t = s["timing"]["execution"]
    print(f"{station.name}: {describe_end(result.ended, result.reason)}; {result.scans} scans, "
          f"{s['duration']:g} s station time in {s['wall_time']:.2f} s wall; "
          f"overruns {s['timing']['overruns']}, skipped {s['skipped_scans']}")
    if exe_t.get("count"):
        print(f"  scan execution p50/p99/max {exe_t['p50']:.1f}/{exe_t['p99']:.1f}/{exe_t['max']:.1f} us; "
              f"wake lateness p50/p99/max {late['p50']:.1f}/{late['p99']:.1f}/{late['max']:.1f} us")
    for name, kinds in (s.get("device_warnings") or {}).items():
        print(f"  warnings of {name}: " + ", ".join(f"{k} {n}" for k, n in sorted(kinds.items())))
    print(f"  record: {out if result.started else 'none (the run directory could not be made)'}")
    if result.exit_code == EXIT_FAULT:
        unsafe = [n for n, st in s.get("safe_state", {}).items() if st.get("safe", "").startswith(("failed", "timed"))]
        if not result.started:
            safety = "nothing had been started"
        elif unsafe:
            safety = f"safe outputs NOT confirmed on {', '.join(unsafe)}: check the hardware"
        else:
            safety = "safe outputs written"
        _err(f"run ended by a fault: {result.reason} ({safety})")
    return result.exit_code


def cmd_unit(args: argparse.Namespace) -> int:
    import getpass

    from .unit import hilsplc_command, unit_text

    reg = command_registry()
    station = load_command_station(args, reg)
    build(station, VirtualClock())  # the wiring too: a unit must not start a station that cannot run
    clock = args.clock or station.default_clock
    duration = args.duration if args.duration is not None else station.scan.duration
    if clock == "virtual" and (duration is None or not station.simulated):
        raise UsageError("a virtual-clock run needs a duration and simulated devices only", option="--clock")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"must be a positive number of seconds, got {args.duration}", option="--duration")
    if args.watchdog_sec is not None and args.watchdog_sec < 2 * station.scan.period:
        raise UsageError(f"must be at least twice the scan period ({2 * station.scan.period:g} s)",
                         option="--watchdog-sec")
    print(unit_text(station, station_path=Path(args.station), exe=hilsplc_command(), user=args.user,
                    run_as=None if args.user else (args.run_as or getpass.getuser()), workdir=Path.cwd(),
                    clock=clock, overrides=args.set or (), duration=args.duration, clock_option=args.clock,
                    watchdog=args.watchdog_sec), end="")
    return EXIT_OK


def cmd_status(args: argparse.Namespace) -> int:
    import time

    from .status import format_status, read_run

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


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # argparse exits 2: keep it, with our prefix
        self.print_usage(sys.stderr)
        _err(message)
        raise SystemExit(EXIT_INVALID)


def make_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="hilsplc", description="HILS of a rover wheel on soft soil, on a PLC-style scan cycle.")
    p.add_argument("--version", action="version", version=f"hilsplc {__version__}")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="log configure-time details to stderr: plugins, station, each device's configure and "
                        "activate time, real-time settings, the end of the run")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def station_args(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("station", help="station file (YAML)")
        sp.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="override a station value by dotted path (repeatable), e.g. blocks.dynamics.d=0.992")

    r = sub.add_parser("run", help="run a station")
    station_args(r)
    r.add_argument("--duration", type=float, metavar="SECONDS", help="stop after this much station time")
    r.add_argument("--clock", choices=("realtime", "virtual"), help="override the station's default clock")
    r.add_argument("--out", metavar="DIR", help="run directory (default: RECORD_DIR/NAME-TIMESTAMP)")
    r.add_argument("--seed", type=int, help="random seed (default: station.seed)")
    r.add_argument("-q", "--quiet", action="store_true")
    r.set_defaults(fn=cmd_run)

    c = sub.add_parser("check", help="validate a station without touching hardware")
    station_args(c)
    c.set_defaults(fn=cmd_check)

    sf = sub.add_parser("safe", help="open every device, apply its safe outputs, close it (no scan)")
    station_args(sf)
    sf.set_defaults(fn=cmd_safe)

    pl = sub.add_parser("plugins", help="list device and block types and who provides them")
    pl.add_argument("type", nargs="?", help="show this type only, with its parameters, ports and common keys")
    pl.add_argument("--params", action="store_true",
                    help="also list each type's parameters, ports with units and the common keys")
    pl.add_argument("--json", action="store_true")
    pl.set_defaults(fn=cmd_plugins)

    un = sub.add_parser("unit", help="print a systemd unit that runs the station headless (to stdout)")
    station_args(un)
    un.add_argument("--user", action="store_true", help="a user unit (systemctl --user) instead of a system unit")
    un.add_argument("--run-as", metavar="USER", help="User= of a system unit (default: the current user)")
    un.add_argument("--duration", type=float, metavar="SECONDS", help="passed to 'hilsplc run'")
    un.add_argument("--clock", choices=("realtime", "virtual"), help="passed to 'hilsplc run'")
    un.add_argument("--watchdog-sec", type=int, metavar="S", help="WatchdogSec= (default max(2, 4 periods))")
    un.set_defaults(fn=cmd_unit)

    stt = sub.add_parser("status", help="show a running or finished run (status.json, summary.json)")
    stt.add_argument("run_dir", help="run directory, or a folder of runs (its newest run)")
    stt.add_argument("--watch", action="store_true", help="refresh until the run ends (or Ctrl-C)")
    stt.add_argument("--interval", type=float, default=1.0, metavar="S", help="--watch refresh period (default 1 s)")
    stt.add_argument("--json", action="store_true", help="print the status as JSON")
    stt.set_defaults(fn=cmd_status)

    from .replay import add_parser as add_replay_parser
    add_replay_parser(sub)
    from .analysis.commands import add_parsers  # light: each command imports its analysis when it runs
    add_parsers(sub, station_args)
    return p


def main(argv: Sequence[str] | None = None, *, stop: StopRequest | None = None) -> int:
    """The ``hilsplc`` command. ``stop``: the request the stop signals set (``hilsplc.entry``
    installs the handlers first thing); without one, the handlers are installed here.

    A stop signal while a command other than ``run`` works ends it with status 130 (SIGINT),
    143 (SIGTERM) or 129 (SIGHUP); for ``run`` see :mod:`hilsplc.stop`.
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
        if stop.requested and args.command not in ("run", "safe"):  # run and safe end safely on their own
            return _stopped(stop)
        return code
    except HilsError as exc:  # UsageError, StationError, PluginError, CompareError, ...: nothing was started
        _err(str(exc))
        return EXIT_INVALID
    except (KeyboardInterrupt, StopNow):  # e.g. Ctrl-C during a sweep (whose table of finished runs is written)
        return _stopped(stop)
    except BrokenPipeError:  # the reader went away (hilsplc plugins | head): nothing more to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE
    except OSError as exc:  # a path given on the command line that cannot be used
        _err(f"{exc.filename or ''}: {exc.strerror or exc}")
        return EXIT_INVALID


def _stopped(stop: StopRequest) -> int:
    why = stop.why or "SIGINT"
    _err(f"interrupted by {why}")
    first = why.split(",")[0]
    return 128 + int(getattr(signal.Signals, first, signal.SIGINT))


if __name__ == "__main__":
    sys.exit(main())

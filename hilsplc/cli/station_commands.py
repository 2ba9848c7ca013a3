"""The station commands of ``hilsplc``: ``run``, ``check``, ``safe``, ``unit``."""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from hilsplc.cli.common import command_registry, error, load_command_station, station_args
from hilsplc.contract.clock import RealtimeClock, VirtualClock
from hilsplc.contract.text import bad_char, shown
from hilsplc.errors import UsageError
from hilsplc.scan.executive import EXIT_FAULT, EXIT_INVALID, EXIT_OK
from hilsplc.scan.lifecycle import apply_safe_outputs
from hilsplc.scan.online import Online
from hilsplc.scan.status import StatusFile, TerminalLine
from hilsplc.scan.stop import StopNow, StopRequest
from hilsplc.scan.summary import describe_end
from hilsplc.scan.tasks import crossings
from hilsplc.session import Session, default_run_dir
from hilsplc.station.assembly import build
from hilsplc.station.spec import check_runnable
from hilsplc.station.tasks import describe_tasks
from hilsplc.systemd.notify import Notifier


def cmd_check(args: argparse.Namespace) -> int:
    reg = command_registry(args.stop)
    station = load_command_station(args, reg)
    check_runnable(station, station.default_clock, station.scan.duration, need_duration=False)
    clock = VirtualClock()
    assembly = build(station, clock)
    Online(assembly)  # live.forceable: signals of the station, none a guard's
    print(f"{station.source}: station {station.name!r} is valid")
    duration = "until stopped" if station.scan.duration is None else f"{station.scan.duration:g} s"
    tick = "base tick" if station.tasks else "period"
    print(f"  scan: {tick} {station.scan.period:g} s, default clock {station.default_clock}, duration {duration}")
    if station.tasks:
        print(f"  tasks: {describe_tasks(station.tasks)}")
        for c in crossings(assembly):
            readers = ", ".join(f"{r} ({t})" for r, t in c.readers.items())
            print(f"  crossing: {c.signal} written by {c.writer} ({c.writer_task}), read by {readers}")
    print(f"  devices: {', '.join(f'{d.name} ({d.type.name})' for d in station.devices) or 'none'}")
    print(f"  blocks:  {', '.join(f'{b.name} ({b.type.name})' for b in station.blocks) or 'none'}")
    print("  signals: " + ", ".join(assembly.image.header()))
    return EXIT_OK


def cmd_safe(args: argparse.Namespace) -> int:
    reg = command_registry(args.stop)
    station = load_command_station(args, reg)
    assembly = build(station, RealtimeClock())
    report = apply_safe_outputs(assembly)
    if report.refused:  # a run holds the hardware: it is that run's to make safe
        error(f"safe refused: {report.refused} (a running station is not seized: stop that run, its own "
              "shutdown writes the safe outputs)")
        return EXIT_INVALID
    for line in report.problems:
        error(line)
    missing = report.not_applied()  # safe_open() failed, or safe() failed / timed out / NOT confirmed
    n = len(assembly.devices)
    if missing:
        print(f"{station.name}: safe outputs applied to {n - len(missing)} of {n} devices; NOT applied to "
              + "; ".join(f"{name} ({why})" for name, why in missing.items()))
    else:
        print(f"{station.name}: safe outputs applied to every device" if not report.problems
              else f"{station.name}: safe outputs applied to every device (see the errors above)")
    return EXIT_FAULT if report.problems else EXIT_OK


def cmd_run(args: argparse.Namespace) -> int:
    stop: StopRequest = args.stop
    try:
        reg = command_registry(stop)
        station = load_command_station(args, reg)
    except StopNow:  # a stop signal while a plugin's import was awaited: nothing was opened
        print(f"hilsplc run: stopped by {stop.why} before the run started (nothing was opened)", file=sys.stderr)
        return EXIT_OK
    if args.out and bad_char(args.out, key=True):
        raise UsageError(f"{bad_char(args.out, key=True)} in the path {shown(args.out)}", option="--out")
    session = Session(station, clock=args.clock, seed=args.seed, registry=reg)
    clock_name = session.clock_name
    duration = args.duration if args.duration is not None else station.scan.duration
    out = Path(args.out) if args.out else default_run_dir(station)
    exe = session.executive(out, duration=duration, stop=stop, notifier=Notifier.from_env(),
                            summary_base={"command": sys.argv},
                            observers=[StatusFile(out), TerminalLine(sys.stderr)])
    if stop.requested:  # a stop signal while the station was being loaded: nothing was opened
        print(f"{station.name}: stopped by {stop.why} before the run started (nothing was opened)", file=sys.stderr)
        return EXIT_OK
    servers = online_servers(exe, station, args.live, out)  # a live server that cannot bind: exit 2, nothing opened
    if not args.quiet:
        rates = f"tasks {describe_tasks(station.tasks)}" if station.tasks else f"period {station.scan.period:g} s"
        print(f"run {station.name!r} ({clock_name} clock, {rates}, "
              f"{'duration ' + format(duration, 'g') + ' s' if duration else 'until stopped'}) -> {out}",
              file=sys.stderr)
    try:
        result = exe.run()
    finally:
        for server in reversed(servers):
            server.close()
    if result.ended == "refused":  # the hardware is another process's: one line, exit 2
        error(f"run refused: {result.reason} (nothing was started)")
        return result.exit_code
    s = result.summary
    print(f"{station.name}: {describe_end(result.ended, result.reason)}; {result.scans} scans, "
          f"{s['duration']:g} s station time in {s['wall_time']:.2f} s wall; "
          f"overruns {s['timing']['overruns']}, skipped {s['skipped_scans']}")
    tasks = s.get("tasks") or {"": {"timing": s["timing"], "scans": result.scans, "period": s["period"]}}
    for name, task in tasks.items():
        exe_t, late, which = task["timing"]["execution"], task["timing"]["lateness"], "scan"
        if name:
            which = f"task {name} ({task['period']:g} s, {task['table']}): {task['scans']} scans, " \
                    f"overruns {task['overruns']}, skipped {task['skipped_scans']};"
        if exe_t.get("count"):
            print(f"  {which} execution p50/p99/max {exe_t['p50']:.1f}/{exe_t['p99']:.1f}/{exe_t['max']:.1f} us; "
                  f"wake lateness p50/p99/max {late['p50']:.1f}/{late['p99']:.1f}/{late['max']:.1f} us")
    for name, kinds in (s.get("device_warnings") or {}).items():
        print(f"  warnings of {name}: " + ", ".join(f"{k} {n}" for k, n in sorted(kinds.items())))
    print(f"  record: {out if result.started else 'none (the run directory could not be made)'}")
    if result.exit_code == EXIT_FAULT:
        unsafe = {n: st["safe"] for n, st in s.get("safe_state", {}).items()
                  if st.get("safe", "done") != "done" and not st["safe"].startswith("skipped")}
        if not result.started:
            safety = "nothing had been started"
        elif unsafe:
            safety = (f"safe outputs NOT confirmed on {', '.join(sorted(unsafe))}: check the hardware; "
                      + "; ".join(f"{n}: {why}" for n, why in sorted(unsafe.items())))
        else:
            safety = "safe outputs written"
        error(f"run ended by a fault: {result.reason} ({safety})")
    return result.exit_code


def live_address(text: str, default_host: str) -> tuple[str, int]:
    """``[HOST:]PORT`` (``--live``) as (host, port); UsageError naming ``--live``."""
    host, sep, port = text.rpartition(":")
    host = host.strip("[]") if sep else default_host
    try:
        number = int(port)
    except ValueError:
        raise UsageError(f"expected [HOST:]PORT, got {shown(text)}", option="--live") from None
    if not 0 <= number <= 65535 or not host or bad_char(host, key=True):
        raise UsageError(f"expected [HOST:]PORT with a port from 0 to 65535, got {shown(text)}", option="--live")
    return host, number


def online_servers(exe: Any, station: Any, live_option: str | None, out: Path) -> list[Any]:
    """Start the run's live server (``--live`` or ``live.port``) now, and the control socket once the run
    directory exists; returns them, to be closed after the run."""
    from hilsplc.online.control import ControlServer

    live = station.live
    servers: list[Any] = []
    host, port = live.host, live.port
    if live_option is not None:
        host, port = live_address(live_option, live.host)
    if port is not None:
        from hilsplc.online.live import LiveServer, is_loopback

        server = LiveServer(exe, host=host, port=port)
        exe.live_url = server.start()
        servers.append(server)
        print(f"live: {exe.live_url} (Foxglove: Open connection, Foxglove WebSocket; "
              f"{'read-only' if server.read_only else 'parameters and forces allowed'})", file=sys.stderr)
        if not is_loopback(host) and not server.read_only:
            print(f"hilsplc run: WARNING: live.allow_changes on {host}, not loopback: anyone who can reach port "
                  f"{port} can change parameters and force signals, and so move the rig (the Foxglove protocol has "
                  "no authentication); prefer an SSH tunnel to a loopback port", file=sys.stderr)
    if live.control:
        control = ControlServer(out, exe.online, wait=max(5.0, 20 * station.scan.period))

        def control_socket() -> None:
            control.start()
            exe.control_path = control.path.name  # relative to the run directory (which may move)

        exe.on_open.append(control_socket)
        servers.append(control)
    return servers


def cmd_unit(args: argparse.Namespace) -> int:
    import getpass

    from hilsplc.systemd.unit import hilsplc_command, unit_text

    reg = command_registry(args.stop)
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
    run_as = None if args.user else (args.run_as or getpass.getuser())
    exe, workdir = hilsplc_command(), Path.cwd()
    # a line break in any value would start a directive of its own (ExecStartPre=...): refuse every control
    # character in what goes into the unit, naming where it came from
    for option, value in [("--run-as", run_as or ""), ("the working directory", str(workdir)),
                          ("STATION", str(Path(args.station).absolute())),
                          *(("--set", o) for o in args.set or ()), *(("the hilsplc command", a) for a in exe)]:
        if bad_char(value, key=True):
            raise UsageError(f"{bad_char(value, key=True)} in {shown(value)}: it would break the unit file",
                             option=option)
    print(unit_text(station, station_path=Path(args.station), exe=exe, user=args.user, run_as=run_as, workdir=workdir,
                    clock=clock, overrides=args.set or (), duration=args.duration, clock_option=args.clock,
                    watchdog=args.watchdog_sec), end="")
    return EXIT_OK


def add_parsers(sub: Any) -> None:
    """Add ``run``, ``check``, ``safe`` and ``unit`` to the subparsers ``sub`` of ``hilsplc``."""
    r = sub.add_parser("run", help="run a station")
    station_args(r)
    r.add_argument("--duration", type=float, metavar="SECONDS", help="stop after this much station time")
    r.add_argument("--clock", choices=("realtime", "virtual"), help="override the station's default clock")
    r.add_argument("--out", metavar="DIR", help="run directory (default: RECORD_DIR/NAME-TIMESTAMP)")
    r.add_argument("--seed", type=int, help="random seed (default: station.seed)")
    r.add_argument("-q", "--quiet", action="store_true")
    r.add_argument("--live", metavar="[HOST:]PORT",
                   help="serve the run live over the Foxglove WebSocket protocol (needs hilsplc[live]; "
                        "default host 127.0.0.1; port 0: a free one)")
    r.set_defaults(fn=cmd_run)

    c = sub.add_parser("check", help="validate a station without touching hardware")
    station_args(c)
    c.set_defaults(fn=cmd_check)

    sf = sub.add_parser("safe", help="open every device, apply its safe outputs, close it (no scan)")
    station_args(sf)
    sf.set_defaults(fn=cmd_safe)

    un = sub.add_parser("unit", help="print a systemd unit that runs the station headless (to stdout)")
    station_args(un)
    un.add_argument("--user", action="store_true", help="a user unit (systemctl --user) instead of a system unit")
    un.add_argument("--run-as", metavar="USER", help="User= of a system unit (default: the current user)")
    un.add_argument("--duration", type=float, metavar="SECONDS", help="passed to 'hilsplc run'")
    un.add_argument("--clock", choices=("realtime", "virtual"), help="passed to 'hilsplc run'")
    un.add_argument("--watchdog-sec", type=int, metavar="S", help="WatchdogSec= (default max(2, 4 periods))")
    un.set_defaults(fn=cmd_unit)

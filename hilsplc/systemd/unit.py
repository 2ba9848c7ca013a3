"""The systemd unit of a station (``hilsplc unit``): one service that runs it headless and safely.

:func:`unit_text` returns the unit file's text for a validated station:

* ``Type=notify`` and ``WatchdogSec=`` (hilsplc sends READY, WATCHDOG from the scan loop, STATUS
  and STOPPING: :mod:`hilsplc.systemd.notify`);
* ``Restart=on-failure`` with ``RestartPreventExitStatus=2 3``: a run that faulted (3) or whose
  station is invalid (2) is never restarted into a new experiment; a crash or a watchdog kill is,
  at most ``StartLimitBurst=`` times per ``StartLimitIntervalSec=``;
* ``TimeoutStopSec=`` longer than every device's safe-state deadline (:data:`SAFE_DEADLINE` per
  device) plus :data:`STOP_MARGIN` for deactivate, close and the summary;
* ``ExecStopPost=hilsplc safe STATION`` (runs after a crash or a kill too), with the same
  ``--set`` overrides as the run;
* the scheduling the station asks for on the real-time clock (``scan.realtime``):
  ``CPUSchedulingPolicy=fifo``, ``CPUSchedulingPriority=``, ``LimitRTPRIO=`` and
  ``LimitMEMLOCK=infinity`` for ``fifo_priority``, ``CPUAffinity=`` for ``cpus``,
  ``TimerSlackNSec=1`` for ``timer_slack``. A user manager cannot grant real-time priority or
  raise limits: in a ``--user`` unit those lines are comments, and hilsplc warns at run time;
* ``WorkingDirectory=``: the run directories go to ``WORKDIR/record.dir`` as when run by hand there.

Every path is absolute; arguments are quoted for systemd's command-line syntax (``%`` and ``$``
escaped). ``hilsplc unit`` refuses a control character (a line break above all, which would start a
directive of its own) in every value that goes into the unit (``--run-as``, the working directory,
the station path, ``--set``, the hilsplc command); the header comments show any as escapes.
"""
from __future__ import annotations

import math
import re
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

from hilsplc.contract.text import BAD_KEY_CHAR
from hilsplc.station.spec import Station

SAFE_DEADLINE = 2.0
"""The default deadline [s] of one device's ``safe()`` during a shutdown."""
STOP_MARGIN = 15.0
"""Seconds allowed on top of the safe-state deadlines for deactivate, close and writing the summary."""
RESTART_SEC = 10
START_LIMIT_INTERVAL = 600
START_LIMIT_BURST = 3


def hilsplc_command() -> list[str]:
    """The absolute command that runs hilsplc: ``sys.argv[0]`` when it is the ``hilsplc`` script, else the
    ``hilsplc`` on PATH, else ``python -m hilsplc`` with this interpreter."""
    argv0 = Path(sys.argv[0]) if sys.argv and sys.argv[0] else None
    if argv0 is not None and argv0.name == "hilsplc" and argv0.is_file():
        return [str(argv0.resolve())]
    found = shutil.which("hilsplc")
    if found:
        return [str(Path(found).resolve())]
    return [str(Path(sys.executable).absolute()), "-m", "hilsplc"]


def quote(arg: str) -> str:
    """One argument in systemd's command-line syntax: specifiers (``%``) and variables (``$``) escaped,
    double-quoted when it holds whitespace, quotes, backslashes or a ``;``."""
    arg = arg.replace("%", "%%").replace("$", "$$")
    if arg and not re.search(r"[\s\"'\\;]", arg):
        return arg
    escaped = arg.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\t", "\\t")
    return f'"{escaped}"'


def comment(text: str) -> str:
    """``text`` for a ``#`` comment line: every control character (a line break would end the comment and
    start a directive) and line separator shown as a backslash escape."""
    return BAD_KEY_CHAR.sub(lambda m: m.group().encode("unicode_escape").decode("ascii"), text)


def command_line(args: Sequence[str]) -> str:
    return " ".join(quote(a) for a in args)


def unit_name(station: Station) -> str:
    """``hils-<station name>.service``, the name made of the characters systemd allows."""
    return f"hils-{re.sub(r'[^A-Za-z0-9:_.-]', '_', station.name)}.service"


def stop_timeout(deadlines: int | Sequence[float]) -> int:
    """``TimeoutStopSec=`` [s]: every device's safe-state deadlines plus the margin.

    ``deadlines``: each device's deadline per stopping step (``InstanceSpec.stop_deadline``), or a
    number of devices at the default :data:`SAFE_DEADLINE`. Each device has three stopping steps
    (safe, deactivate, close), each bounded by its deadline."""
    per = [SAFE_DEADLINE] * deadlines if isinstance(deadlines, int) else list(deadlines)
    return math.ceil(sum(per) + STOP_MARGIN)


def watchdog_sec(period: float) -> int:
    """The default ``WatchdogSec=`` [s]: at least 2 s and at least 4 scan periods (beats come every half)."""
    return max(2, math.ceil(4 * period))


def unit_text(station: Station, *, station_path: Path, exe: Sequence[str], user: bool, run_as: str | None,
              workdir: Path, clock: str, overrides: Sequence[str] = (), duration: float | None = None,
              clock_option: str | None = None, watchdog: int | None = None) -> str:
    """The unit file of ``station`` (see the module docstring). ``exe`` is the absolute hilsplc command,
    ``clock`` the clock the run will use, ``clock_option``/``duration``/``overrides`` what ``hilsplc run``
    gets on its command line."""
    path = str(station_path.absolute())
    sets = [a for o in overrides for a in ("--set", o)]
    run = [*exe, "run", path, *sets]
    if duration is not None:
        run += ["--duration", format(duration, "g")]
    if clock_option:
        run += ["--clock", clock_option]
    safe = [*exe, "safe", path, *sets]
    wd = watchdog if watchdog is not None else watchdog_sec(station.scan.period)
    n = len(station.devices)
    desc = f"hilsplc station {station.name}" + (f": {station.description}" if station.description else "")
    record_dir = Path(station.record.dir)
    runs_under = record_dir if record_dir.is_absolute() else workdir / record_dir
    lines = [
        comment(f"# {unit_name(station)}: generated by 'hilsplc unit' from {path}"),
        comment(f"# install: hilsplc unit {path}{' --user' if user else ''} > "
                + (f"~/.config/systemd/user/{unit_name(station)}" if user
                   else f"/etc/systemd/system/{unit_name(station)}")),
        comment(f"# run directories: {runs_under}/{station.name}-<UTC time>"),
        "[Unit]",
        f"Description={' '.join(desc.split()).replace('%', '%%')}",
        f"StartLimitIntervalSec={START_LIMIT_INTERVAL}",
        f"StartLimitBurst={START_LIMIT_BURST}",
        "",
        "[Service]",
        "Type=notify",
        f"ExecStart={command_line(run)}",
        f"ExecStopPost={command_line(safe)}",
        f"WorkingDirectory={str(workdir.absolute()).replace('%', '%%')}",
    ]
    if not user and run_as:
        if BAD_KEY_CHAR.search(run_as):
            raise ValueError(f"User= {run_as!r}: a control character would break the unit file")
        lines.append(f"User={run_as.replace('%', '%%')}")
    lines += [
        "Environment=PYTHONUNBUFFERED=1",
        f"SyslogIdentifier={unit_name(station).removesuffix('.service')}",
        f"WatchdogSec={wd}",
        "# a fault (3) or an invalid station (2) is never restarted into a new experiment",
        "Restart=on-failure",
        "RestartPreventExitStatus=2 3",
        f"RestartSec={RESTART_SEC}",
        f"# {n} device(s) x 3 stopping steps (safe, deactivate, close) x each one's deadline "
        f"+ {STOP_MARGIN:g} s",
        f"TimeoutStopSec={stop_timeout([3 * d.stop_deadline for d in station.devices])}",
    ]
    lines += _scheduling(station, clock, user)
    lines += ["", "[Install]", f"WantedBy={'default.target' if user else 'multi-user.target'}", ""]
    return "\n".join(lines)


def _scheduling(station: Station, clock: str, user: bool) -> list[str]:
    rt = station.scan.realtime
    if clock != "realtime":
        return ["# virtual clock: no real-time scheduling"]
    out: list[str] = []
    if rt.fifo_priority is not None:
        privileged = [
            "CPUSchedulingPolicy=fifo",
            f"CPUSchedulingPriority={rt.fifo_priority}",
            "CPUSchedulingResetOnFork=yes",
            f"LimitRTPRIO={rt.fifo_priority}",
            "LimitMEMLOCK=infinity",
        ]
        if user:
            out.append("# a user manager cannot grant these (allow rtprio in /etc/security/limits.d, "
                       "or use a system unit); hilsplc warns and runs unprivileged:")
            out += [f"# {line}" for line in privileged]
        else:
            out += privileged
    if rt.cpus:
        out.append("CPUAffinity=" + " ".join(str(c) for c in rt.cpus))
    if rt.timer_slack:
        out.append("TimerSlackNSec=1")
    return out

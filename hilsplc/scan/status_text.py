"""What ``hilsplc status`` prints for a run (:func:`format_status`, from :func:`hilsplc.scan.status.read_run`):
how it ended or that it runs, its counters, each device's state and counts, every signal's newest value
with its unit (the forced ones marked), the tunable parameters, the live server and control socket, the
fault and the warnings."""
from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

from hilsplc.scan.status import _us, progress
from hilsplc.scan.summary import describe_end

__all__ = ["format_status"]


def _values(run: Mapping[str, Any]) -> list[str]:
    """The signals' values (the newest snapshot's), with units, the forced ones marked, and the tunable
    parameters; the live server and control socket."""
    out = []
    values, units, forced = run.get("values"), run.get("units") or {}, run.get("forced") or {}
    if isinstance(values, Mapping) and values:
        width = max(len(str(n)) for n in values)
        out.append(f"  signals at t = {run.get('t')} s:")
        for name, value in values.items():
            mark = "  FORCED" if name in forced else ""
            out.append(f"    {str(name):<{width}}  {value!r} {units.get(name, '')}{mark}".rstrip())
    params = run.get("parameters")
    if isinstance(params, Mapping) and params:
        out.append("  tunable parameters: " + ", ".join(f"{k} = {v!r}" for k, v in params.items()))
    if run.get("changes"):
        out.append(f"  online changes so far: {run.get('changes')}")
    if run.get("live") and run.get("state") != "ended":
        out.append(f"  live: {run.get('live')}")
    if run.get("control") and run.get("state") != "ended":
        out.append(f"  control socket: {run.get('run_dir')}/{run.get('control')} (hilsplc set / force / unforce)")
    return out


def format_status(run: Mapping[str, Any]) -> str:
    """The text ``hilsplc status`` prints for ``run`` (from :func:`read_run`)."""
    lines = [f"{run.get('run_dir')}: station {run.get('station')!r}, {run.get('clock')} clock, "
             f"period {run.get('period')} s"]
    state = run.get("state")
    if state == "ended":
        code = f", exit status {run['exit_code']}" if run.get("exit_code") is not None else ""
        lines.append(f"  {describe_end(run.get('ended'), run.get('reason') or '')}{code}")
    elif run.get("alive") is False:
        how = f" ({run['alive_how']})" if run.get("alive_how") else ""
        lines.append(f"  NOT RUNNING: process {run.get('pid')} is gone{how} but the run never ended (killed?); "
                     f"safe outputs may not have been written: run 'hilsplc safe' on the station")
    else:
        pid = f"process {run.get('pid')} " if run.get("pid") else ""
        updated = run.get("updated")
        age = f", updated {time.time() - updated:.0f} s ago" if isinstance(updated, (int, float)) else ""
        how = f"; {run['alive_how']}" if run.get("alive_how") else ""
        lines.append(f"  running ({pid}{'alive' if run.get('alive') else 'state unknown'}{how}{age})")
    lines.append(f"  {progress(run)}, {run.get('scans', 0)} scans, {run.get('overruns', 0)} overruns, "
                 f"{run.get('skipped', 0)} skipped; lateness p99 {_us(run.get('lateness_p99_us'))}, "
                 f"execution p99 {_us(run.get('execution_p99_us'))}")
    tasks = run.get("tasks")
    for name, task in (tasks.items() if isinstance(tasks, Mapping) else ()):
        if isinstance(task, Mapping):
            lines.append(f"  task {name} every {task.get('period')} s: {task.get('scans', 0)} scans, "
                         f"{task.get('overruns', 0)} overruns, {task.get('skipped', 0)} skipped; lateness p99 "
                         f"{_us(task.get('lateness_p99_us'))}, execution p99 {_us(task.get('execution_p99_us'))}")
    for name, counts in (run.get("devices") or {}).items():
        reason = f": {counts['reason']}" if counts.get("reason") else ""
        now = f"; state {counts['state']}{reason}" if counts.get("state") else ""
        lines.append(f"  device {name}: OK {counts.get('ok', 0)}, STALE {counts.get('stale', 0)}, "
                     f"FAULT {counts.get('fault', 0)}, warnings {counts.get('warnings', 0)}{now}")
    lines += _values(run)
    fault = run.get("fault")
    if fault:
        who = fault.get("component")
        lines.append(f"  FAULT{' in ' + who if who else ''}: {fault.get('reason')}")
    if run.get("mcap_needs_recovery") and run.get("alive") is False:
        lines.append(f"  scan.mcap has no footer (its writer was killed): run 'hilsplc recover {run.get('run_dir')}'")
    warnings = run.get("warnings") or []
    for w in warnings[:10]:
        lines.append(f"  warning: {w}")
    if len(warnings) > 10:
        lines.append(f"  ... {len(warnings) - 10} more warnings")
    return "\n".join(lines)

"""What a run tells the world: the run summary (``summary.json``) and the live status snapshot.

:func:`run_summary` builds the summary the record keeps, at the start (``running=True``:
the station, versions and signals, ``"ended": null``) and at the end (how the run ended,
the fault, timing, the safe state of every device, signals that arrived during the
shutdown). :func:`snapshot` builds the small status dict that observers receive about once
a second (see :class:`hilsplc.scan.executive.Executive`). Neither is on the per-scan path.
"""
from __future__ import annotations

import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from hilsplc import __version__
from hilsplc.contract.component import Block, Device
from hilsplc.scan.timing import RunTiming
from hilsplc.station.assembly import Assembly
from hilsplc.station.tasks import default_task


@dataclass
class RunState:
    """What the executive knows of its run so far (filled as the run goes)."""

    started: str
    wall0: float
    duration: float | None
    scans: int = 0
    t_last: float = 0.0
    ended: str | None = None
    reason: str = ""
    fault: dict[str, Any] | None = None
    exit_code: int | None = None
    warnings: list[str] = field(default_factory=list)
    device_counts: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Per device: scans that were ``ok``, ``stale`` or ``fault``, and ``warnings``."""
    start_ns: int | None = None
    """UNIX time [ns] of the first scan's deadline (the MCAP record's log times count from it)."""


def describe_end(ended: str | None, reason: str = "") -> str:
    """How a run ended, in words: "ran its full duration", "stopped by SIGTERM",
    "ended by a fault: devices.force: overload"."""
    if ended == "duration":
        return "ran its full duration"
    if ended == "stopped":
        return f"stopped by {reason}" if reason else "stopped"
    if ended == "fault":
        return f"ended by a fault: {reason}" if reason else "ended by a fault"
    if ended == "refused":
        return f"refused: {reason}" if reason else "refused"
    return f"ended ({ended})"


def versions(assembly: Assembly) -> dict[str, str]:
    """hilsplc's version and that of every plugin distribution the station uses."""
    out = {"hilsplc": __version__}
    for spec in assembly.station.devices + assembly.station.blocks:
        out[spec.type.plugin.distribution] = spec.type.plugin.version
    return out


def replay_facts(assembly: Assembly) -> dict[str, Any]:
    """What ``hilsplc replay`` needs beyond ``signals`` (whose ``writer`` says which device wrote each
    input): ``replayable`` (bool), ``replay.inputs`` (the signals devices write, loaded from each row),
    ``replay.seed`` (the seed the blocks drew their generators from) and ``replay.not_replayable``
    (why not, or None)."""
    st = assembly.station
    why = None
    if not assembly.blocks:
        why = "the station has no blocks"
    elif st.record.format == "mcap":
        why = "record.format is mcap: a replay reads scan.csv (record.format csv or both)"
    elif st.record.every > 1 or any((t.record_every or 1) > 1 for t in st.tasks):
        why = "record.every (or a task's record_every) > 1: not every scan's inputs are recorded"
    comps: list[Any] = [*assembly.blocks, *assembly.devices]
    seed = comps[0].ctx.seed if comps else st.seed
    inputs = [s.name for s in assembly.image.signals if s.writer.startswith("devices.")]
    return {"replayable": why is None, "replay": {"inputs": inputs, "seed": seed, "not_replayable": why}}


def run_summary(assembly: Assembly, state: RunState, timing: RunTiming, base: Mapping[str, Any], *,
                running: bool, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The run summary; ``running`` for the one written at the start. ``base`` holds the caller's keys
    (the command, the seed); its ``overrides``, when given, are the ones reported (a replay reports the
    run's and the user's, not the device replacement it adds), and its ``replay`` keys stay beside
    the replay facts of this run."""
    st = assembly.station
    out: dict[str, Any] = dict(base)
    out.update({
        "station": st.name,
        "station_file": st.source,
        "station_hash": st.digest,
        "overrides": list(base.get("overrides", st.overrides)),  # a replay names the user's, not its own
        "resolved_station": st.resolved,
        "started": state.started,
        "clock": "virtual" if assembly.clock.virtual else "realtime",
        "period": st.main_period,
        "requested_duration": state.duration,
        "versions": versions(assembly),
        "signals": [{"name": s.name, "unit": s.unit, "writer": s.writer, "readers": list(s.readers)}
                    for s in assembly.image.signals],
    })
    facts = replay_facts(assembly)  # a replay's own facts (replay_of, the sets) stay beside these
    out["replayable"] = facts["replayable"]
    out["replay"] = {**(base.get("replay") or {}), **facts["replay"]}
    if running:
        out.update({"ended": None, "scans": 0})
        return out
    device_info, block_info = _facts(assembly.devices), _facts(assembly.blocks)
    out.update({
        "ended": state.ended,
        "reason": state.reason,
        "fault": state.fault,
        "exit_code": state.exit_code,
        "scans": state.scans,
        "start_ns": state.start_ns,
        "skipped_scans": timing.skipped,
        "record_every": (default_task(st.tasks).record_every if st.tasks else None) or st.record.every,
        "duration": round(state.t_last + st.main_period, 9) if state.scans else 0.0,
        "wall_time": round(time.monotonic() - state.wall0, 6),
        "timing": timing.summary(),
        "warnings": list(state.warnings),
        "device_counts": state.device_counts,
        "devices": device_info,
        "blocks": {name: facts for name, facts in block_info.items() if facts},
    })
    margin = getattr(assembly.clock, "facts", None)
    if margin is not None:  # the real-time clock: its spin margin (learned or fixed) over the run
        out["spin_margin"] = margin()
    out.update(extra or {})
    return out


def _facts(components: Sequence[Device] | Sequence[Block]) -> dict[str, Any]:
    """Each component's ``info()`` (an ``error`` entry for one that raises: it must not lose the summary)."""
    out: dict[str, Any] = {}
    for c in components:
        try:
            out[c.name] = dict(c.info())
        except Exception as exc:
            out[c.name] = {"error": f"{type(exc).__name__}: {exc}"}
    return out


def snapshot(assembly: Assembly, state: RunState, timing: RunTiming) -> dict[str, Any]:
    """The live status of a run (the observers' argument; see ``Executive``)."""
    late, exe = timing.lateness, timing.execution
    return {
        "state": "ended" if state.ended is not None else "running",
        "station": assembly.station.name,
        "clock": "virtual" if assembly.clock.virtual else "realtime",
        "period": assembly.station.main_period,
        "t": state.t_last,
        "duration": state.duration,
        "scans": state.scans,
        "overruns": timing.overruns,
        "skipped": timing.skipped,
        "lateness_p99_us": round(late.percentile(0.99) / 1e3, 3) if late.count else None,
        "execution_p99_us": round(exe.percentile(0.99) / 1e3, 3) if exe.count else None,
        "devices": {name: dict(c) for name, c in state.device_counts.items()},
        "warnings": list(state.warnings),
        "fault": None if state.fault is None else {"reason": state.fault.get("reason"),
                                                   "component": state.fault.get("component")},
        "ended": state.ended,
        "reason": state.reason,
        "exit_code": state.exit_code,
        "wall": round(time.monotonic() - state.wall0, 3),
        "pid": os.getpid(),
    }


def count_devices(assembly: Assembly, state: RunState, plan: Any) -> None:
    """Update ``state.device_counts``: per device the scans ``ok``/``stale``/``fault``, ``warnings``, and its
    ``state`` now (``OK``, ``STALE`` in the last scan, ``FAULT``) with its ``reason``; ``plan`` is the
    run's :class:`~hilsplc.scan.plan.ScanPlan` (None before the scan loop)."""
    scans, counts = state.scans, state.device_counts
    fault = state.fault.get("component") if state.fault else None
    for dev in assembly.devices:
        stale = plan.stale_total(dev.name) if plan is not None else 0
        scans = plan.scans_of(dev.name) if hasattr(plan, "scans_of") else state.scans  # its task's scans
        faulted = 1 if fault == f"devices.{dev.name}" else 0
        now = "FAULT" if faulted else ("STALE" if plan is not None and plan.stale_at(dev.name, scans - 1) else "OK")
        reason = {"FAULT": state.fault.get("reason") if state.fault else "",
                  "STALE": getattr(dev, "stale_reason", "") or ""}.get(now, "")
        counts[dev.name] = {"ok": max(scans - stale, 0), "stale": stale, "fault": faulted,
                            "warnings": int(getattr(dev, "warning_count", 0)), "state": now, "reason": reason or ""}


def online_facts(assembly: Assembly, online: Any, *, live: str | None, control: str | None) -> dict[str, Any]:
    """What a status snapshot adds for the online mode: every signal's ``values`` and ``units``, the
    ``forced`` signals, the tunable ``parameters``, the number of ``changes``, the ``online`` phase, the
    ``live`` server's URL and the ``control`` socket's name in the run directory (``online``: the run's
    :class:`~hilsplc.scan.online.Online`)."""
    image = assembly.image
    return {"values": dict(zip(image.names, image.values)), "units": dict(zip(image.names, image.units)),
            "forced": dict(online.forced), "parameters": online.values(), "changes": len(online.changes),
            "online": online.phase, "live": live, "control": control}

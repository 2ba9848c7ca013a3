"""The ``tasks:`` section: cyclic tasks at their own periods, on one base tick.

A station may declare tasks, as a PLC runtime does (CODESYS, TwinCAT)::

    scan:
      period: 1 ms            # the base tick: every task's period is a whole multiple of it
    tasks:
      fast: {period: 1 ms}
      hils: {period: 0.1 s, overrun: {max_consecutive: 3}}

and each device and block names its task (``task: fast``); one that names none runs in the
**default task**: the slowest one (the first declared of the slowest, when two share a period).
A station without ``tasks:`` is one task, ``scan.period`` its period, as it always was.

Rules checked here, each a :class:`~hilsplc.errors.StationError` at the line that breaks it:

* a task name is an identifier; ``period`` is a time within the bounds of ``scan.period``;
* every task's period is a whole multiple of ``scan.period`` (to 1e-9 of it);
* ``overrun`` is a mapping of the keys of ``scan.overrun``; the ones not given take
  ``scan.overrun``'s values;
* a component's ``task`` is a declared task; ``task`` without a ``tasks:`` section is refused.

The order of the tasks within a base tick (faster first, then declaration order) and the
signals that cross tasks are the scan's business (:mod:`hilsplc.scan.tasks`).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from hilsplc.contract.params import did_you_mean
from hilsplc.contract.units import value_in
from hilsplc.errors import StationError, UnitError
from hilsplc.station.yamlsrc import LocMap

TASK_KEYS = ("period", "overrun", "record_every")
IDENT_CHARS = "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_"


@dataclass(frozen=True)
class TaskSpec:
    """One declared task: its name, period [s], its ratio to the base tick and its overrun policy."""

    name: str
    period: float
    ticks: int
    """The period in base ticks (``period / scan.period``, a whole number)."""
    overrun: Any  # hilsplc.station.spec.OverrunPolicy (spec imports this module)
    order: int
    """Declaration order (0 first)."""
    record_every: int | None = None
    """Record every N-th scan of the task (None: ``record.every``)."""


def _identifier(name: str) -> bool:
    return bool(name) and not name[0].isdigit() and all(c in IDENT_CHARS for c in name)


def parse_tasks(raw: Any, base: float, overrun_default: Mapping[str, Any], where: LocMap,
                overrun_schema: Any, policy: Any) -> tuple[TaskSpec, ...]:
    """Validate the ``tasks:`` section ``raw`` (a LocMap) against the base tick ``base`` [s].

    ``overrun_default`` is ``scan.overrun`` validated; ``overrun_schema`` its schema and
    ``policy`` the OverrunPolicy class (both from :mod:`hilsplc.station.spec`)."""
    if not isinstance(raw, LocMap) or not raw:
        raise StationError("expected a mapping of task name: {period: TIME}, e.g. {fast: {period: 1 ms}, "
                           "hils: {period: 0.1 s}}", location=getattr(raw, "loc", where.loc), key="tasks")
    out = []
    for order, (name, body) in enumerate(raw.items()):
        key = f"tasks.{name}"
        if not isinstance(name, str) or not _identifier(name):
            raise StationError("a task name must be an identifier (letters, digits, '_'; not starting with a digit)",
                               location=raw.key_loc.get(name, raw.loc), key=key)
        if not isinstance(body, LocMap) or "period" not in body:
            raise StationError("expected a mapping with a 'period', e.g. {period: 1 ms}",
                               location=raw.where(name), key=key)
        for k in body:
            if k not in TASK_KEYS:
                raise StationError(f"unknown key{did_you_mean(str(k), TASK_KEYS)} (keys of a task: "
                                   f"{', '.join(TASK_KEYS)})", location=body.key_loc.get(k, body.loc), key=f"{key}.{k}")
        try:
            period = value_in(body["period"], "s")
        except UnitError as exc:
            raise StationError(str(exc), location=body.where("period"), key=f"{key}.period") from None
        if not 1e-3 <= period <= 10.0:
            raise StationError(f"a task period must be from 1 ms to 10 s, got {period:g} s",
                               location=body.where("period"), key=f"{key}.period")
        ticks = round(period / base)
        if ticks < 1 or abs(ticks * base - period) > 1e-9 * period:
            raise StationError(f"{period:g} s is not a whole multiple of the base tick scan.period = {base:g} s "
                               f"({period / base:.6g} ticks): make scan.period a common divisor of the task periods",
                               location=body.where("period"), key=f"{key}.period")
        ov_raw = body.get("overrun")
        ov = dict(overrun_default)
        if ov_raw:
            if not isinstance(ov_raw, Mapping):
                raise StationError("expected a mapping (the keys of scan.overrun)", location=body.where("overrun"),
                                   key=f"{key}.overrun")
            ov.update(overrun_schema.validate({**overrun_default, **ov_raw}, prefix=f"{key}.overrun",
                                              where=ov_raw, what="keys of this section"))
        every = body.get("record_every")
        if every is not None and (not isinstance(every, int) or isinstance(every, bool) or not 1 <= every <= 10**6):
            raise StationError(f"expected a whole number of scans from 1 to 1000000, got {every!r}",
                               location=body.where("record_every"), key=f"{key}.record_every")
        out.append(TaskSpec(name, ticks * base, ticks,
                            policy(ov["max_consecutive"], ov["max_scan_periods"], ov["grace_scans"]), order, every))
    return tuple(out)


def default_task(tasks: tuple[TaskSpec, ...]) -> TaskSpec:
    """The task of the components that name none: the slowest (the first declared among equals)."""
    return max(tasks, key=lambda t: (t.period, -t.order))


def task_of(raw: LocMap, tasks: tuple[TaskSpec, ...] | None, key: str) -> TaskSpec | None:
    """The task a component's ``raw`` mapping names (``task:``), its default, or None without tasks."""
    if "task" not in raw:
        return default_task(tasks) if tasks else None
    name = raw["task"]
    if not tasks:
        raise StationError("'task' needs a tasks: section that declares it (e.g. tasks: {fast: {period: 1 ms}})",
                           location=raw.where("task"), key=f"{key}.task")
    for t in tasks:
        if t.name == name:
            return t
    names = [t.name for t in tasks]
    raise StationError(f"unknown task {name!r}{did_you_mean(str(name), names)} (tasks: {', '.join(names)})",
                       location=raw.where("task"), key=f"{key}.task")


def describe_tasks(tasks: tuple[TaskSpec, ...]) -> str:
    """``fast 0.001 s (1 tick), hils 0.1 s (100 ticks, default)``: the tasks, faster first."""
    main = default_task(tasks)
    return ", ".join(f"{t.name} {t.period:g} s ({t.ticks} tick{'s' if t.ticks != 1 else ''}"
                     f"{', default' if t is main else ''})" for t in sorted(tasks, key=lambda t: (t.period, t.order)))


def resolved_tasks(tasks: tuple[TaskSpec, ...]) -> dict[str, Any]:
    """The ``tasks`` section of the resolved station (plain data)."""
    return {t.name: {"period": t.period, "ticks": t.ticks,
                     **({"record_every": t.record_every} if t.record_every else {}),
                     "overrun": {"max_consecutive": t.overrun.max_consecutive,
                                 "max_scan_periods": t.overrun.max_scan_periods,
                                 "grace_scans": t.overrun.grace_scans}} for t in tasks}


__all__ = ["TaskSpec", "default_task", "describe_tasks", "parse_tasks", "resolved_tasks", "task_of"]

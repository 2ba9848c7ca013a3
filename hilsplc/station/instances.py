"""The devices and blocks of a station file: type, parameters, wiring and the common keys.

:func:`instances` validates the ``devices:`` or ``blocks:`` section: each instance name is
an identifier, its ``type`` is a registered type, its parameters go through the type's schema,
and the common keys are checked: ``signals`` (port -> signal name), and for devices
``stale_limit`` (scans, a time, or null; see :func:`stale_scans`), ``safe_timeout`` (the
deadline of each stopping step, see :mod:`hilsplc.scan.lifecycle`) and ``max_warnings`` (the
largest share of scans with a warning over a window before the run faults, see
:class:`WarningLimit`).
"""
from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from hilsplc.contract.component import Device
from hilsplc.contract.params import did_you_mean
from hilsplc.contract.text import bad_char
from hilsplc.contract.units import value_in
from hilsplc.errors import Location, StationError, UnitError
from hilsplc.station.registry import Registry, TypeInfo
from hilsplc.station.tasks import TaskSpec, task_of
from hilsplc.station.yamlsrc import LocMap

INSTANCE_KEYS_DEVICE = ("type", "signals", "stale_limit", "safe_timeout", "max_warnings", "task")
INSTANCE_KEYS_BLOCK = ("type", "signals", "task")
DEFAULT_STALE_LIMIT = 3
"""Consecutive STALE scans a device may return before the run faults, at least (see :func:`stale_scans`)."""
IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
"""What an instance name must be: it becomes a key (``devices.NAME``) and a CSV column."""
DEFAULT_STALE_TIME = 0.1
"""... or this much time [s] of them, whichever is longer."""


@dataclass(frozen=True)
class WarningLimit:
    """``max_warnings: {per_scan: 0.1, window: 10 s}``: the run faults when, over the last
    ``window`` seconds of station time, the device reported more than ``per_scan`` warnings per
    scan (``Device.warn``: corrupt frames, retries, bus errors). Checked about once a second."""

    per_scan: float
    window: float = 10.0


def _warning_limit(raw: Any, where: LocMap, key: str) -> WarningLimit:
    if not isinstance(raw, Mapping) or set(raw) - {"per_scan", "window"} or "per_scan" not in raw:
        raise StationError("expected {per_scan: FRACTION, window: TIME}, e.g. {per_scan: 0.1, window: 10 s}",
                           location=where.where("max_warnings"), key=key)
    try:
        per_scan = value_in(raw["per_scan"], "1")
        window = value_in(raw.get("window", 10.0), "s")
    except UnitError as exc:
        raise StationError(str(exc), location=where.where("max_warnings"), key=key) from None
    if not (per_scan >= 0 and 0 < window <= 3600):
        raise StationError(f"per_scan must be >= 0 and window from 0 to 1 h, got {per_scan:g} and {window:g} s",
                           location=where.where("max_warnings"), key=key)
    return WarningLimit(per_scan, window)


@dataclass(frozen=True)
class InstanceSpec:
    """One device or block of the station, validated against its type's schema."""

    kind: str  # "device" | "block"
    name: str
    type: TypeInfo
    params: Mapping[str, Any]
    signals: Mapping[str, str]  # port -> signal name (ports not listed keep their own name)
    stale_limit: int | None  # None: a device may stay stale for ever (it faults by its own timeout)
    location: Location
    raw: LocMap
    safe_timeout: float | None = None
    """Devices: the deadline [s] of each stopping step, overriding the type's ``SAFE_TIMEOUT``."""
    max_warnings: WarningLimit | None = None
    """Devices: fault the run when the device's warnings exceed this (None: never)."""
    task: TaskSpec | None = None
    """The task it runs in (:mod:`hilsplc.station.tasks`); None for a station without ``tasks:``."""

    @property
    def period(self) -> float | None:
        """Its task's period [s], or None without tasks (then ``scan.period``)."""
        return self.task.period if self.task is not None else None

    @property
    def stop_deadline(self) -> float:
        """The deadline [s] of each of this device's stopping steps (``safe_timeout`` or the type's)."""
        if self.safe_timeout is not None:
            return self.safe_timeout
        cls = self.type.cls
        return float(cls.SAFE_TIMEOUT if issubclass(cls, Device) else Device.SAFE_TIMEOUT)


def stale_scans(value: Any, period: float) -> int | None:
    """A device's ``stale_limit`` in scans: a whole number of scans, a time (``50 ms``: the scans
    that fit in it, at least 1), ``None`` (no limit), or absent (:data:`DEFAULT_STALE_LIMIT` scans
    or :data:`DEFAULT_STALE_TIME`, whichever is longer, so the default makes sense at any period).
    Raises ``ValueError`` for anything else."""
    if value is _ABSENT:
        return max(DEFAULT_STALE_LIMIT, math.ceil(DEFAULT_STALE_TIME / period - 1e-9))
    if value is None:
        return None
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 0:
            raise ValueError("expected a whole number of scans >= 0")
        return value
    seconds = value_in(value, "s")
    if not seconds > 0:
        raise ValueError(f"expected a time > 0, got {seconds:g} s")
    return max(1, math.floor(seconds / period + 1e-9))


_ABSENT = object()


def station_types(sec: Mapping[str, Any], kind: str) -> list[tuple[str, str]]:
    """The ``(kind, type name)`` of every instance of a section, as written (for :meth:`Registry.require`)."""
    return [(kind, raw["type"]) for raw in sec.values()
            if isinstance(raw, Mapping) and isinstance(raw.get("type"), str)]


def instances(sec: LocMap, section: str, registry: Registry, period: float,
              tasks: tuple[TaskSpec, ...] | None = None) -> tuple[InstanceSpec, ...]:
    """The instances of section ``sec`` (``section``: ``"devices"`` or ``"blocks"``), validated; with
    ``tasks``, each in the task its ``task:`` names (or the default one), its stale limit in its task's scans."""
    kind = "device" if section == "devices" else "block"
    registry.require(station_types(sec, kind))  # a lazy registry loads the plugins they need first
    table = registry.devices if kind == "device" else registry.blocks
    reserved = INSTANCE_KEYS_DEVICE if kind == "device" else INSTANCE_KEYS_BLOCK
    out = []
    for name, raw in sec.items():
        key = f"{section}.{name}"
        if not IDENTIFIER.fullmatch(name):
            raise StationError("an instance name must be an identifier (letters, digits, '_'; not starting "
                               "with a digit): it becomes a key and a CSV column",
                               location=sec.key_loc.get(name, sec.loc), key=key)
        if not isinstance(raw, LocMap):
            raise StationError("expected a mapping with a 'type' key", location=sec.where(name), key=key)
        if "type" not in raw:
            raise StationError("missing 'type'", location=raw.loc, key=key)
        type_name = raw["type"]
        conflict = registry.conflict(kind, type_name) if isinstance(type_name, str) else None
        if conflict is not None:
            raise StationError(str(conflict), location=raw.where("type"), key=f"{key}.type")
        if not isinstance(type_name, str) or type_name not in table:
            extra = ""
            if registry.broken:
                extra = "; plugins that failed to load: " + "; ".join(str(e) for e in registry.broken)
            raise StationError(f"unknown {kind} type {type_name!r}{did_you_mean(str(type_name), table)} "
                               f"(see 'hilsplc plugins'){extra}", location=raw.where("type"), key=f"{key}.type")
        info = table[type_name]
        params = info.cls.schema().validate(raw, prefix=key, where=raw, reserved=reserved)
        signals_raw = raw.get("signals") or {}
        if not isinstance(signals_raw, Mapping) or not all(
                isinstance(k, str) and isinstance(v, str) and not bad_char(v, key=True)
                for k, v in signals_raw.items()):
            raise StationError("expected a mapping of port: signal name (no line breaks or control characters)",
                               location=raw.where("signals"), key=f"{key}.signals")
        task = task_of(raw, tasks, key)
        try:
            stale_limit = stale_scans(raw.get("stale_limit", _ABSENT), task.period if task is not None else period)
        except (ValueError, UnitError) as exc:
            raise StationError(f"{exc}: expected a whole number of scans >= 0, a time such as 50 ms, or null "
                               "(no limit)", location=raw.where("stale_limit"), key=f"{key}.stale_limit") from None
        safe_timeout = None
        if "safe_timeout" in raw:
            try:
                safe_timeout = value_in(raw["safe_timeout"], "s")
            except UnitError as exc:
                raise StationError(str(exc), location=raw.where("safe_timeout"), key=f"{key}.safe_timeout") from None
            if not 0.01 <= safe_timeout <= 600:
                raise StationError(f"must be from 10 ms to 10 min, got {safe_timeout:g} s",
                                   location=raw.where("safe_timeout"), key=f"{key}.safe_timeout")
        limit = _warning_limit(raw["max_warnings"], raw, f"{key}.max_warnings") if "max_warnings" in raw else None
        out.append(InstanceSpec(kind, name, info, params, dict(signals_raw), stale_limit, raw.loc, raw, safe_timeout,
                                limit, task))
    return tuple(out)



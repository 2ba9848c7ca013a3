"""The one error hierarchy of hilsplc.

::

    HilsError                      base of every error hilsplc raises on purpose
    +-- UsageError                 a command line is invalid: option, value, path (exit 2)
    +-- StationError               a station file or --set value is invalid (exit 2)
    |     carries: source (file or "--set"), line, column, key path
    |   +-- WiringError            signals read but never written, written twice, unit mismatch
    +-- UnitError (also ValueError) a unit is unknown, or a quantity cannot be converted
    +-- PluginError                a plugin failed to load or registers something invalid
    |     carries: plugin name, distribution, version
    |   +-- TypeConflictError      two or more plugins provide one type name (the type is unusable)
    |         carries: the kind, the type name, every provider (plugin, distribution, version)
    +-- DeviceError                a device could not do what was asked (open, configure, I/O)
    |     carries: device instance name
    |   +-- NotConfirmedError      a safe output was not sent, or not confirmed where the protocol can
    +-- FaultError                 the executive stopped the run for a fault (exit 3)
    |     carries: the reason, and the component that caused it
    +-- RecordError                a run directory cannot be created or written
    +-- CompareError               a run directory cannot be read or compared (analysis)
    +-- StabilityError             a station cannot be linearised (analysis)

Every message names where the problem came from; the CLI prints ``str(err)``
and never a traceback for these. Exit statuses: 2 for UsageError, StationError
(and so WiringError), UnitError in a station, PluginError; 3 for a fault.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Location:
    """Where a value came from: a file (1-based line and column) or a command-line option."""

    source: str
    line: int | None = None
    column: int | None = None

    def __str__(self) -> str:
        if self.line is None:
            return self.source
        if self.column is None:
            return f"{self.source}:{self.line}"
        return f"{self.source}:{self.line}:{self.column}"


class HilsError(Exception):
    """Base of every error raised on purpose by hilsplc and its plugins."""


class UsageError(HilsError):
    """A command line is invalid (an option's value, a path): exit status 2.

    ``str()`` reads ``OPTION: message`` when the option is known.
    """

    def __init__(self, message: str, *, option: str | None = None):
        self.message = message
        self.option = option
        super().__init__(f"{option}: {message}" if option else message)


class StationError(HilsError):
    """A station file (or a ``--set`` override of it) is invalid.

    ``str()`` reads ``FILE:LINE:COL: KEY: message``.
    """

    def __init__(self, message: str, *, location: Location | None = None, key: str | None = None):
        self.message = message
        self.location = location
        self.key = key
        super().__init__(str(self))

    def __str__(self) -> str:
        parts = []
        if self.location is not None:
            parts.append(str(self.location))
        if self.key:
            parts.append(self.key)
        parts.append(self.message)
        return ": ".join(parts)


class WiringError(StationError):
    """The station's signal wiring is inconsistent (checked before the first scan)."""


class PluginError(HilsError):
    """A plugin could not be loaded, or registered something invalid."""

    def __init__(self, message: str, *, plugin: str | None = None, distribution: str | None = None,
                 version: str | None = None):
        self.plugin = plugin
        self.distribution = distribution
        self.version = version
        where = ""
        if plugin is not None:
            dist = f" from {distribution} {version or ''}".rstrip() if distribution else ""
            where = f"plugin {plugin!r}{dist}: "
        super().__init__(where + message)


class TypeConflictError(PluginError):
    """Two or more plugins provide one type name: the type is unusable until all but one are gone.

    ``providers`` are ``(plugin, distribution, version)`` triples, in load order. The error names
    no single plugin (``plugin`` is None): every provider is in the message.
    """

    def __init__(self, kind: str, type_name: str, providers: tuple[tuple[str, str, str], ...]):
        self.kind = kind
        self.type_name = type_name
        self.providers = providers
        who = " and ".join(f"plugin {p!r} ({d} {v})" for p, d, v in providers)
        names = ", ".join(p for p, _, _ in providers)
        super().__init__(f"{kind} type {type_name!r} is provided by {who}: the type is unusable until all but "
                         f"one of them are uninstalled or disabled (HILSPLC_DISABLE_PLUGINS, entry-point "
                         f"names: {names})")


class DeviceError(HilsError):
    """A device failed to open, configure or talk to its hardware."""

    def __init__(self, device: str, message: str):
        self.device = device
        self.message = message
        super().__init__(f"device {device!r}: {message}")


class NotConfirmedError(DeviceError):
    """A device's ``on_safe()`` could not confirm its safe output: the frame or command was not sent
    (the adapter refused it, the bus is gone), or the protocol's confirmation never came.

    Raised from ``on_safe()`` instead of returning: the shutdown then reports the device's ``safe``
    step as ``NOT confirmed: <message>`` (``summary.json``'s ``safe_state``), the run is a fault, and
    neither ``hilsplc run`` nor ``hilsplc safe`` counts the device as safe."""


class FaultError(HilsError):
    """The run was ended by a fault; safe outputs have been (or are being) written."""

    def __init__(self, reason: str, *, component: str | None = None):
        self.reason = reason
        self.component = component
        super().__init__(f"{component}: {reason}" if component else reason)


class UnitError(HilsError, ValueError):
    """A unit is unknown, or a quantity cannot be converted to the unit asked for.

    Also a ``ValueError``, so parameter parsers that catch ``ValueError`` keep working.
    """


class RecordError(HilsError):
    """The run directory cannot be created or written."""


class CompareError(HilsError):
    """A run directory cannot be read or compared."""


class StabilityError(HilsError):
    """The station cannot be linearised (no model and no record, no operating point)."""

"""Logging that fits a terminal and journald: one setup, per-plugin loggers, rate-limited warnings.

:func:`configure_logging` installs the one stderr handler of the process on the root logger
(calling it again replaces it):

* each line is ``hilsplc: LEVEL: message``, and ``hilsplc: LEVEL: LOGGER: message`` for any
  logger other than ``hilsplc`` itself (a plugin's, a library's), so every line names its source;
* on a terminal the level is coloured (unless ``NO_COLOR`` is set) and the line first clears the
  live status line (``\\r`` + clear-to-end); when stderr is not a terminal there is neither colour
  nor ``\\r``; when stderr is journald's stream (``$JOURNAL_STREAM`` names it) each line starts
  with its syslog priority (``<4>`` for a warning), so ``journalctl -p warning`` works;
* the root level is the station's ``log.level`` (default ``warning``), lowered to ``info`` by
  ``-v``; third-party library loggers (:data:`QUIET_LIBRARIES`: ``canopen``, ``can``) are set to
  ``warning`` so their chatter stays off stderr unasked; the station's ``log.loggers`` sets any
  logger's level by name and wins over both.

A plugin component logs through ``self.log`` (:attr:`hilsplc.Component.log`), the logger
``hilsplc.<plugin>.<instance>`` given by :func:`component_logger`, where ``<plugin>`` is the
entry-point name of the plugin that provides the class (``hilsplc.serial_scale.scale``): a
station raises or lowers one plugin with ``log: {loggers: {hilsplc.serial_scale: debug}}``.

:class:`RateLimitedLog` logs at most one message per key per interval (10 s by default); the
next message let through says how many were suppressed in between, and :meth:`~RateLimitedLog.flush`
reports what is still pending (at the end of a run).
"""
from __future__ import annotations

import functools
import logging
import os
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from types import MappingProxyType
from typing import Any, TextIO

from hilsplc.errors import StationError

LEVELS = ("debug", "info", "warning", "error", "critical")
"""The level names a station may use (``log.level``, the values of ``log.loggers``)."""

QUIET_LIBRARIES = ("canopen", "can")
"""Third-party loggers set to WARNING unless the station's ``log.loggers`` says otherwise."""

_SYSLOG_PRIORITY = {logging.DEBUG: 7, logging.INFO: 6, logging.WARNING: 4, logging.ERROR: 3, logging.CRITICAL: 2}
_COLOUR = {logging.WARNING: "\033[33m", logging.ERROR: "\033[31m", logging.CRITICAL: "\033[1;31m"}
CLEAR_LINE = "\r\033[K"
"""Carriage return and clear-to-end-of-line: what a terminal line starts with to replace the live status line."""


@dataclass(frozen=True)
class LogSpec:
    """The station's ``log`` section: the root level and per-logger levels (names as in :data:`LEVELS`)."""

    level: str = "warning"
    loggers: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))


def log_spec(values: Mapping[str, Any], raw: Any, prefix: str = "log") -> LogSpec:
    """A :class:`LogSpec` from the validated ``log`` section ``values`` (``level``, ``loggers``).

    ``raw`` is the section as parsed (a LocMap: it locates errors). Every value of ``loggers``
    must be a level name; anything else is a :class:`StationError` at that value.
    """
    loggers = values.get("loggers") or {}
    out: dict[str, str] = {}
    for name, level in loggers.items():
        if not isinstance(level, str) or level.lower() not in LEVELS:
            where = loggers.where(name) if hasattr(loggers, "where") else (raw.loc if raw is not None else None)
            raise StationError(f"expected a level, one of {', '.join(LEVELS)}, got {level!r}", location=where,
                               key=f"{prefix}.loggers.{name}")
        out[str(name)] = level.lower()
    return LogSpec(values.get("level", "warning"), MappingProxyType(out))


def _is_journal(stream: TextIO) -> bool:
    """Whether ``stream`` is the journald stream that ``$JOURNAL_STREAM`` (``DEV:INODE``) names."""
    want = os.environ.get("JOURNAL_STREAM", "")
    try:
        st = os.fstat(stream.fileno())
    except (OSError, ValueError, AttributeError):
        return False
    return bool(want) and want == f"{st.st_dev}:{st.st_ino}"


def _is_tty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


class LineFormatter(logging.Formatter):
    """``hilsplc: LEVEL: [LOGGER: ]message``, with a syslog priority prefix, colour and line clearing on request."""

    def __init__(self, *, journal: bool = False, tty: bool = False, colour: bool = False):
        super().__init__()
        self.journal, self.tty, self.colour = journal, tty, colour

    def format(self, record: logging.LogRecord) -> str:
        level = record.levelname
        if self.colour and record.levelno in _COLOUR:
            level = f"{_COLOUR[record.levelno]}{level}\033[0m"
        source = "" if record.name in ("hilsplc", "root") else f"{record.name}: "
        text = f"hilsplc: {level}: {source}{record.getMessage()}"
        if record.exc_info:
            text += "\n" + self.formatException(record.exc_info)
        if self.journal:
            text = f"<{_SYSLOG_PRIORITY.get(record.levelno, 6)}>{text}"
        elif self.tty:
            text = CLEAR_LINE + text
        return text


_HANDLER_MARK = "_hilsplc_handler"
_configured_levels: dict[str, int] = {}


def configure_logging(verbose: bool, station_log: LogSpec | None = None, *, stream: TextIO | None = None) -> None:
    """Set up the process's logging (see the module docstring); may be called again, e.g. once the station is read.

    ``verbose`` (``-v``) lowers the root level to INFO at least. ``station_log`` is the station's ``log`` section.
    """
    spec = station_log or LogSpec()
    out = stream if stream is not None else sys.stderr
    root = logging.getLogger()
    for h in list(root.handlers):
        if getattr(h, _HANDLER_MARK, False):
            root.removeHandler(h)
    handler = logging.StreamHandler(out)
    journal, tty = _is_journal(out), _is_tty(out)
    handler.setFormatter(LineFormatter(journal=journal, tty=tty and not journal,
                                       colour=tty and not journal and not os.environ.get("NO_COLOR")))
    setattr(handler, _HANDLER_MARK, True)
    root.addHandler(handler)
    level = logging.getLevelName(spec.level.upper())
    root.setLevel(min(level, logging.INFO) if verbose else level)
    for name in list(_configured_levels):  # forget what an earlier call set
        logging.getLogger(name).setLevel(logging.NOTSET)
    _configured_levels.clear()
    wanted = {name: logging.WARNING for name in QUIET_LIBRARIES}
    wanted.update({name: logging.getLevelName(lv.upper()) for name, lv in spec.loggers.items()})
    for name, lv in wanted.items():
        logging.getLogger(name).setLevel(lv)
        _configured_levels[name] = lv


@functools.cache
def _plugin_packages() -> tuple[tuple[str, str], ...]:
    """(package, entry-point name) of every installed hilsplc plugin, longest package first."""
    pairs = []
    for ep in metadata.entry_points(group="hilsplc"):
        module = ep.value.split(":")[0].strip()
        package = module.rpartition(".")[0] or module
        pairs.append((package, ep.name))
    return tuple(sorted(pairs, key=lambda p: -len(p[0])))


def plugin_name(cls: type) -> str:
    """The entry-point name of the plugin whose package holds ``cls``, else the first part of its ``TYPE``."""
    module = cls.__module__
    for package, name in _plugin_packages():
        if module == package or module.startswith(package + "."):
            return name
    type_name = str(getattr(cls, "TYPE", "") or "")
    return type_name.partition(".")[0] or module.partition(".")[0]


def component_logger(cls: type, instance: str) -> logging.Logger:
    """The logger ``hilsplc.<plugin>.<instance>`` of a component (see :func:`plugin_name`)."""
    return logging.getLogger(f"hilsplc.{plugin_name(cls)}.{instance}")


class RateLimitedLog:
    """At most one message per key every ``interval`` seconds of ``clock`` time on ``logger``.

    A message that is let through after some were suppressed ends with ``(N more suppressed)``.
    Cheap when suppressing (a dict look-up and a clock read); never raises for a bad format.
    """

    def __init__(self, logger: logging.Logger, interval: float = 10.0, *,
                 clock: Callable[[], float] = time.monotonic):
        self.logger, self.interval, self.clock = logger, interval, clock
        self._next: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def log(self, level: int, key: str, msg: str, *args: Any) -> bool:
        """Log ``msg % args`` under ``key`` unless one was logged less than ``interval`` ago; True if logged."""
        now = self.clock()
        if now < self._next.get(key, -float("inf")):
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return False
        self._next[key] = now + self.interval
        n = self._suppressed.pop(key, 0)
        try:
            text = msg % args if args else msg
        except (TypeError, ValueError):
            text = f"{msg} {args!r}"
        self.logger.log(level, "%s%s", text, f" ({n} more suppressed)" if n else "")
        return True

    def warning(self, key: str, msg: str, *args: Any) -> bool:
        return self.log(logging.WARNING, key, msg, *args)

    def suppressed(self, key: str) -> int:
        """Messages under ``key`` suppressed since the last one logged."""
        return self._suppressed.get(key, 0)

    def flush(self, level: int = logging.WARNING) -> None:
        """Log one line per key with suppressed messages still unreported, and forget them."""
        for key, n in sorted(self._suppressed.items()):
            if n:
                self.logger.log(level, "%s: %d more suppressed", key, n)
        self._suppressed.clear()

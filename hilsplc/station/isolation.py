"""A plugin's import, bounded: it can neither end nor hang the process that loads it.

Contract: :func:`bounded_import` runs the import in a daemon thread and returns its result, re-raises
what it raised (any ``BaseException``: the caller decides; the registry makes every one a broken
plugin), or raises :class:`ImportHung` when it has not finished in time; the thread is then left
behind, a daemon, which cannot keep the process alive. Configure-time only.
"""
from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from typing import Any

from hilsplc.errors import UsageError

IMPORT_TIMEOUT = 10.0
"""Seconds a plugin's import may take (``HILSPLC_PLUGIN_TIMEOUT`` overrides it) before the plugin is
reported as broken (its import hangs) and the command goes on without it."""

POLL = 0.05
"""Seconds between two calls of ``interrupt`` while an import is awaited."""


def import_timeout() -> float:
    """:data:`IMPORT_TIMEOUT`, or ``HILSPLC_PLUGIN_TIMEOUT`` (seconds, > 0) when it is set."""
    text = os.environ.get("HILSPLC_PLUGIN_TIMEOUT", "").strip()
    if not text:
        return IMPORT_TIMEOUT
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise UsageError(f"must be a positive number of seconds, got {text!r}", option="HILSPLC_PLUGIN_TIMEOUT")
    return value


class ImportHung(Exception):
    """The import did not finish in time (``str()``: the time allowed, e.g. ``"10 s"``)."""


def bounded_import(load: Callable[[], Any], label: str, timeout: float,
                   interrupt: Callable[[], None] | None = None) -> Any:
    """``load()`` (a plugin's import) in a daemon thread: its result, or what it raised (any
    ``BaseException``, re-raised here as it was); :class:`ImportHung` when it has not finished after
    ``timeout`` seconds (the thread is left behind, a daemon: it cannot keep the process alive).
    ``interrupt()`` is called every :data:`POLL` seconds while waiting (what it raises goes through)."""
    box: dict[str, Any] = {}
    done = threading.Event()

    def target() -> None:
        try:
            box["obj"] = load()
        except BaseException as exc:  # re-raised in the caller's thread: the caller decides
            box["exc"] = exc
        finally:
            done.set()

    threading.Thread(target=target, name=f"hilsplc-import-{label}", daemon=True).start()
    deadline = time.monotonic() + timeout
    while not done.wait(POLL):
        if interrupt is not None:
            interrupt()
        if time.monotonic() >= deadline:
            raise ImportHung(f"{timeout:g} s")
    if "exc" in box:
        raise box["exc"]
    return box["obj"]

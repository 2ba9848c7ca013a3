"""Helpers for testing blocks and devices outside a station (for plugin authors too).

``standalone(cls, period=0.1, **params)`` validates ``params`` against the type's schema
(exactly as a station file would be), builds the instance with a virtual clock, binds it
to a fresh process image holding just its own ports, calls ``reset()`` for a block, and
returns ``(instance, image, slots)``: write inputs with ``image[slots["F_hat"]] = ...``,
call ``update(t)`` (or ``read``/``write``), read outputs the same way.

``wait_until(condition, timeout)`` polls a condition until a deadline, for tests that wait for
something another thread or process does (an emulator's reply, a run's first rows): never a
fixed sleep, and a clear failure when the deadline passes.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .clock import VirtualClock
from .component import Block, Component, Context, Device


def standalone(cls: type[Component], period: float = 0.1, *, name: str = "b", seed: int = 0,
               clock: Any = None, lookup: Callable[[str], Device] | None = None,
               **params: Any) -> tuple[Any, list[float], dict[str, int]]:
    """Build one block or device on its own; see the module docstring."""
    kind = "devices" if issubclass(cls, Device) else "blocks"
    p = cls.schema().validate(params, prefix=f"{kind}.{name}")
    ctx = Context(name=name, period=period, clock=clock or VirtualClock(), seed=seed, station_dir=Path("."),
                  lookup=lookup or (lambda n: None))  # type: ignore[arg-type, return-value]  # alone: no device to find
    comp = cls(name, p, ctx)
    ports = comp.ports()
    names = list(dict.fromkeys(list(ports.reads) + list(ports.writes)))
    slots = {n: i for i, n in enumerate(names)}
    image = [0.0] * len(names)
    comp.bind(image, slots)
    if isinstance(comp, Block):
        comp.reset()
    return comp, image, slots


def wait_until(condition: Callable[[], Any], timeout: float = 5.0, *, interval: float = 0.005,
               what: str | Callable[[], str] = "") -> Any:
    """Call ``condition()`` every ``interval`` seconds until it returns a true value; return that value.

    Raises ``AssertionError`` (a test failure) when ``timeout`` seconds of wall time pass first,
    saying ``what`` was awaited (a string, or a callable giving one at failure time, e.g. the
    state seen last). The condition is always called once more at the deadline.
    """
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= deadline:
            value = condition()
            if value:
                return value
            text = what() if callable(what) else what
            raise AssertionError(f"not reached within {timeout:g} s: {text or condition!r}")
        time.sleep(interval)

"""Helpers for testing blocks and devices outside a station (for plugin authors too).

``standalone(cls, period=0.1, **params)`` validates ``params`` against the type's schema
(exactly as a station file would be), builds the instance with a virtual clock, binds it
to a fresh process image holding just its own ports, calls ``reset()`` for a block, and
returns ``(instance, image, slots)``: write inputs with ``image[slots["F_hat"]] = ...``,
call ``update(t)`` (or ``read``/``write``), read outputs the same way.
"""
from __future__ import annotations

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
                  lookup=lookup or (lambda n: None))  # type: ignore[arg-type, return-value]
    comp = cls(name, p, ctx)
    ports = comp.ports()
    names = list(dict.fromkeys(list(ports.reads) + list(ports.writes)))
    slots = {n: i for i, n in enumerate(names)}
    image = [0.0] * len(names)
    comp.bind(image, slots)
    if isinstance(comp, Block):
        comp.reset()
    return comp, image, slots

"""What a station gives its components: their ports' description and their build context.

Both are re-exported by :mod:`hilsplc.contract.component` (and :mod:`hilsplc`).
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hilsplc.contract.clock import Clock

__all__ = ["Context", "Ports"]


@dataclass(frozen=True)
class Ports:
    """Signals a component reads from and writes to the process image: port name -> unit."""

    reads: Mapping[str, str] = field(default_factory=dict)
    writes: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Context:
    """What the station gives a component when it is built.

    ``period`` is the scan period [s] (of the component's task, in a station with ``tasks:``);
    ``clock`` the station's clock (read time only
    through it; its ``now()`` has an arbitrary origin: use it for intervals and timeouts.
    The scan time ``t`` that ``read``/``update``/``write`` receive starts at 0 with the first
    scan and is ``k * period`` for slot ``k``); ``seed`` the run's random seed (derive
    per-component generators from it); ``station_dir`` the folder of the station file (for
    relative paths); ``lookup`` returns another device of the station by instance name (valid
    from ``link`` on; :meth:`Component.resource` is the checked way to use it); ``devices``
    returns every device of the station by name (for error messages).
    """

    name: str
    period: float
    clock: Clock
    seed: int
    station_dir: Path
    lookup: Callable[[str], Any]  # a Device (typed Any: component.py imports this module)
    source: str = ""
    devices: Callable[[], Mapping[str, Any]] = lambda: {}

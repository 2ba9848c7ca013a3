"""The contracts of the two kinds of station components: devices and blocks.

A **device** talks to one piece of hardware (or its simulation). Its lifecycle is

    __init__ -> configure() -> activate() -> [read()/write() every scan] -> safe() -> deactivate() -> close()

``close()`` is idempotent and is called on every exit path, even when an earlier
step failed. ``safe()`` drives the hardware to its safe state (motors stopped,
outputs at their defaults); the executive calls it on every stop, normal or not,
before ``deactivate()``. A device reports status; it never decides policy.

A **block** is one computation step of the scan: it declares the signals it reads
and writes and ``update()`` runs once per scan, in station order.

Both declare their ports (signals, with units) and get bound, before ``configure``
(so a device may already put an initial value into the image in ``configure`` or
``activate``), to slots of the process image: ``self.image`` is the image's list of floats and
``self.slot[port]`` the index of the signal wired to ``port``. Per-scan methods must
not allocate heavily, log, call pluggy, or block without a timeout: resolve
everything they need in ``configure``/``activate``/``on_bind``.
"""
from __future__ import annotations

import enum
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, ClassVar

from .params import Param, Schema

if TYPE_CHECKING:
    from .clock import Clock


class Status(enum.IntEnum):
    """What a device's ``read``/``write`` returns. The executive decides what follows."""

    OK = 0
    """Fresh data read / outputs written."""
    STALE = 1
    """No new data this scan; the image keeps the last value. Counted by the executive,
    which faults the run after the device's ``stale_limit`` consecutive stale scans."""
    FAULT = 2
    """The device is in fault; ``fault_reason`` says why. The executive faults the run."""


@dataclass(frozen=True)
class Ports:
    """Signals a component reads from and writes to the process image: port name -> unit."""

    reads: Mapping[str, str] = field(default_factory=dict)
    writes: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Context:
    """What the station gives a component when it is built.

    ``period`` is the scan period [s]; ``clock`` the station's clock (read time only
    through it; its ``now()`` has an arbitrary origin: use it for intervals and timeouts.
    The scan time ``t`` that ``read``/``update``/``write`` receive starts at 0 with the first
    scan and is ``k * period`` for slot ``k``); ``seed`` the run's random seed (derive per-component generators from it);
    ``station_dir`` the folder of the station file (for relative paths); ``lookup``
    returns another device of the station by instance name (valid from ``configure`` on).
    """

    name: str
    period: float
    clock: "Clock"
    seed: int
    station_dir: Path
    lookup: Callable[[str], "Device"]
    source: str = ""


class Component:
    """Common part of devices and blocks: parameters, ports, binding."""

    TYPE: ClassVar[str] = ""
    """The type name used in station files, e.g. ``"sim.force_sensor"``."""
    PARAMS: ClassVar[tuple[Param, ...]] = ()
    """The parameter schema of the type (see :mod:`hilsplc.params`)."""
    READS: ClassVar[Mapping[str, str]] = MappingProxyType({})
    WRITES: ClassVar[Mapping[str, str]] = MappingProxyType({})

    name: str
    params: Mapping[str, Any]
    ctx: Context
    image: list[float]
    slot: Mapping[str, int]

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Context):
        self.name = name
        self.params = params
        self.ctx = ctx
        self.image = []
        self.slot = {}

    @classmethod
    def schema(cls) -> Schema:
        return Schema(tuple(cls.PARAMS))

    def ports(self) -> Ports:
        """The ports of this instance (default: the class's READS and WRITES).

        Override when the ports depend on the parameters. Called once, after ``__init__``.
        """
        return Ports(dict(self.READS), dict(self.WRITES))

    def bind(self, image: list[float], slot: Mapping[str, int]) -> None:
        """Attach to the process image before the first scan; then calls ``on_bind``."""
        self.image = image
        self.slot = MappingProxyType(dict(slot))
        self.on_bind()

    def on_bind(self) -> None:
        """Hook for subclasses: cache slot indices in attributes for the per-scan path."""

    def link(self) -> None:
        """Resolve references to other devices (``self.ctx.lookup``) once all are built.

        Called by ``hilsplc check`` too: raise StationError for a reference that does not
        resolve, so a station is refused before any device is opened."""


class Device(Component):
    """Base class of devices (see the module docstring for the lifecycle).

    Subclasses implement ``read`` (hardware -> image, at the start of a scan) and/or
    ``write`` (image -> hardware, at the end), and ``safe`` when they drive outputs.
    ``SIMULATED = True`` marks a device that touches no hardware (the station's
    default clock is virtual when every device is simulated).
    """

    SIMULATED: ClassVar[bool] = False
    fault_reason: str = ""

    def configure(self) -> None:
        """Open the connection and check the device (identity, rated values). No motion.

        Time-outs of configure-time I/O (waiting for a first reading, a state change) are
        wall time (``time.monotonic``), not station time: a virtual clock does not advance
        while the station is being configured."""

    def activate(self) -> None:
        """Enable the hardware for the run (e.g. enable a drive with a zero command)."""

    def read(self, t: float) -> int:
        """Put fresh inputs for scan time ``t`` [s] into the image. Return a :class:`Status`."""
        return Status.OK

    def write(self, t: float) -> int:
        """Send the image's outputs for scan time ``t`` to the hardware. Return a :class:`Status`."""
        return Status.OK

    def safe(self) -> None:
        """Apply the safe outputs (stop motion, outputs to defaults). Must not raise for a
        device that is already stopped or was never activated; may be called more than once."""

    def deactivate(self) -> None:
        """Disable the hardware after ``safe``."""

    def close(self) -> None:
        """Release every resource. Idempotent; called on every exit path."""

    def info(self) -> Mapping[str, Any]:
        """Facts about the connected hardware (model, serial, rated values) for the run summary."""
        return {}

    @property
    def has_read(self) -> bool:
        return type(self).read is not Device.read

    @property
    def has_write(self) -> bool:
        return type(self).write is not Device.write


class Block(Component):
    """Base class of blocks: one computation step per scan.

    ``reset()`` sets the initial state before the first scan (called after binding);
    ``update(t)`` computes the block's outputs for scan time ``t`` [s] from the image.
    A block learns the scan period from ``self.ctx.period`` and must work at any period.
    A block that must stop the run (a limit exceeded, a divergence) raises
    :class:`hilsplc.FaultError` from ``update``: the executive then writes the safe
    outputs and ends the run with exit status 3.
    """

    def reset(self) -> None:
        """Set the initial state (and initial values of the signals it writes)."""

    def update(self, t: float) -> None:
        raise NotImplementedError

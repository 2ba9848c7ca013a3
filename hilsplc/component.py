"""The contracts of the two kinds of station components: devices and blocks.

Both are abstract base classes (as python-can's ``BusABC`` is): the registry refuses, when
it loads, a class that does not fulfil its contract (a :class:`~hilsplc.errors.PluginError`
naming the plugin, its distribution and the class), and Python refuses to instantiate one.

A **device** talks to one piece of hardware (or its simulation). Its lifecycle is

    __init__ -> configure() -> activate() -> [read()/write() every scan] -> safe() -> deactivate() -> close()

and its state, ``self.state``, is one of :data:`DEVICE_STATES`:

==============  ===========================================================================
``"built"``     constructed; holds nothing (``__init__`` must not touch hardware)
``"configured"`` ``configure()`` was called; the device may hold resources; not enabled.
                ``deactivate()`` returns here too.
``"active"``    ``activate()`` was called: enabled for the run
``"closed"``    ``close()`` was called; final
==============  ===========================================================================

A step moves the state when it *starts*, so a step that raises half-way still counts: a
``configure()`` that failed may have opened a port, so the device gets ``safe()`` and
``close()``; an ``activate()`` that failed may have enabled a drive, so it gets ``deactivate()``.

**Template method.** Subclasses override the plain names (``configure``, ``activate``,
``safe``, ``deactivate``, ``close``), exactly as they always have: third-party plugins keep
writing ordinary methods and never call ``super()`` for the lifecycle. When a subclass is
created (or when one is assigned to the class later, e.g. by a test's monkeypatch),
:class:`Device` wraps each of those methods in the part of the lifecycle the base owns:

* ``configure()`` is allowed in state ``built`` only, ``activate()`` in ``configured`` only
  (anything else is a :class:`RuntimeError` naming the device: a framework bug);
* ``safe()`` does nothing on a device that was never configured or is closed (so it never
  raises *because of that*); on a configured or active device the subclass's ``safe()`` runs,
  and may run more than once;
* ``deactivate()`` does nothing unless the device is ``active``;
* ``close()`` runs the subclass's ``close()`` once: a second call does nothing, even when the
  first one raised. A device that was configured and is garbage-collected without ``close()``
  says so with a :class:`ResourceWarning`.

A ``super().close()`` (or any same-step ``super()`` call) inside an override reaches the base
class's implementation directly, and one step may call another (``close()`` may call
``self.safe()``). A method assigned to an *instance* is not wrapped (patch the class instead).
``read``/``write`` are never wrapped: the per-scan path stays a plain bound method.

``close()`` is called on every exit path, even when an earlier step failed. ``safe()`` drives
the hardware to its safe state (motors stopped, outputs at their defaults); the executive calls
it on every stop, normal or not, before ``deactivate()``. A device reports status; it never
decides policy. The order across devices (configure and activate in station order; safe,
deactivate and close in reverse) is :mod:`hilsplc.lifecycle`'s.

A device implements ``read`` (hardware -> image) and/or ``write`` (image -> hardware). One that
does neither is refused, unless it is a **shared resource** (``SHARED_RESOURCE = True``): a
device that other devices use, through ``ctx.lookup``, instead of exchanging signals itself
(the simulated testbed behind the simulated sensors and actuators).

A **block** is one computation step of the scan: it declares the signals it reads
and writes and ``update()`` (abstract) runs once per scan, in station order.

Both declare their ports (signals, with units) and get bound, before ``configure``
(so a device may already put an initial value into the image in ``configure`` or
``activate``), to slots of the process image: ``self.image`` is the image's list of floats and
``self.slot[port]`` the index of the signal wired to ``port``. Per-scan methods must
not allocate heavily, log, call pluggy, or block without a timeout: resolve
everything they need in ``configure``/``activate``/``on_bind``.
"""
from __future__ import annotations

import abc
import enum
import functools
import logging
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, ClassVar, Literal, TypeVar

from .errors import HilsError, StationError
from .logs import component_logger
from .params import Param, Schema

if TYPE_CHECKING:
    from .clock import Clock


class Status(enum.IntEnum):
    """What a device's ``read``/``write`` returns. The executive decides what follows."""

    OK = 0
    """Fresh data read / outputs written."""
    STALE = 1
    """No new data this scan; the read still wrote the newest value it has (so the image holds
    it). Counted by the executive, which faults the run after the device's ``stale_limit``
    consecutive stale scans (and before scan 1 after as many stale priming reads)."""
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
    lookup: Callable[[str], Device]
    source: str = ""
    devices: Callable[[], Mapping[str, Device]] = lambda: {}


R = TypeVar("R", bound="Device")
"""A device class a component uses as a resource (:meth:`Component.resource`)."""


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

    @functools.cached_property
    def log(self) -> logging.Logger:
        """This instance's logger, ``hilsplc.<plugin>.<instance>`` (``<plugin>``: the plugin's entry-point
        name; see :mod:`hilsplc.logs`). For configure-time and rare events: per-scan methods never log.
        A subclass may assign ``self.log`` to something else (it is not a data descriptor)."""
        return component_logger(type(self), self.name)

    @classmethod
    def schema(cls) -> Schema:
        return Schema(tuple(cls.PARAMS))

    @classmethod
    def contract_problems(cls) -> list[str]:
        """What keeps this class from being a usable type (empty when nothing does).

        Here: abstract methods left unimplemented. The registry refuses a class with problems.
        """
        return [f"abstract method {m}() is not implemented"
                for m in sorted(getattr(cls, "__abstractmethods__", ()))]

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
        resolve, so a station is refused before any device is opened (:meth:`resource` does)."""

    def resource(self, param: str, cls: type[R]) -> R:
        """The device of the station named by parameter ``param``, which must be a ``cls`` (for ``link()``).

        A name that is no device, or a device of another class, is a :class:`StationError` keyed
        ``devices.<this>.<param>`` (the station adds the file:line:col) that names the name given and
        what it is instead, or the station's devices of that class: "'can1' is not a can.bus device
        of this station (can.bus devices: can0)", "'wheel' is not a can.bus device: it is a cia402.drive".
        """
        name = self.params[param]
        kind = cls.TYPE or cls.__name__
        key = f"{'devices' if isinstance(self, Device) else 'blocks'}.{self.name}.{param}"
        try:
            found: object = self.ctx.lookup(name)
        except (HilsError, LookupError):
            found = None
        if isinstance(found, cls):
            return found
        if found is not None:
            what = getattr(found, "TYPE", "") or type(found).__name__
            raise StationError(f"{name!r} is not a {kind} device: it is a {what}", key=key)
        same = [n for n, d in self.ctx.devices().items() if isinstance(d, cls) and d is not self]
        raise StationError(f"{name!r} is not a {kind} device of this station ({kind} devices: "
                           f"{', '.join(same) or f'none; declare one before {self.name!r}'})", key=key)


DeviceState = Literal["built", "configured", "active", "closed"]
DEVICE_STATES: tuple[DeviceState, ...] = ("built", "configured", "active", "closed")
"""The lifecycle states of a device, in order (see the module docstring)."""

LIFECYCLE_STEPS = ("configure", "safe_open", "activate", "safe", "deactivate", "close")
"""The device methods the base class wraps (the template method; see the module docstring)."""


def _lifecycle_step(step: str, fn: Callable[[Any], None]) -> Callable[[Any], None]:
    """Wrap a subclass's ``step`` method ``fn`` in the state logic the base class owns."""

    @functools.wraps(fn)
    def step_method(self: Device) -> None:
        d = self.__dict__
        outer = d.get("_lifecycle_step")
        if outer == step:  # a super() call inside the same step: the base's part is done
            fn(self)
            return
        state = d.get("state", "built")
        if step == "configure" or step == "safe_open" or step == "activate":
            needed = "configured" if step == "activate" else "built"
            if state != needed:
                raise RuntimeError(f"device {self.name!r}: {step}() in state {state!r} (needs {needed!r})")
            self.state = "active" if step == "activate" else "configured"
        elif step == "safe":
            if state == "built" or state == "closed":
                return
        elif step == "deactivate":
            if state != "active":
                return
            self.state = "configured"
        elif step == "close":
            if state == "closed":
                return
        d["_lifecycle_step"] = step
        try:
            fn(self)
        finally:
            d["_lifecycle_step"] = outer
            if step == "close":
                self.state = "closed"

    step_method.__hilsplc_lifecycle__ = step  # type: ignore[attr-defined]  # a marker set on the function object
    return step_method


class _DeviceMeta(abc.ABCMeta):
    """Wraps every lifecycle step a device class defines, at creation and on later assignment
    (``monkeypatch.setattr(MyDevice, "close", ...)`` in a test keeps the base's part)."""

    def __setattr__(cls, name: str, value: Any) -> None:
        if name in LIFECYCLE_STEPS and callable(value) and not hasattr(value, "__hilsplc_lifecycle__"):
            value = _lifecycle_step(name, value)
        super().__setattr__(name, value)


class Device(Component, metaclass=_DeviceMeta):
    """Base class of devices (see the module docstring for the contract and the lifecycle).

    Subclasses implement ``read`` (hardware -> image, at the start of a scan) and/or
    ``write`` (image -> hardware, at the end), and ``safe`` when they drive outputs.
    ``SIMULATED = True`` marks a device that touches no hardware (the station's
    default clock is virtual when every device is simulated). ``SHARED_RESOURCE = True``
    marks a device with neither ``read`` nor ``write`` that other devices use.
    """

    SIMULATED: ClassVar[bool] = False
    SHARED_RESOURCE: ClassVar[bool] = False
    """True for a device that exchanges no signals itself but is used by other devices of the
    station (through ``ctx.lookup``), e.g. the simulated testbed. Only such a device may
    implement neither ``read`` nor ``write``."""
    SAFE_TIMEOUT: ClassVar[float] = 2.0
    """Deadline [s] of each of ``safe()``, ``deactivate()`` and ``close()`` at shutdown (and of
    ``configure()`` in ``hilsplc safe``): a step still running then is reported as timed out,
    the device gets no later step, and the others go on (:mod:`hilsplc.lifecycle`). Set it
    to what the hardware needs (a drive's quick stop can take longer)."""
    fault_reason: str = ""
    """Why the device returned ``Status.FAULT`` (quoted by the fault: "overload bit set, status 0x04")."""
    stale_reason: str = ""
    """Why the last ``read`` returned ``Status.STALE`` ("no frame for 12 ms", "CAN message 0x181
    missing"); the stale fault quotes the last one. Set it before returning STALE."""
    state: DeviceState = "built"
    """Where the device is in its lifecycle (:data:`DEVICE_STATES`); set by the base class."""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        for step in LIFECYCLE_STEPS:
            if step in cls.__dict__:
                setattr(cls, step, cls.__dict__[step])  # _DeviceMeta.__setattr__ wraps it

    @classmethod
    def contract_problems(cls) -> list[str]:
        """What keeps this class from being a usable device type (empty when nothing does).

        Abstract methods left unimplemented, and neither ``read`` nor ``write`` implemented by
        a class that is not a ``SHARED_RESOURCE``. The registry refuses a class with problems.
        """
        problems = super().contract_problems()
        if not (cls.implements("read") or cls.implements("write") or cls.SHARED_RESOURCE):
            problems.append("implements neither read() nor write() (a device that only serves other "
                            "devices declares SHARED_RESOURCE = True)")
        return problems

    @classmethod
    def implements(cls, method: str) -> bool:
        """Whether the class overrides ``method`` (``"read"``, ``"write"``) of :class:`Device`."""
        return getattr(cls, method) is not getattr(Device, method)

    def warn(self, kind: str, detail: str = "") -> None:
        """Count one warning of ``kind`` without faulting: a corrupt frame, a retry, a bus error.

        Cheap enough for ``read``/``write`` (two dict updates): pass a constant ``kind`` such as
        ``"corrupt_frame"`` and a ``detail`` you already have (no formatting on the scan path). The
        executive reports the counts per device and kind (console, ``summary.json``, ``status.json``,
        the log, rate-limited) and faults the run when the station's ``max_warnings`` is exceeded.
        """
        counts = self.__dict__.get("warning_counts")
        if counts is None:
            counts = self.warning_counts = {}
            self.last_warning: dict[str, str] = {}
        counts[kind] = counts.get(kind, 0) + 1
        if detail:
            self.last_warning[kind] = detail

    warning_counts: dict[str, int]
    """Warnings so far by kind (see :meth:`warn`); absent until the first one."""

    @property
    def warning_count(self) -> int:
        """Every warning so far, of every kind."""
        return sum(self.__dict__.get("warning_counts", {}).values())

    def configure(self) -> None:
        """Open the connection and check the device (identity, rated values). No motion.

        Time-outs of configure-time I/O (waiting for a first reading, a state change) are
        wall time (``time.monotonic``), not station time: a virtual clock does not advance
        while the station is being configured."""

    def safe_open(self) -> None:
        """Open just enough to apply the safe outputs, for ``hilsplc safe`` after a crash.

        ``hilsplc safe`` (systemd's ``ExecStopPost=``) calls this instead of ``configure()``,
        then ``safe()`` and ``close()``, each with the device's deadline. Override it when the
        full configure does more than stopping needs: identity checks, reading rated values,
        PDO mapping, a tare. A drive in fault must still get its stop. The default runs
        ``configure()``. The state moves to ``configured`` as with ``configure()``."""
        configure = type(self).configure
        getattr(configure, "__wrapped__", configure)(self)  # the subclass's own, without the state check

    def activate(self) -> None:
        """Enable the hardware for the run (e.g. enable a drive with a zero command)."""

    def read(self, t: float) -> int:
        """Put fresh inputs for scan time ``t`` [s] into the image. Return a :class:`Status`.

        The base class's version is "no inputs" (:attr:`has_read` is False, the executive never
        calls it)."""
        return Status.OK

    def write(self, t: float) -> int:
        """Send the image's outputs for scan time ``t`` to the hardware. Return a :class:`Status`.

        The base class's version is "no outputs" (:attr:`has_write` is False)."""
        return Status.OK

    def end_of_scan(self, t: float) -> int:
        """Act once per scan after every output device has written (a CANopen SYNC after the
        drives' target writes). Return a :class:`Status`; called in station order, only on
        devices (or shared resources) that implement it. The per-scan rules apply: cheap,
        no blocking without a timeout."""
        return Status.OK

    def safe(self) -> None:
        """Apply the safe outputs (stop motion, outputs to defaults). May be called more than
        once; the base class skips it on a device never configured, or closed."""

    def deactivate(self) -> None:
        """Disable the hardware after ``safe``. Called only on a device that was activated."""

    def close(self) -> None:
        """Release every resource. Called on every exit path; the base class makes it idempotent."""

    def info(self) -> Mapping[str, Any]:
        """Facts about the connected hardware (model, serial, rated values) for the run summary."""
        return {}

    @property
    def has_read(self) -> bool:
        """The class implements ``read``: the executive calls it every scan."""
        return type(self).implements("read")

    @property
    def has_write(self) -> bool:
        """The class implements ``write``: the executive calls it every scan."""
        return type(self).implements("write")

    @property
    def has_end_of_scan(self) -> bool:
        """The class implements ``end_of_scan``: the executive calls it after every write."""
        return type(self).implements("end_of_scan")

    def __del__(self) -> None:
        state = self.__dict__.get("state", "built")
        if state == "configured" or state == "active":
            # stacklevel=1 (this line, the default): the frame that calls __del__ is wherever the last
            # reference went, which says nothing; source= names the object (tracemalloc: where it was made)
            warnings.warn(f"device {self.__dict__.get('name', '?')!r} ({type(self).__qualname__}) was left "
                          f"{state}: close() was never called", ResourceWarning, stacklevel=1, source=self)


for _step in LIFECYCLE_STEPS:  # the base's own (empty) steps too: a subclass may not override them
    setattr(Device, _step, Device.__dict__[_step])
del _step


class Block(Component, abc.ABC):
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

    @abc.abstractmethod
    def update(self, t: float) -> None:
        """Compute the outputs for scan time ``t`` [s] from the image (abstract)."""

    def info(self) -> Mapping[str, Any]:
        """Facts the run summary keeps under ``blocks`` at the end of a run (e.g. a mismatch over
        the run); called once, after the last scan. Empty (the default): nothing is kept."""
        return {}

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

**Public steps, protected hooks** (python-can's ``BusABC.recv``/``_recv_internal`` pattern).
The six lifecycle methods (:data:`LIFECYCLE_STEPS`: ``configure``, ``safe_open``, ``activate``,
``safe``, ``deactivate``, ``close``) belong to :class:`Device` (``@typing.final``): each holds
the state logic and calls the hook a plugin implements, ``on_configure``, ``on_safe_open``,
``on_activate``, ``on_safe``, ``on_deactivate``, ``on_close`` (default: nothing; the default
``on_safe_open`` calls ``on_configure``). A class that overrides a public step is refused
(:meth:`Device.contract_problems`, and a :class:`TypeError` when it is instantiated). The base:

* allows ``configure()``/``safe_open()`` in state ``built`` only, ``activate()`` in
  ``configured`` only (anything else is a :class:`RuntimeError` naming the device);
* moves the state when a step *starts*, so a step that raises half-way still counts: a failed
  ``configure()`` may have opened a port, so the device gets ``safe()`` and ``close()``; a
  failed ``activate()`` may have enabled a drive, so it gets ``deactivate()``;
* skips ``on_safe()`` on a device never configured, or closed (it may run more than once
  otherwise), and ``on_deactivate()`` unless the device is ``active``;
* runs ``on_close()`` once: a second ``close()`` does nothing, even when the first raised. A
  device configured and garbage-collected without ``close()`` says so (a ``ResourceWarning``).

A hook may call other public steps (``on_close()`` may call ``self.safe()``) and its parent's
hook with ``super()``. ``read``/``write``/``end_of_scan`` are plain methods, overridden directly
(the per-scan path stays a direct call); they return a :class:`Status`.

``close()`` is called on every exit path; ``safe()`` (motors stopped, outputs at their defaults)
on every stop, normal or not, before ``deactivate()``. A device reports status; it never decides
policy. The order across devices is :mod:`hilsplc.scan.lifecycle`'s.

A device implements ``read`` (hardware -> image) and/or ``write`` (image -> hardware). One that
does neither is abstract (Python refuses to instantiate it, naming ``read`` and ``write``),
unless it is a **shared resource** (``SHARED_RESOURCE = True``): a device that other devices
use, through ``ctx.lookup``, instead of exchanging signals itself (the simulated testbed).

A **block** is one computation step of the scan: it declares the signals it reads
and writes and ``update()`` (abstract) runs once per scan, in station order.

Both declare their ports (signals, with units) and get bound, before ``configure``
(so a device may already put an initial value into the image in ``on_configure`` or
``on_activate``), to slots of the process image: ``self.image`` is the image's list of floats
and ``self.slot[port]`` the index of the signal wired to ``port``. Per-scan methods must
not allocate heavily, log, call pluggy, or block without a timeout: resolve
everything they need in ``on_configure``/``on_activate``/``on_bind``.
"""
from __future__ import annotations

import abc
import enum
import functools
import logging
import warnings
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, ClassVar, Literal, Self, TypeVar, final

from hilsplc.contract.context import Context, Ports
from hilsplc.contract.logs import component_logger
from hilsplc.contract.params import Param, Schema
from hilsplc.contract.tuning import Tunable
from hilsplc.errors import HilsError, StationError

__all__ = ["DEVICE_STATES", "LIFECYCLE_STEPS", "Block", "Component", "Context", "Device", "Ports", "Status"]


class Status(enum.IntEnum):
    """What a device's ``read``/``write``/``end_of_scan`` returns (nothing else: ``None`` or a
    ``bool`` faults the run at the first scan). The executive decides what follows."""

    OK = 0
    """Fresh data read / outputs written."""
    STALE = 1
    """No new data this scan (the read still wrote the newest value it has, so the image holds
    it), or from ``write``: the outputs could not be sent this scan. Counted by the executive,
    which faults the run after the device's ``stale_limit`` consecutive stale scans (and before
    scan 1 after as many stale priming reads), quoting ``stale_reason``."""
    FAULT = 2
    """The device is in fault; ``fault_reason`` says why. The executive faults the run."""


R = TypeVar("R", bound="Device")
"""A device class a component uses as a resource (:meth:`Component.resource`)."""


class Component(Tunable):
    """Common part of devices and blocks: parameters, ports, binding, tuning (:class:`Tunable`)."""

    TYPE: ClassVar[str] = ""
    """The type name used in station files, e.g. ``"sim.force_sensor"``."""
    PARAMS: ClassVar[tuple[Param, ...]] = ()
    """The parameter schema of the type (see :mod:`hilsplc.contract.params`)."""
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
        name; see :mod:`hilsplc.contract.logs`). For configure-time and rare events: per-scan methods never log.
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
                for m in sorted(getattr(cls, "__abstractmethods__", ()))] + cls._tune_problems()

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
"""The public lifecycle steps :class:`Device` owns; a plugin implements the hook ``on_<step>`` of each."""


class Device(Component):
    """Base class of devices (see the module docstring for the contract and the lifecycle).

    Subclasses implement ``read`` (hardware -> image, at the start of a scan) and/or
    ``write`` (image -> hardware, at the end), both returning a :class:`Status`, and the
    lifecycle hooks they need (``on_configure``, ``on_safe_open``, ``on_activate``, ``on_safe``
    when they drive outputs, ``on_deactivate``, ``on_close``); never the public steps.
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
    ``safe_open()`` in ``hilsplc safe``) when the station gives the device no ``safe_timeout``
    (:attr:`hilsplc.station.instances.InstanceSpec.stop_deadline`): a step still running then is reported
    as timed out, the device gets no later step, and the others go on (:mod:`hilsplc.scan.lifecycle`).
    Set it to what the hardware needs (a drive's quick stop can take longer). The only default."""
    fault_reason: str = ""
    """Why the device returned ``Status.FAULT`` (quoted by the fault: "overload bit set, status 0x04")."""
    stale_reason: str = ""
    """Why the last ``read`` (or ``write``) returned ``Status.STALE`` ("no frame for 12 ms", "CAN
    message 0x181 missing"); the stale fault quotes the last one. Set it before returning STALE."""
    state: DeviceState = "built"
    """Where the device is in its lifecycle (:data:`DEVICE_STATES`); set by the base class."""

    STATUS_COLUMN: ClassVar[bool] = True
    """Whether the record carries this device's status column ``status__NAME`` (0 OK, 1 STALE, 2 FAULT
    per scan; :meth:`hilsplc.station.image.ProcessImage.with_status`); False only for hilsplc's own
    instruments (a replay's check)."""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        """Compute the class's abstract methods (as ``abc.update_abstractmethods`` does), plus
        ``read`` and ``write`` when it implements neither and is no ``SHARED_RESOURCE``: Python
        then refuses to instantiate it."""
        super().__init_subclass__(**kwargs)
        def is_abstract(value: object) -> bool:
            return bool(getattr(value, "__isabstractmethod__", False))
        abstract = {name for name, value in vars(cls).items() if is_abstract(value)}
        for base in cls.__mro__[1:]:
            inherited = base.__dict__.get("__abstractmethods__", ())
            abstract.update(n for n in inherited if is_abstract(getattr(cls, n, None)))
        if not (cls.implements("read") or cls.implements("write") or cls.SHARED_RESOURCE):
            abstract.update(("read", "write"))
        cls.__abstractmethods__ = frozenset(abstract)  # type: ignore[attr-defined]  # type's own slot

    def __new__(cls, *args: Any, **kwargs: Any) -> Self:
        """Refuse a class that overrides a public lifecycle step (a :class:`TypeError` saying which
        hook to implement instead); ``object.__new__`` refuses an abstract one."""
        overrides = cls.overridden_steps()
        if overrides:
            raise TypeError(f"{cls.__qualname__} " + "; ".join(_override_problem(s) for s in overrides))
        return super().__new__(cls)

    @classmethod
    def overridden_steps(cls) -> list[str]:
        """The public lifecycle steps (:data:`LIFECYCLE_STEPS`) the class overrides: none, for a valid class."""
        return [step for step in LIFECYCLE_STEPS if cls.implements(step)]

    @classmethod
    def contract_problems(cls) -> list[str]:
        """What keeps this class from being a usable device type (empty when nothing does).

        Abstract methods left unimplemented, neither ``read`` nor ``write`` implemented by a
        class that is not a ``SHARED_RESOURCE``, and a public lifecycle step overridden ("overrides
        configure(): implement on_configure() instead (the base class owns configure())"). The
        registry refuses a class with problems.
        """
        problems = [f"abstract method {m}() is not implemented"  # read and write: the message below
                    for m in sorted(getattr(cls, "__abstractmethods__", set()) - {"read", "write"})]
        if not (cls.implements("read") or cls.implements("write") or cls.SHARED_RESOURCE):
            problems.append("implements neither read() nor write() (a device that only serves other "
                            "devices declares SHARED_RESOURCE = True)")
        return problems + [_override_problem(step) for step in cls.overridden_steps()] + cls._tune_problems()

    @classmethod
    def implements(cls, method: str) -> bool:
        """Whether the class overrides ``method`` (``"read"``, ``"write"``, ``"on_safe"``...) of :class:`Device`."""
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

    # ---- the public lifecycle steps: owned by the base class, never overridden ---------------
    def _start(self, step: str, needed: DeviceState, to: DeviceState) -> None:
        state = self.state
        if state != needed:
            raise RuntimeError(f"device {self.name!r}: {step}() in state {state!r} (needs {needed!r})")
        self.state = to

    @final
    def configure(self) -> None:
        """State ``built`` -> ``configured`` (else a :class:`RuntimeError`), then :meth:`on_configure`."""
        self._start("configure", "built", "configured")
        self.on_configure()

    @final
    def safe_open(self) -> None:
        """For ``hilsplc safe``: state ``built`` -> ``configured`` (else a RuntimeError), then :meth:`on_safe_open`."""
        self._start("safe_open", "built", "configured")
        self.on_safe_open()

    @final
    def activate(self) -> None:
        """State ``configured`` -> ``active`` (else a :class:`RuntimeError`), then :meth:`on_activate`."""
        self._start("activate", "configured", "active")
        self.on_activate()

    @final
    def safe(self) -> None:
        """Apply the safe outputs (:meth:`on_safe`) on a configured or active device; nothing on
        a device never configured, or closed. May run more than once; the state does not change."""
        state = self.state
        if state == "configured" or state == "active":
            self.on_safe()

    @final
    def deactivate(self) -> None:
        """State ``active`` -> ``configured``, then :meth:`on_deactivate`; nothing in any other state."""
        if self.state == "active":
            self.state = "configured"
            self.on_deactivate()

    @final
    def close(self) -> None:
        """Release everything (:meth:`on_close`) once: the state is ``closed`` afterwards, even when
        ``on_close`` raised, and a second call does nothing."""
        if self.state == "closed":
            return
        try:
            self.on_close()
        finally:
            self.state = "closed"

    # ---- the hooks a plugin implements ------------------------------------------------------
    def on_configure(self) -> None:
        """Open the connection and check the device (identity, rated values). No motion.

        Time-outs of configure-time I/O (waiting for a first reading, a state change) are
        wall time (``time.monotonic``), not station time: a virtual clock does not advance
        while the station is being configured."""

    def on_safe_open(self) -> None:
        """Open just enough to apply the safe outputs, for ``hilsplc safe`` after a crash.

        ``hilsplc safe`` (systemd's ``ExecStopPost=``) calls ``safe_open()`` instead of
        ``configure()``, then ``safe()`` and ``close()``, each with the device's deadline.
        Implement it when the full configure does more than stopping needs: identity checks,
        reading rated values, PDO mapping, a tare. A drive in fault must still get its stop.
        The default calls :meth:`on_configure`."""
        self.on_configure()

    def on_activate(self) -> None:
        """Enable the hardware for the run (e.g. enable a drive with a zero command)."""

    def on_safe(self) -> None:
        """Apply the safe outputs (stop motion, outputs to defaults). May be called more than
        once; never on a device never configured, or closed."""

    def on_deactivate(self) -> None:
        """Disable the hardware after ``safe``. Called only on a device that was activated."""

    def on_close(self) -> None:
        """Release every resource. Called once, on every exit path (even after a failed
        ``on_configure``: release only what was opened)."""

    # ---- the per-scan calls: plain methods, overridden directly -----------------------------
    def read(self, t: float) -> Status:
        """Put fresh inputs for scan time ``t`` [s] into the image. Return a :class:`Status`
        (nothing else: ``None`` or a ``bool`` is a contract error, a fault at the first scan).

        The base class's version is "no inputs" (:attr:`has_read` is False, the executive never
        calls it)."""
        return Status.OK

    def write(self, t: float) -> Status:
        """Send the image's outputs for scan time ``t`` to the hardware. Return a :class:`Status`
        (``STALE``: the outputs could not be sent this scan, counted like a stale read).

        The base class's version is "no outputs" (:attr:`has_write` is False)."""
        return Status.OK

    def end_of_scan(self, t: float) -> Status:
        """Act once per scan after every output device has written (a CANopen SYNC after the
        drives' target writes). Return a :class:`Status` (as ``write``); called in station order,
        only on devices (or shared resources) that implement it. The per-scan rules apply: cheap,
        no blocking without a timeout."""
        return Status.OK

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


Device.__abstractmethods__ = frozenset(("read", "write"))  # type: ignore[attr-defined]  # the base implements neither


def _override_problem(step: str) -> str:
    return f"overrides {step}(): implement on_{step}() instead (the base class owns {step}())"


class Block(Component, abc.ABC):
    """Base class of blocks: one computation step per scan.

    ``reset()`` sets the initial state before the first scan (called after binding);
    ``update(t)`` computes the block's outputs for scan time ``t`` [s] from the image.
    A block learns the scan period from ``self.ctx.period`` and must work at any period.
    A block that must stop the run (a limit exceeded, a divergence) raises
    :class:`hilsplc.FaultError` from ``update``: the executive then writes the safe
    outputs and ends the run with exit status 3.
    """

    GUARD: ClassVar[bool] = False
    """True for a guard or limit between the blocks and the outputs (``hils.limit``): a signal it writes
    cannot be forced online (the forced value would bypass it; see :mod:`hilsplc.scan.online`)."""

    def reset(self) -> None:
        """Set the initial state (and initial values of the signals it writes)."""

    @abc.abstractmethod
    def update(self, t: float) -> None:
        """Compute the outputs for scan time ``t`` [s] from the image (abstract)."""

    def info(self) -> Mapping[str, Any]:
        """Facts the run summary keeps under ``blocks`` at the end of a run (e.g. a mismatch over
        the run); called once, after the last scan. Empty (the default): nothing is kept."""
        return {}

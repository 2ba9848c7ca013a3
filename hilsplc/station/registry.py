"""Plugin discovery: which device and block types exist, and who provides them.

Plugins are found through the entry-point group ``hilsplc`` (the built-in blocks and
the simulated station register there too, from hilsplc's own distribution). Each
entry point is loaded on its own: one that fails to import, or whose hook raises,
is recorded as broken (a :class:`PluginError` naming it and its distribution) and
breaks only itself. ``HILSPLC_PLUGINS`` (comma-separated module names, importable from
``sys.path``/``PYTHONPATH``) registers more plugins without packaging them, e.g. a lab's
in-house rig module or a test's fake plugin; each is named after its module, from the
distribution ``<HILSPLC_PLUGINS>``. ``HILSPLC_DISABLE_PLUGINS`` (comma-separated entry-point names)
skips plugins without loading them.

Before its hooks are called, a plugin's declared contract range (``HILSPLC_CONTRACT``, an
attribute of the entry-point module or object, e.g. ``">=1.0,<2"``; :func:`parse_contract`) is
checked against :data:`hilsplc.CONTRACT_VERSION`: a plugin that does not support this version is
refused (broken, its hooks never called); one that declares nothing is loaded and gets a warning
(``Registry.warnings``, listed by ``hilsplc plugins``).

Hooks are called through pluggy's hook callers, one plugin at a time
(``subset_hook_caller`` leaves out every other plugin): a function not marked with
``@hilsplc.hookimpl`` is never called, a hook that raises breaks only its plugin, and every
type names the plugin that provides it. Every class is checked against its contract
(:meth:`hilsplc.Device.contract_problems`, the abstract methods of :class:`hilsplc.Block`) and its
``TYPE`` against :data:`TYPE_NAME` when the registry loads; a class that fails breaks its plugin.

A type name provided by two or more plugins (of any source: entry points, ``HILSPLC_PLUGINS``,
``extra``) is a :class:`~hilsplc.errors.TypeConflictError` naming every provider
(``Registry.conflicts``), and *none* of them is used: which one a station got would otherwise
depend on the sort order of the entry-point names. Their other types stay usable.

**Isolation.** A plugin's import runs in a daemon thread and is bounded: one that raises anything,
``SystemExit`` and ``KeyboardInterrupt`` included, or that does not finish within
:data:`~hilsplc.station.isolation.IMPORT_TIMEOUT` seconds (``HILSPLC_PLUGIN_TIMEOUT``), is a broken plugin naming its
distribution and version, never the end of the process; while an import is awaited, ``interrupt``
(a callable given to :func:`load_registry`) is called every 50 ms: the commands' raises
:class:`~hilsplc.scan.stop.StopNow` once SIGINT or SIGTERM came, so a hung import never holds a command. A hook
that raises ``SystemExit`` or ``KeyboardInterrupt`` breaks its plugin too. The core's own entry points
(distribution ``hilsplc``: ``blocks``, ``sim``) are imported in the calling thread.

**Loading what a station needs** (``load_registry(lazy=True)``, what ``hilsplc run``, ``check``,
``safe`` and ``unit`` use): the core's plugins and ``extra`` are loaded at once; every other plugin
waits until :meth:`Registry.require` asks for a type. A type ``<prefix>.<thing>`` first loads the
plugins named after its prefix: an entry-point (or ``HILSPLC_PLUGINS`` module) name that is the
prefix or has it as one of its ``_``- or ``.``-separated words (``can`` -> ``can_bus`` and ``can_dbc``,
``dbc`` -> ``can_dbc``, ``serial`` -> ``serial_scale``); a type they do not provide loads every
remaining plugin. So a station that uses none of a plugin's types never imports it unless the
station names a type no plugin provides. The two-providers rule holds among the plugins
loaded: a station's types are required together before any is resolved, so every provider
loaded then is seen; a provider that was never loaded (its name does not match the prefix and
every type was found without it) is not, and ``hilsplc plugins``, which loads every plugin, lists
every conflict.

The plugin manager is used at configure time only: ``load_registry()`` calls the
hooks once and returns plain dictionaries of classes.
"""
from __future__ import annotations

import importlib
import inspect
import operator
import os
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any

import pluggy

from hilsplc.contract import hookspecs
from hilsplc.contract.component import Block, Component, Device
from hilsplc.contract.params import Schema
from hilsplc.errors import PluginError, TypeConflictError
from hilsplc.station.isolation import ImportHung, bounded_import, import_timeout

TYPE_NAME = re.compile(r"[a-z][a-z0-9_]*(?:\.[a-z][a-z0-9_]*)+")
"""A valid ``TYPE``: lowercase identifiers (a letter, then letters, digits, ``_``) joined by dots,
at least two of them: ``"<plugin>.<thing>"`` such as ``"sim.testbed"``, ``"cia402.drive"``."""

CONTRACT_ATTRIBUTE = "HILSPLC_CONTRACT"
"""The attribute of a plugin's entry-point module (or object) that declares the contract versions it
supports, e.g. ``HILSPLC_CONTRACT = ">=1.0,<2"``."""

CORE_DISTRIBUTION = "hilsplc"
"""The distribution whose entry points (the built-in blocks, the simulated station) are always loaded."""

_CLAUSE = re.compile(r"\s*(>=|<=|==|!=|>|<)\s*(\d+)(?:\.(\d+))?\s*")
_COMPARE: dict[str, Callable[[tuple[int, int], tuple[int, int]], bool]] = {
    ">=": operator.ge, "<=": operator.le, "==": operator.eq, "!=": operator.ne, ">": operator.gt, "<": operator.lt}


def _version(text: str) -> tuple[int, int]:
    """``"MAJOR.MINOR"`` (or ``"MAJOR"``) as a pair of integers."""
    major, _, minor = text.partition(".")
    return int(major), int(minor or 0)


def parse_contract(spec: object) -> tuple[tuple[str, tuple[int, int]], ...]:
    """The clauses of a contract range such as ``">=1.0,<2"``: ``(operator, (major, minor))`` pairs.

    A range is one or more comma-separated clauses ``OP X`` or ``OP X.Y`` (``OP``: ``>=``, ``>``,
    ``<=``, ``<``, ``==``, ``!=``; spaces around them allowed; a missing minor is 0), all of which must hold.
    Anything else is a ``ValueError`` saying what is wrong (no version-parsing dependency: this
    is the whole grammar)."""
    if not isinstance(spec, str):
        raise ValueError(f"expected a string such as '>=1.0,<2', got {type(spec).__name__} {spec!r}")
    clauses = []
    for part in spec.split(","):
        m = _CLAUSE.fullmatch(part)
        if m is None:
            raise ValueError(f"{part.strip()!r} in {spec!r} is not a clause such as '>=1.0' or '<2' "
                             "(>=, >, <=, <, ==, != and MAJOR or MAJOR.MINOR)")
        clauses.append((m[1], (int(m[2]), int(m[3] or 0))))
    return tuple(clauses)


def contract_allows(spec: str, version: str = hookspecs.CONTRACT_VERSION) -> bool:
    """Whether the contract range ``spec`` (:func:`parse_contract`) includes ``version``."""
    v = _version(version)
    return all(_COMPARE[op](v, bound) for op, bound in parse_contract(spec))


@dataclass(frozen=True)
class PluginInfo:
    """One registered plugin: its entry-point name, distribution and version."""

    name: str
    distribution: str
    version: str


@dataclass(frozen=True)
class TypeInfo:
    """A device or block type, and the plugin that provides it."""

    kind: str  # "device" or "block"
    name: str
    cls: type[Device] | type[Block]
    plugin: PluginInfo

    @property
    def summary(self) -> str:
        doc = (self.cls.__doc__ or "").strip().splitlines()
        return doc[0] if doc else ""

    def describe(self) -> dict[str, Any]:
        """Everything a station author needs of the type (``hilsplc plugins --params --json``)."""
        cls = self.cls
        out: dict[str, Any] = {
            "kind": self.kind, "type": self.name, "distribution": self.plugin.distribution,
            "version": self.plugin.version, "plugin": self.plugin.name, "summary": self.summary,
            "doc": inspect.cleandoc(cls.__doc__ or ""),
            "params": [{"name": p.name, "kind": p.kind, "unit": p.unit or None, "required": p.required,
                        "default": None if p.required else p.default, "choices": list(p.choices) or None,
                        "minimum": p.minimum, "maximum": p.maximum, "doc": p.doc} for p in cls.PARAMS],
            **_default_ports(cls),
            "common_keys": dict(COMMON_KEYS[self.kind]),
        }
        if self.kind == "device":
            out.update({"simulated": bool(getattr(cls, "SIMULATED", False)),
                        "shared_resource": bool(getattr(cls, "SHARED_RESOURCE", False)),
                        "safe_timeout": float(cls.SAFE_TIMEOUT if issubclass(cls, Device) else Device.SAFE_TIMEOUT)})
        return out


def _default_ports(cls: type[Device] | type[Block]) -> dict[str, Any]:
    """The type's ports (``reads``, ``writes``: name -> unit) with its default parameters.

    ``ports_depend_on_params`` says when ``ports()`` is the type's own (other parameters may
    give other ports); the ports are then those of the defaults, or the class's ``READS`` and
    ``WRITES`` when the defaults do not make an instance (a required parameter)."""
    own = cls.ports is not Component.ports
    reads, writes = dict(cls.READS), dict(cls.WRITES)
    if own and not any(p.required for p in cls.PARAMS):
        probe = object.__new__(cls)  # no __init__: nothing is opened; ports() reads only the parameters
        probe.params = {p.name: p.default for p in cls.PARAMS}
        try:
            ports = cls.ports(probe)
            reads, writes = dict(ports.reads), dict(ports.writes)
        except Exception:  # a ports() that needs more than the parameters: show the class's
            pass
    return {"reads": reads, "writes": writes, "ports_depend_on_params": own}


COMMON_KEYS: dict[str, dict[str, str]] = {
    "device": {
        "type": "the device type",
        "signals": "{port: signal}: wire a port to a signal of another name",
        "stale_limit": "consecutive STALE scans allowed (scans, a time such as 50 ms, or null); "
                       "default 3 scans or 100 ms, whichever is longer",
        "safe_timeout": "deadline of each stopping step (default: the type's safe_timeout)",
        "max_warnings": "{per_scan: FRACTION, window: TIME}: fault on too many warnings (default: none)",
    },
    "block": {
        "type": "the block type",
        "signals": "{port: signal}: wire a port to a signal of another name",
    },
}
"""The keys every instance of a kind takes besides its type's parameters (docs/stations.md)."""


@dataclass
class Registry:
    """The device and block types available, and what went wrong while loading them.

    ``broken``: plugins refused as a whole (import failed, a hook raised, a class or the contract
    range is invalid). ``conflicts``: type names that several plugins provide, in neither
    ``devices`` nor ``blocks`` (the plugins themselves are loaded, with their other types).
    ``warnings``: loaded, but something to fix (a plugin that declares no contract range).
    """

    devices: dict[str, TypeInfo] = field(default_factory=dict)
    blocks: dict[str, TypeInfo] = field(default_factory=dict)
    plugins: list[PluginInfo] = field(default_factory=list)
    broken: list[PluginError] = field(default_factory=list)
    conflicts: list[TypeConflictError] = field(default_factory=list)
    warnings: list[PluginError] = field(default_factory=list)

    _loader: _Loader | None = field(default=None, repr=False, compare=False)

    def require(self, types: Iterable[tuple[str, str]]) -> None:
        """Load the plugins that may provide the ``(kind, name)`` types not loaded yet (a lazy registry,
        see the module docstring): those named after each type's prefix, then, if a type is still
        missing, every remaining plugin. Nothing to do for a registry that loaded everything."""
        if self._loader is not None:
            self._loader.require(list(types))

    def load_all(self) -> None:
        """Load every plugin a lazy registry has not loaded yet."""
        if self._loader is not None:
            self._loader.load(list(self._loader.pending))

    def conflict(self, kind: str, name: str) -> TypeConflictError | None:
        """The conflict that makes the ``kind`` (``"device"``, ``"block"``) type ``name`` unusable, if any."""
        return next((c for c in self.conflicts if c.kind == kind and c.type_name == name), None)

    @property
    def problems(self) -> list[PluginError]:
        """Every error of the registry: the broken plugins, then the type conflicts."""
        return [*self.broken, *self.conflicts]


def _make_manager() -> pluggy.PluginManager:
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    return pm


def _check_class(kind: str, cls: Any, plugin: PluginInfo) -> str:
    base = Device if kind == "device" else Block
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise PluginError(f"hilsplc_{kind}_types returned {cls!r}, which is not a subclass of hilsplc.{base.__name__}",
                          plugin=plugin.name, distribution=plugin.distribution, version=plugin.version)
    problems = cls.contract_problems()
    if problems:
        raise PluginError(f"{kind} class {cls.__module__}.{cls.__qualname__} breaks the {base.__name__} contract: "
                          + "; ".join(problems), plugin=plugin.name, distribution=plugin.distribution,
                          version=plugin.version)
    name = getattr(cls, "TYPE", "")
    where = f"{kind} class {cls.__module__}.{cls.__qualname__}"
    if not isinstance(name, str) or not name:
        raise PluginError(f"{where} has no TYPE name", plugin=plugin.name,
                          distribution=plugin.distribution, version=plugin.version)
    if not TYPE_NAME.fullmatch(name):
        raise PluginError(f"{where}: TYPE {name!r} is not a type name: lowercase identifiers joined by dots, "
                          "at least two, '<plugin>.<thing>' (e.g. 'myrig.drive')", plugin=plugin.name,
                          distribution=plugin.distribution, version=plugin.version)
    try:
        Schema(tuple(cls.PARAMS))
    except (TypeError, ValueError) as exc:
        raise PluginError(f"{cls.__qualname__}: invalid PARAMS: {exc}", plugin=plugin.name,
                          distribution=plugin.distribution, version=plugin.version) from None
    return name


def _types_of(pm: pluggy.PluginManager, obj: Any, info: PluginInfo) -> dict[str, dict[str, TypeInfo]]:
    """Call the hooks of the registered plugin ``obj`` alone; its checked types, by kind and name.

    A name the plugin itself provides twice breaks the plugin; names other plugins provide too are
    :func:`load_registry`'s (conflicts)."""
    found: dict[str, dict[str, TypeInfo]] = {"device": {}, "block": {}}
    others = [p for p in pm.get_plugins() if p is not obj]
    for kind in ("device", "block"):
        # through pluggy, but this plugin's implementation alone (pm.hook would call every plugin):
        # a hook that raises must break only the plugin that provides it, each type must name its plugin
        hook = pm.subset_hook_caller(f"hilsplc_{kind}_types", remove_plugins=others)
        try:
            classes = [cls for result in hook() for cls in result]
        except (Exception, SystemExit, KeyboardInterrupt) as exc:  # not StopNow: a stop request ends the command
            raise PluginError(f"hilsplc_{kind}_types() raised {type(exc).__name__}: {exc}", plugin=info.name,
                              distribution=info.distribution, version=info.version) from exc
        for cls in classes:
            name = _check_class(kind, cls, info)
            if name in found[kind]:
                first = found[kind][name].cls
                raise PluginError(f"{kind} type {name!r} is provided twice by this plugin: by "
                                  f"{first.__module__}.{first.__qualname__} and {cls.__module__}.{cls.__qualname__}",
                                  plugin=info.name, distribution=info.distribution, version=info.version)
            found[kind][name] = TypeInfo(kind, name, cls, info)
    return found


def _check_contract(obj: Any, info: PluginInfo, reg: Registry) -> None:
    """Refuse ``obj`` when its ``HILSPLC_CONTRACT`` excludes this hilsplc's; warn when it declares none."""
    spec = getattr(obj, CONTRACT_ATTRIBUTE, None)
    here = hookspecs.CONTRACT_VERSION
    if spec is None:
        major = here.partition(".")[0]
        reg.warnings.append(PluginError(
            f"declares no {CONTRACT_ATTRIBUTE} (the hilsplc contract versions it supports): loaded unchecked "
            f"against contract {here}; add {CONTRACT_ATTRIBUTE} = \">={here},<{int(major) + 1}\" to its module "
            "(docs/plugins.md)", plugin=info.name, distribution=info.distribution, version=info.version))
        return
    try:
        allowed = contract_allows(spec, here)
    except ValueError as exc:
        raise PluginError(f"invalid {CONTRACT_ATTRIBUTE}: {exc}", plugin=info.name,
                          distribution=info.distribution, version=info.version) from None
    if not allowed:
        raise PluginError(f"supports the hilsplc contract {spec}; this hilsplc provides {here}",
                          plugin=info.name, distribution=info.distribution, version=info.version)


def _collect(pm: pluggy.PluginManager, obj: Any, info: PluginInfo, reg: Registry,
             providers: dict[tuple[str, str], list[TypeInfo]]) -> None:
    """Check ``obj``'s contract range, register it, call its hooks alone, and add its types to
    ``providers`` (all or nothing)."""
    _check_contract(obj, info, reg)
    try:
        pm.register(obj, name=info.name)
        pm.check_pending()
    except Exception as exc:  # a bad hookimpl breaks only this plugin
        if pm.is_registered(obj):
            pm.unregister(obj)
        raise PluginError(f"invalid hook implementation: {exc}", plugin=info.name,
                          distribution=info.distribution, version=info.version) from exc
    try:
        found = _types_of(pm, obj, info)
    except PluginError:
        pm.unregister(obj)
        raise
    for kind, types in found.items():
        for name, t in types.items():
            providers.setdefault((kind, name), []).append(t)
    reg.plugins.append(info)


@dataclass
class _Source:
    """A plugin not imported yet: an entry point or a ``HILSPLC_PLUGINS`` module."""

    order: int
    info: PluginInfo
    what: str  # what is imported, for messages: "'module'" or "'module' (HILSPLC_PLUGINS)"
    load: Callable[[], Any]
    core: bool = False

    @property
    def words(self) -> set[str]:
        return {self.info.name, *re.split(r"[._]", self.info.name)}


class _Loader:
    """The plugins of a registry, loaded when asked for (:meth:`Registry.require`)."""

    def __init__(self, reg: Registry, interrupt: Callable[[], None] | None):
        self.reg = reg
        self.interrupt = interrupt
        self.pm = _make_manager()
        self.pending: list[_Source] = []
        self.providers: dict[tuple[str, str], list[TypeInfo]] = {}
        self.rank: dict[str, int] = {}  # plugin name -> its source's order (a conflict lists providers in it)
        self.timeout = import_timeout()

    def load(self, sources: list[_Source]) -> None:
        for src in sorted(sources, key=lambda x: x.order):
            self.pending.remove(src)
            self._load_one(src)
        self._publish()

    def _load_one(self, src: _Source) -> None:
        info = src.info
        try:
            obj = src.load() if src.core else bounded_import(src.load, info.name, self.timeout, self.interrupt)
        except ImportHung as hung:
            self.reg.broken.append(PluginError(
                f"failed to import {src.what}: not finished after {hung} (the import hangs; "
                "HILSPLC_PLUGIN_TIMEOUT sets the limit)", plugin=info.name, distribution=info.distribution,
                version=info.version))
            return
        except (Exception, SystemExit, KeyboardInterrupt) as exc:  # a broken plugin, not an exit
            self.reg.broken.append(PluginError(f"failed to import {src.what}: {type(exc).__name__}: {exc}",
                                               plugin=info.name, distribution=info.distribution,
                                               version=info.version))
            return
        self.rank[info.name] = src.order
        try:
            _collect(self.pm, obj, info, self.reg, self.providers)
        except PluginError as err:
            self.reg.broken.append(err)

    def _publish(self) -> None:
        """Rebuild the registry's tables from every provider loaded so far (in place)."""
        reg = self.reg
        reg.devices.clear()
        reg.blocks.clear()
        reg.conflicts.clear()
        reg.plugins.sort(key=lambda p: self.rank.get(p.name, 0))
        for (kind, name), infos in self.providers.items():
            if len(infos) == 1:
                (reg.devices if kind == "device" else reg.blocks)[name] = infos[0]
            else:  # neither: a station must not get whichever plugin happened to load first
                infos = sorted(infos, key=lambda t: self.rank.get(t.plugin.name, 0))
                reg.conflicts.append(TypeConflictError(kind, name, tuple(
                    (t.plugin.name, t.plugin.distribution, t.plugin.version) for t in infos)))

    def _known(self, kind: str, name: str) -> bool:
        return name in (self.reg.devices if kind == "device" else self.reg.blocks) or \
            self.reg.conflict(kind, name) is not None

    def require(self, types: list[tuple[str, str]]) -> None:
        missing = [(k, n) for k, n in types if not self._known(k, n)]
        if not missing or not self.pending:
            return
        prefixes = {n.partition(".")[0] for _, n in missing}
        self.load([s for s in self.pending if s.words & prefixes])
        if self.pending and any(not self._known(k, n) for k, n in missing):
            self.load(list(self.pending))


def load_registry(extra: Iterable[Any] | Mapping[str, Any] = (), *, entry_points: bool = True, lazy: bool = False,
                  interrupt: Callable[[], None] | None = None) -> Registry:
    """Discover plugins and return the :class:`Registry` of device and block types.

    ``extra`` registers more plugin objects (modules, classes or instances with hook
    implementations; a mapping gives them names): used by tests and embedding programs.
    ``entry_points=False`` skips installed plugins (the built-ins included). A type name that
    several plugins provide is in ``conflicts`` and in neither ``devices`` nor ``blocks``.
    ``lazy=True`` loads the core's plugins and ``extra`` only; the others when
    :meth:`Registry.require` asks for their types (see the module docstring). ``interrupt``: called
    every 50 ms while a plugin's import is awaited; what it raises ends the wait (and the loading).
    """
    reg = Registry()
    loader = reg._loader = _Loader(reg, interrupt)
    disabled = {s.strip() for s in os.environ.get("HILSPLC_DISABLE_PLUGINS", "").split(",") if s.strip()}
    order = 0
    if entry_points:
        for ep in sorted(metadata.entry_points(group=hookspecs.PROJECT), key=lambda e: e.name):
            if ep.name in disabled:
                continue
            dist = ep.dist.name if ep.dist is not None else "?"
            version = ep.dist.version if ep.dist is not None else "?"
            loader.pending.append(_Source(order, PluginInfo(ep.name, dist, version), repr(ep.value), ep.load,
                                          core=dist == CORE_DISTRIBUTION))
            order += 1
    for module in (s.strip() for s in os.environ.get("HILSPLC_PLUGINS", "").split(",")):
        if not module or module in disabled:
            continue
        loader.pending.append(_Source(order, PluginInfo(module, "<HILSPLC_PLUGINS>", "0"),
                                      f"{module!r} (HILSPLC_PLUGINS)",
                                      lambda module=module: importlib.import_module(module)))  # type: ignore[misc]
        order += 1
    loader.load([s for s in loader.pending if s.core or not lazy])
    items = extra.items() if isinstance(extra, Mapping) else ((None, o) for o in extra)
    for i, (name, obj) in enumerate(items):
        label = str(name or getattr(obj, "__name__", None) or f"extra-{i}")
        loader.rank[label] = order + i
        try:
            _collect(loader.pm, obj, PluginInfo(label, "<local>", "0"), reg, loader.providers)
        except PluginError as err:
            reg.broken.append(err)
    loader._publish()
    if not lazy:
        reg._loader = None
    return reg

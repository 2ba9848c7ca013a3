"""Online changes of a running station: tuning a parameter, forcing a signal (the scan thread's side).

A PLC's online mode, for hilsplc (the servers that take requests are :mod:`hilsplc.online`):

* **Tune**: a parameter that its type declares ``tunable`` (:class:`~hilsplc.contract.params.Param`),
  named by its station path (``blocks.dynamics.d``), gets a new value. The value is validated in the
  requesting thread exactly as the station file's would be (type, bounds, units: ``"0.99"``,
  ``"12 N"``, ``"10 deg/s"``) and applied **at the next scan boundary**, on the scan thread, through
  the component's ``tune`` (so ``on_tune`` may still refuse it: the old value is kept).
* **Force**: a signal the station lists in ``live.forceable`` keeps the forced value after its
  writer runs, every scan, until it is unforced or the run ends. The value is put into the image
  right after the writer's own call (a device's ``read`` or a block's ``update``), so every block
  after it, the guards and limits among them, sees the forced value: forcing never bypasses a
  guard. A signal written by a guard (a block type with ``GUARD = True``, such as ``hils.limit``)
  cannot be listed: its value *is* the guard's. Forcing costs nothing while no signal is forced
  (the writer's bound method is replaced by a forcing wrapper only while a force holds).
* **Who and when**: a request names its source (the control socket's user, the Foxglove client).
  Requests are refused before the first scan, during the shutdown and after a fault
  (:attr:`Online.phase`), so a change never reaches a device's safe path.
* **Recorded**: every applied change is an entry of :attr:`Online.changes` (``summary.json``
  ``changes``: ``t`` at which it took effect (the first scan computed with it), ``scan`` (the number
  of scans before it), ``op``, ``key``, ``old``, ``new``, ``source``), an event to the listeners
  (the live server's ``/hilsplc/events``, the MCAP record's ``changes`` topic), and replayed by
  ``hilsplc replay`` (:meth:`Online.script`).

The scan loop's cost: one truth test of the pending queue per scan (a ``deque``; appends and pops
are atomic, so no lock is held that the scan thread could wait on), and, while a live server is
attached, one call of :meth:`Online.tap` per scan that copies the image every ``decimation``-th scan.
"""
from __future__ import annotations

import sys
import threading
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import yaml

from hilsplc.contract import units
from hilsplc.contract.component import Block, Component, Status
from hilsplc.contract.params import Param
from hilsplc.errors import HilsError, Location, StationError
from hilsplc.station.assembly import Assembly
from hilsplc.station.spec import LiveSpec

__all__ = ["ChangeRefused", "Online", "Request"]

PHASES = ("starting", "scanning", "ending", "faulted", "ended")
"""``Online.phase``: only ``scanning`` takes changes."""


class ChangeRefused(HilsError):
    """A tune or force that was not applied: the value is invalid, the key is not tunable (or the signal
    not forceable), the run is not scanning, or the component refused it. The message says why."""


@dataclass
class Request:
    """One change asked for; :meth:`wait` returns its outcome once the scan thread applied or refused it."""

    op: str                    # "set" | "force" | "unforce"
    key: str                   # a station path (set) or a signal name (force, unforce)
    value: Any                 # validated, in the parameter's or signal's unit (None for unforce)
    source: str
    component: Component | None = None
    param: Param | None = None
    slot: int = -1
    scan: int | None = None
    """For a scripted change (a replay): the number of scans before it takes effect."""
    outcome: dict[str, Any] | None = None
    done: threading.Event = field(default_factory=threading.Event)
    claim: dict[str, str] = field(default_factory=dict)
    """Who decides it: the scan thread (``"scan"``) or a withdrawal (``"withdrawn"``); the first
    ``setdefault`` wins (atomic under the interpreter lock: no lock the scan thread could wait on)."""

    def wait(self, timeout: float) -> dict[str, Any] | None:
        """The outcome (``{"ok": True, "t": ..., "old": ..., "new": ...}`` or ``{"ok": False, "error": ...}``),
        or None when it was not decided within ``timeout`` seconds."""
        return self.outcome if self.done.wait(timeout) else None


def _plain(value: Any) -> Any:
    return value if isinstance(value, (bool, int, float, str)) or value is None else str(value)


class Online:
    """The online-change state of one run (see the module docstring). Built before the run from the
    assembly and the station's ``live:`` section; raises StationError for a ``live.forceable`` entry
    that is no signal, or that a guard writes."""

    def __init__(self, assembly: Assembly, live: LiveSpec | None = None):
        self.assembly = assembly
        self.live = live if live is not None else assembly.station.live
        image = assembly.image
        self.tunables: dict[str, tuple[Component, Param]] = {}
        """Station path -> (component, parameter), for every tunable parameter of the station."""
        comps: list[tuple[str, Component]] = [*(("devices", d) for d in assembly.devices),
                                              *(("blocks", b) for b in assembly.blocks)]
        for kind, comp in comps:
            for p in type(comp).tunables():
                self.tunables[f"{kind}.{comp.name}.{p.name}"] = (comp, p)
        self.forceable: dict[str, int] = {}
        """Signal -> slot, for every signal of ``live.forceable``."""
        by_label = {f"{k}.{c.name}": c for k, c in comps}
        where = self.live.where or Location(assembly.station.source)
        for name in self.live.forceable:
            if name not in image.index:
                raise StationError(f"{name!r} is not a signal of the station (signals: {', '.join(image.names)})",
                                   key="live.forceable", location=where)
            writer = image.signals[image.index[name]].writer
            owner = by_label.get(writer)
            if isinstance(owner, Block) and owner.GUARD:
                raise StationError(f"{name!r} is written by the guard {writer} ({owner.TYPE}): a forced value "
                                   "would bypass it; force the signal it guards instead", key="live.forceable",
                                   location=where)
            if owner is None:
                raise StationError(f"{name!r} is written by {writer}, which cannot be forced", key="live.forceable",
                                   location=where)
            self.forceable[name] = image.index[name]
        self.phase = "starting"
        self.pending: deque[Request] = deque()
        """Requests waiting for the next scan boundary (the scan loop tests its truth every scan)."""
        self.changes: list[dict[str, Any]] = []
        """Every applied change, in order (``summary.json`` ``changes``)."""
        self.forced: dict[str, float] = {}
        """Signal -> forced value, for the signals forced now."""
        self.listeners: list[Callable[[Mapping[str, Any]], None]] = []
        """Called on the scan thread with each applied change (must return at once: hand it to a thread)."""
        self.script_at = sys.maxsize
        """The scan count at which the next scripted change is due (sys.maxsize: none)."""
        self._script: deque[Request] = deque()
        self._plan: Any = None
        self._reads: set[int] = set()  # id() of the plans' in_fns lists
        self._writers: dict[str, tuple[list[Any], int]] = {}
        self._originals: dict[tuple[int, int], Any] = {}
        self.latest: tuple[float, list[float]] | None = None
        """The newest image snapshot the tap took: (t, values), for the live publisher."""
        self.snapshots = 0
        """How many snapshots the tap took."""
        self._lock = threading.Lock()  # requests from two servers at once: one at a time (never the scan thread)

    # ---- requests: any thread --------------------------------------------------------------
    def parameter(self, key: str) -> tuple[Component, Param]:
        """The component and parameter of tunable station path ``key``; ChangeRefused naming the
        tunable ones when it is none."""
        try:
            return self.tunables[key]
        except KeyError:
            known = ", ".join(sorted(self.tunables)) or "none in this station"
            raise ChangeRefused(f"{key!r} is not a tunable parameter (tunable: {known})") from None

    def values(self) -> dict[str, Any]:
        """Every tunable parameter's current value, by station path."""
        return {key: _plain(comp.params[p.name]) for key, (comp, p) in self.tunables.items()}

    def _refuse_unless_scanning(self) -> None:
        if self.phase != "scanning":
            why = {"starting": "the run has not started scanning yet",
                   "ending": "the run is shutting down",
                   "faulted": "the run has faulted",
                   "ended": "the run has ended"}[self.phase]
            raise ChangeRefused(f"changes are taken only while the run scans: {why}")

    def request_set(self, key: str, value: Any, source: str) -> Request:
        """Queue a tune of ``key`` to ``value`` (a number, bool, or text as in a station file: ``"12 N"``);
        raises ChangeRefused when it is refused before the scan thread sees it."""
        comp, p = self.parameter(key)
        if isinstance(value, str):
            value = _yaml_value(value)
        try:
            new = p.coerce(value, None, key)
        except StationError as exc:
            raise ChangeRefused(f"{key}: {exc.message}") from None
        return self._queue(Request("set", key, new, source, component=comp, param=p))

    def request_force(self, signal: str, value: Any, source: str) -> Request:
        """Queue a force of ``signal`` to ``value`` (in the signal's unit, or text with a unit)."""
        slot = self._forceable(signal)
        unit = self.assembly.image.units[slot]
        try:
            if isinstance(value, bool):
                raise units.UnitError(f"expected a number, got {value!r}")
            new = units.value_in(value if not isinstance(value, str) else _yaml_value(value), unit)
        except units.UnitError as exc:
            raise ChangeRefused(f"{signal}: {exc}") from None
        return self._queue(Request("force", signal, new, source, slot=slot))

    def request_unforce(self, signal: str, source: str) -> Request:
        """Queue the end of ``signal``'s force (ChangeRefused when it is not forced)."""
        slot = self._forceable(signal)
        if signal not in self.forced:
            raise ChangeRefused(f"{signal} is not forced")
        return self._queue(Request("unforce", signal, None, source, slot=slot))

    def _forceable(self, signal: str) -> int:
        try:
            return self.forceable[signal]
        except KeyError:
            allowed = ", ".join(self.forceable) or "none: the station's live.forceable lists no signal"
            raise ChangeRefused(f"{signal!r} may not be forced: only the signals of live.forceable may "
                                f"({allowed})") from None

    def _queue(self, req: Request) -> Request:
        with self._lock:
            self._refuse_unless_scanning()
            self.pending.append(req)
        return req

    def script(self, changes: Sequence[Mapping[str, Any]]) -> None:
        """Apply recorded ``changes`` (a summary's ``changes``) again, each after the same number of scans
        (a replay). Raises ChangeRefused for a change this station cannot take."""
        reqs = []
        for c in sorted(changes, key=lambda c: int(c["scan"])):
            op, key = c["op"], c["key"]
            if op == "set":
                comp, p = self.parameter(key)
                req = Request("set", key, p.coerce(c["new"], None, key), str(c.get("source", "")), comp, p)
            elif op in ("force", "unforce"):
                slot = self.assembly.image.index.get(key)
                if slot is None:
                    raise ChangeRefused(f"{key!r} is not a signal of the station")
                self.forceable.setdefault(key, slot)
                req = Request(op, key, None if op == "unforce" else float(c["new"]), str(c.get("source", "")),
                              slot=slot)
            else:
                raise ChangeRefused(f"unknown change {op!r}")
            req.scan = int(c["scan"])
            reqs.append(req)
        self._script = deque(reqs)
        self.script_at = reqs[0].scan if reqs else sys.maxsize  # type: ignore[assignment]

    # ---- the scan thread -------------------------------------------------------------------
    def attach(self, *plans: Any) -> None:
        """Learn where each forceable signal's writer sits in the scan plans (one per task; before the first scan)."""
        self._plan = plans[0] if plans else None
        self._reads = {id(p.in_fns) for p in plans}
        for plan in plans:
            inputs = {f"devices.{d.name}": k for k, d in enumerate(plan.inputs)}
            blocks = {f"blocks.{b.name}": k for k, b in enumerate(plan.blocks)}
            for name, slot in self.forceable.items():
                writer = self.assembly.image.signals[slot].writer
                if writer in inputs:
                    self._writers[name] = (plan.in_fns, inputs[writer])
                elif writer in blocks:
                    self._writers[name] = (plan.blk_fns, blocks[writer])

    def apply(self, t: float, scans: int) -> None:
        """At a scan boundary: apply every pending (and every due scripted) change; ``t`` is the next
        scan's time, ``scans`` the scans done. Never raises: a change that fails is refused."""
        while self._script and self._script[0].scan is not None and self._script[0].scan <= scans:
            self._apply(self._script.popleft(), t, scans)
        self.script_at = self._script[0].scan if self._script else sys.maxsize  # type: ignore[assignment]
        pending = self.pending
        while pending:
            self._apply(pending.popleft(), t, scans)

    def withdraw(self, req: Request) -> bool:
        """Withdraw a request not yet applied; False when the scan thread has it already (its outcome follows)."""
        if req.claim.setdefault("by", "withdrawn") != "withdrawn":
            return False
        req.outcome = {"ok": False, "error": f"{req.key}: withdrawn before a scan boundary applied it"}
        req.done.set()
        return True

    def _apply(self, req: Request, t: float, scans: int) -> None:
        if req.claim.setdefault("by", "scan") != "scan":  # withdrawn meanwhile: not applied
            return
        try:
            if req.op == "set":
                assert req.component is not None and req.param is not None
                old = req.component.params[req.param.name]
                req.component.tune(req.param.name, req.value)
                new: Any = req.value
            elif req.op == "force":
                old = self.forced.get(req.key, self.assembly.image.values[req.slot])
                self.forced[req.key] = new = req.value
                self._rewire(req.key)
            else:
                old = self.forced.pop(req.key, None)
                if old is None:
                    raise ChangeRefused(f"{req.key} is not forced")
                new = None
                self._rewire(req.key)
        except Exception as exc:  # refused by the component (on_tune raised): the old value is kept
            why = exc.args[0] if isinstance(exc, (KeyError, ChangeRefused)) and exc.args else str(exc)
            req.outcome = {"ok": False, "error": f"{req.key}: refused by the component: {type(exc).__name__}: {why}"
                           if not isinstance(exc, ChangeRefused) else str(why)}
            req.done.set()
            return
        entry = {"t": t, "scan": scans, "op": req.op, "key": req.key, "old": _plain(old), "new": _plain(new),
                 "source": req.source}
        self.changes.append(entry)
        req.outcome = {"ok": True, **entry}
        req.done.set()
        for listener in list(self.listeners):
            try:
                listener(entry)
            except Exception:  # a listener must never stop the run
                self.listeners.remove(listener)

    def _rewire(self, signal: str) -> None:
        """Put the forcing wrapper (or the bare method) at the place of ``signal``'s writer."""
        where = self._writers.get(signal)
        if where is None:  # a replay's scripted force of a signal whose writer is not in the plan
            return
        fns, k = where
        key = (id(fns), k)
        original = self._originals.setdefault(key, fns[k])
        image = self.assembly.image.values
        pairs = tuple((self.forceable[s], v) for s, v in self.forced.items()
                      if (w := self._writers.get(s)) is not None and w[0] is fns and w[1] == k)
        if not pairs:
            fns[k] = original
            del self._originals[key]
            return
        if id(fns) in self._reads:
            def forced_read(t: float, fn: Any = original, pairs: Any = pairs, image: Any = image) -> Status:
                st = fn(t)
                for i, v in pairs:
                    image[i] = v
                return st
            fns[k] = forced_read
        else:
            def forced_update(t: float, fn: Any = original, pairs: Any = pairs, image: Any = image) -> None:
                fn(t)
                for i, v in pairs:
                    image[i] = v
            fns[k] = forced_update

    def tapper(self, decimation: int) -> Callable[[float], None]:
        """The per-scan tap for a live server: every ``decimation``-th scan, ``latest = (t, a copy of
        the image)`` (one list copy; the publisher thread reads ``latest``, a single reference)."""
        values = self.assembly.image.values
        left = [1]

        def tap(t: float) -> None:
            left[0] -= 1
            if not left[0]:
                left[0] = decimation
                self.latest = (t, values[:])
                self.snapshots += 1

        return tap

    def end(self, phase: str) -> None:
        """The run left its scan phase (``ending``, ``faulted``): refuse what is queued and anything new."""
        with self._lock:
            if self.phase in ("scanning", "starting"):
                self.phase = phase
            while self.pending:
                req = self.pending.popleft()
                if req.claim.setdefault("by", "scan") != "scan":
                    continue
                req.outcome = {"ok": False, "error": f"{req.key}: not applied: the run left its scan phase ({phase})"}
                req.done.set()


def _yaml_value(text: str) -> Any:
    """A value given as text, read as the station file would read it (``0.99``, ``true``, ``12 N``)."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text

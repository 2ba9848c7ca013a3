"""The scan plan: everything the scan loop needs, resolved once before the first scan.

:class:`ScanPlan` holds the bound ``read``/``update``/``write`` methods in station order,
the names that errors report, the stale-input limits, the raw timing buffer and the
record's row writer. Building it is the only place where the assembly's lists are walked;
the loop itself indexes nothing by name.

It also carries the two rare branches of the read and write phases, called only when a
device returns a status other than ``Status.OK``: :meth:`ScanPlan.input_status` and
:meth:`ScanPlan.output_status`. A STALE status, from ``read``, ``write`` or ``end_of_scan``,
counts towards the device's ``stale_limit`` (consecutive scans in which it returned STALE, once
per scan however many of its calls did; no per-scan reset: a STALE scan continues the count
when the previous scan was STALE too); a FAULT faults the run.

**The status contract, checked at the first scan.** ``in_fns``, ``out_fns`` and ``end_fns``
start as checking wrappers: each calls its device's method once, puts the bare bound method in
its place (so every later scan is a direct call, with no check), and faults the run when the
method returned anything but a :class:`~hilsplc.Status` ("devices.x: read() returned None, not
a hilsplc.Status (return Status.OK)"). After the first scan, a non-Status that is true (a
``True``, a ``1``) is still caught, in the rare branch.

And the priming before scan 1 (:meth:`ScanPlan.prime`; the contract is in
:mod:`hilsplc.scan.executive`'s docstring): every input read until it is OK.
"""
from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from typing import Any

from hilsplc.contract.clock import Clock
from hilsplc.contract.component import Device, Status
from hilsplc.errors import FaultError
from hilsplc.scan.stop import StopNow, StopRequest
from hilsplc.scan.timing import ScanStamps
from hilsplc.station.assembly import Assembly
from hilsplc.station.image import status_signal


def _first_call(fns: list[Callable[[float], Status]], k: int, method: str, who: str) -> None:
    """Put a wrapper at ``fns[k]`` that checks the first status, then puts ``fns[k]`` back."""
    fn = fns[k]

    def first(t: float) -> Status:
        st = fn(t)
        fns[k] = fn  # from now on the bare bound method: the loop calls it directly
        if type(st) is not Status:
            raise FaultError(_not_a_status(method, st), component=who)
        return st

    fns[k] = first


def _not_a_status(method: str, value: object) -> str:
    return f"{method}() returned {value!r}, not a hilsplc.Status (return Status.OK)"

log = logging.getLogger("hilsplc")


class ScanPlan:
    """The resolved per-scan calls of an assembly (see the module docstring)."""

    def __init__(self, assembly: Assembly, row: Callable[[float], None] | None):
        inputs = [d for d in assembly.devices if d.has_read]
        outputs = [d for d in assembly.devices if d.has_write]
        self.inputs: list[Device] = inputs
        self.outputs: list[Device] = outputs
        self.in_fns: list[Callable[[float], Status]] = [d.read for d in inputs]
        self.blocks = list(assembly.blocks)
        self.blk_fns: list[Callable[[float], None]] = [b.update for b in assembly.blocks]
        self.out_fns: list[Callable[[float], Status]] = [d.write for d in outputs]
        ends = [d for d in assembly.devices if d.has_end_of_scan]
        self.ends: list[Device] = ends
        self.end_fns: list[Callable[[float], Status]] = [d.end_of_scan for d in ends]
        for fns, devs, method in ((self.in_fns, inputs, "read"), (self.out_fns, outputs, "write"),
                                  (self.end_fns, ends, "end_of_scan")):
            for k, dev in enumerate(devs):
                _first_call(fns, k, method, f"devices.{dev.name}")
        self.row = row
        self.components: list[str] = ([f"devices.{d.name}" for d in inputs]
                                      + [f"blocks.{b.name}" for b in assembly.blocks]
                                      + [f"devices.{d.name}" for d in outputs + ends] + ["record"])
        """Who runs at each position of a scan (the position of the stamp taken after it)."""
        self.phases = (["read"] * len(inputs) + ["blocks"] * len(assembly.blocks) + ["write"] * len(outputs)
                       + ["end of scan"] * len(ends) + ["record"])
        self.devices: list[Device] = list(assembly.devices)
        index = {id(d): n for n, d in enumerate(self.devices)}
        self._in_dev = [index[id(d)] for d in inputs]
        self._out_dev = [index[id(d)] for d in outputs + ends]
        self._out_method = ["write"] * len(outputs) + ["end_of_scan"] * len(ends)
        specs = {s.name: s for s in assembly.station.devices}
        limits = [specs[d.name].stale_limit if d.name in specs else None for d in self.devices]  # no spec: no limit
        self.stale_limit: list[int] = [sys.maxsize if n is None else n for n in limits]
        """Per device of the station, in station order: the consecutive STALE scans allowed."""
        self._stale = [0] * len(self.devices)
        self._stale_scan = [-2] * len(self.devices)
        self._stale_total = [0] * len(self.devices)
        self._image = assembly.image
        self._values = assembly.image.values
        self.status_slot = [assembly.image.index.get(status_signal(d.name), -1) for d in self.devices]
        """Per device: the slot of its status signal (0 OK, 1 STALE, 2 FAULT; -1: none)."""
        self.marked: list[int] = []
        """Status slots set this scan (the loop clears them after the record, :meth:`clear_marks`)."""
        order = {c: n for n, c in enumerate(self.components)}
        self._writer_rank = [order.get(s.writer, len(order)) for s in assembly.image.signals]
        self.stamps = ScanStamps(len(inputs), len(assembly.blocks), len(outputs), len(ends))
        self.priming: dict[str, Any] | None = None
        """How :meth:`prime` went (``summary.json``'s ``priming``): ``waits``, the scan periods it
        waited, and ``reads``, each input's reads; None before it ran."""

    def prime(self, clock: Clock, period: float, stop: StopRequest, beat: Callable[[], None],
              beat_interval: float) -> bool | None:
        """Read every input at ``t = 0`` until it is OK, before scan 1 (see :mod:`hilsplc.scan.executive`).

        A STALE input is read again ``period`` later on ``clock``; between two tries the end-of-scan
        actions run, no output writes; ``beat()`` is called about every ``beat_interval`` seconds of
        wall time meanwhile. Returns True when every first read was OK (they are scan 1's reads),
        False when it had to wait (scan 1 reads again), None when ``stop`` was requested meanwhile.
        Raises :class:`FaultError` naming the device for a read that stays STALE past its
        ``stale_limit``, returns FAULT or raises, and for an end-of-scan action that fails.
        """
        reads = [0] * len(self.inputs)
        pending = list(range(len(self.inputs)))
        counts: dict[str, int] = dict.fromkeys((d.name for d in self.inputs), 0)
        waits = 0
        self.priming = {"waits": waits, "reads": counts}
        deadline = clock.now()
        beat_at = time.monotonic() + beat_interval
        while True:
            stale = []
            for k in pending:
                dev = self.inputs[k]
                reads[k] += 1
                counts[dev.name] = reads[k]
                st = _prime_call(self.in_fns[k], dev, "read")
                if st == Status.STALE:
                    limit = self.stale_limit[self._in_dev[k]]
                    if reads[k] > limit:
                        why = f": {dev.stale_reason}" if dev.stale_reason else ""
                        raise FaultError(f"no fresh data before the first scan: {reads[k]} reads STALE, one scan "
                                         f"period apart (stale_limit {limit}){why}",
                                         component=f"devices.{dev.name}")
                    stale.append(k)
                elif st:
                    raise FaultError(dev.fault_reason or f"read() returned Status.{Status(st).name} before the first "
                                     "scan (no fault_reason set)", component=f"devices.{dev.name}")
            pending = stale
            if not pending:
                break
            if stop.requested:
                return None
            for end, act in zip(self.ends, self.end_fns):  # e.g. the SYNC a CANopen drive's TPDO answers
                if st := _prime_call(act, end, "end of scan"):
                    raise FaultError(end.fault_reason or f"end_of_scan() returned Status.{Status(st).name} before the "
                                     "first scan (no fault_reason set)", component=f"devices.{end.name}")
            deadline += period
            waits += 1
            self.priming["waits"] = waits
            clock.sleep_until(deadline)
            if stop.requested:
                return None
            if time.monotonic() >= beat_at:  # a long priming (stale_limit null) still beats the watchdog
                beat_at = time.monotonic() + beat_interval
                beat()
        if waits:
            log.info("inputs primed before the first scan: %s", ", ".join(
                f"{name} OK at read {n}" for name, n in counts.items() if n > 1))
        return not waits

    def input_status(self, k: int, status: int, scan: int) -> None:
        """Input device ``k`` returned ``status`` (not OK) in scan number ``scan``: count or fault."""
        self._status(self._in_dev[k], "read", status, scan)

    def output_status(self, position: int, status: int, scan: int) -> None:
        """The output device (or end-of-scan action) at scan ``position`` (see :meth:`who`) returned
        ``status`` (not OK) in scan number ``scan``: count a STALE, fault for anything else."""
        n = position - len(self.in_fns) - len(self.blk_fns)
        self._status(self._out_dev[n], self._out_method[n], status, scan)

    def _status(self, d: int, method: str, status: int, scan: int) -> None:
        dev = self.devices[d]
        who = f"devices.{dev.name}"
        if type(status) is not Status:  # a True, a 1: the first scan's check let it through
            raise FaultError(_not_a_status(method, status), component=who)
        if status is Status.STALE:
            if self._stale_scan[d] == scan:  # the device's read was STALE in this scan already
                return
            if (i := self.status_slot[d]) >= 0:
                self._values[i] = 1.0
                self.marked.append(i)
            self._stale[d] = self._stale[d] + 1 if self._stale_scan[d] == scan - 1 else 1
            self._stale_scan[d] = scan
            self._stale_total[d] += 1
            if self._stale[d] > self.stale_limit[d]:
                what = {"read": "no fresh data", "write": "outputs not sent"}.get(method, "end of scan not done")
                why = f": {dev.stale_reason}" if dev.stale_reason else ""
                raise FaultError(f"{what} for {self._stale[d]} consecutive scans "
                                 f"(stale_limit {self.stale_limit[d]}){why}", component=who)
            return
        if (i := self.status_slot[d]) >= 0:
            self._values[i] = 2.0
        raise FaultError(dev.fault_reason or f"{method}() returned Status.{status.name} (no fault_reason set)",
                         component=who)

    def clear_marks(self) -> None:
        """After a scan's record: the status signals set in it back to 0 (OK) for the next scan."""
        values = self._values
        for i in self.marked:
            values[i] = 0.0
        self.marked.clear()

    def stale_total(self, device: str) -> int:
        """How many scans ``device`` returned STALE so far, from any of its calls (0 for none)."""
        for k, dev in enumerate(self.devices):
            if dev.name == device:
                return self._stale_total[k]
        return 0

    def stale_at(self, device: str, scan: int) -> bool:
        """Whether ``device`` returned STALE in scan number ``scan`` (counted from 0)."""
        for k, dev in enumerate(self.devices):
            if dev.name == device:
                return self._stale_scan[k] == scan
        return False

    def check_finite(self, values: list[float]) -> None:
        """The image's sum is not finite: fault naming the first non-finite signal in scan order.

        The signal reported is the one whose writer ran first this scan (a device's read before
        any block), so the fault names where the value came from, not where it spread to. A
        sum that overflowed with every value finite is no fault, and returns.
        """
        bad = [n for n, v in enumerate(values) if v - v != 0.0]
        if not bad:
            return
        first = min(bad, key=lambda n: self._writer_rank[n])
        sig = self._image.signals[first]
        others = [self._image.signals[n].name for n in bad if n != first]
        also = f" (also non-finite: {', '.join(others)})" if others else ""
        raise FaultError(f"signal {sig.name} is {values[first]!r}: a non-finite value never reaches an output{also}",
                         component=sig.writer)

    def blame(self, fault: FaultError, values: list[float], position: int) -> FaultError:
        """The fault of the component at ``position`` (:meth:`who`), or, when a non-finite value that a
        component before it wrote this scan is in the image, a fault of that value's writer naming the
        signal (the first non-finite value is its writer's: it is what made the other one fail)."""
        bad = [n for n, v in enumerate(values) if v - v != 0.0]
        if not bad:
            return fault
        first = min(bad, key=lambda n: self._writer_rank[n])
        if self._writer_rank[first] >= position:
            return fault
        sig = self._image.signals[first]
        return FaultError(f"signal {sig.name} is {values[first]!r}, not finite on its way into "
                          f"{self.who(position)[1]} ({fault})", component=sig.writer)

    def position(self, phase: int, scope: dict[str, Any]) -> int:
        """The position (:meth:`who`) of the component an unsampled scan was calling in ``phase`` (0 reads,
        1 blocks, 2 the non-finite check, 3 writes, 4 end of scan), from the loop's variables in ``scope``
        (its ``locals()``: ``k``, the index of the read, write or end-of-scan action; ``update``, the
        block's bound update). Rare path: a fault."""
        n_in, n_blk, n_out = len(self.in_fns), len(self.blk_fns), len(self.out_fns)
        if phase == 1:
            update = scope.get("update")
            index = next((n for n, f in enumerate(self.blk_fns) if f is update), 0)
            return n_in + index
        k = int(scope.get("k", 0))
        return {0: k, 2: n_in + n_blk, 3: n_in + n_blk + k, 4: n_in + n_blk + n_out + k}.get(phase, -1)

    def who(self, position: int) -> tuple[str, str]:
        """(phase, component) running at stamp ``position`` of a scan (-1: before the read phase)."""
        if 0 <= position < len(self.components):
            return self.phases[position], self.components[position]
        return "scan", "scan"


def _prime_call(fn: Callable[[float], Status], dev: Device, phase: str) -> Status:
    """``fn(0.0)`` for the priming: an exception is a fault of ``dev``, as in a scan."""
    try:
        return fn(0.0)
    except (FaultError, StopNow):
        raise
    except (Exception, KeyboardInterrupt, SystemExit) as exc:  # plugin code: a fault of the component
        raise FaultError(f"{type(exc).__name__} in {phase} before the first scan: {exc}",
                         component=f"devices.{dev.name}") from exc

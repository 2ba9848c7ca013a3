"""The device lifecycle outside the scan: the shutdown sequence, and safe outputs without a run.

The order across devices (the state of each device is its own, see :mod:`hilsplc.contract.component`):

* ``configure()`` and ``activate()`` run in station order (the executive; a shared resource,
  declared before its users, is ready before they are);
* ``safe()``, ``deactivate()`` and ``close()`` run in **reverse** station order, one phase
  after the other: first every configured device gets its safe outputs, then every device
  that was activated (and only those) is deactivated, then every device is closed. Users
  of a shared resource are stopped and released before the resource itself.

:func:`shutdown` is what every exit path of a run ends with; :func:`apply_safe_outputs`
is ``hilsplc safe`` (for systemd's ``ExecStopPost=``). Both give every device its turn
whatever the others do, and return the failures as one message each.

**Deadlines.** Each step of each device runs in a worker thread (one :class:`StepThread` for
a whole shutdown, replaced after a step that hangs) and is waited for at most
its deadline: the ``safe_timeout`` of the device's instance spec, or else its type's
``SAFE_TIMEOUT`` (:attr:`hilsplc.station.instances.InstanceSpec.stop_deadline`; :func:`deadlines`). A
step that does not return by then is reported as *timed out*, the device gets no later step
(its thread may still hold it), and the next device goes on: one hung ``safe()`` never keeps
the others from going safe. :class:`ShutdownReport` says, per device and step, what happened
(``done``, ``failed: ...``, ``NOT confirmed: ...``, ``timed out after X s``, or ``skipped: ...``);
a device whose ``safe()`` did not finish is a fault of the run.

**Sent, or not.** ``done`` for ``safe()`` means the device's ``on_safe()`` returned, and a device
returns only when its safe output was sent (and confirmed, where the protocol allows: an SDO
answer, a heartbeat showing idle, the CAN adapter's acknowledgement of the frame). One that cannot
say so raises :class:`hilsplc.errors.NotConfirmedError`, recorded as ``NOT confirmed: <why>``.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from hilsplc.contract.component import Device
from hilsplc.errors import DeviceError, FaultError, HilsError, NotConfirmedError
from hilsplc.ports import PortBusyError
from hilsplc.scan.stop import StopNow
from hilsplc.station.assembly import Assembly

log = logging.getLogger("hilsplc")

STEPS = ("safe", "deactivate", "close")


@dataclass
class ShutdownReport:
    """What the shutdown did: per device, per step, ``"done"`` or what went wrong."""

    steps: dict[str, dict[str, str]] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    """One message per failed or timed-out step, naming the device and the step."""
    open_failed: dict[str, str] = field(default_factory=dict)
    """``hilsplc safe`` only: device -> how its ``safe_open()`` failed (``failed: ...``, ``timed out ...``)."""
    refused: str = ""
    """``hilsplc safe`` only: why it opened no more devices (a port held by a run: :class:`PortBusyError`'s
    message), else empty."""

    def record(self, dev: Device, step: str, outcome: str) -> None:
        self.steps.setdefault(dev.name, {})[step] = outcome
        if outcome != "done" and not outcome.startswith("skipped"):
            self.problems.append(f"device {dev.name!r}: {step}() {outcome}")

    @property
    def unsafe(self) -> list[str]:
        """Devices that were configured but whose ``safe()`` did not finish (failed, timed out, NOT confirmed)."""
        return [name for name, st in self.steps.items() if st.get("safe", "done") != "done"
                and not st["safe"].startswith("skipped")]

    def not_applied(self) -> dict[str, str]:
        """Devices whose safe outputs are not known to be applied, in station order -> why: ``safe_open()``
        failed (``hilsplc safe``), or ``safe()`` failed, timed out or was NOT confirmed."""
        why: dict[str, str] = {}
        for name, st in self.steps.items():
            if name in self.open_failed:
                why[name] = f"safe_open() {self.open_failed[name]}"
            elif name in self.unsafe:
                why[name] = f"safe() {st['safe']}"
        return dict(reversed(why.items()))  # the steps were recorded in reverse station order


def failure(exc: BaseException) -> str:
    """The outcome of a step that raised ``exc``: ``NOT confirmed: ...`` for a :class:`NotConfirmedError`
    (its message, which names the device's hardware), else ``failed: TYPE: message``."""
    if isinstance(exc, NotConfirmedError):
        return f"NOT confirmed: {exc.message}"
    return f"failed: {type(exc).__name__}: {exc}"


def run_with_deadline(fn: Callable[[], object], timeout: float, name: str) -> str:
    """Call ``fn`` in a daemon thread; return ``"done"``, ``"failed: TYPE: msg"`` or ``"timed out ..."``.

    Any exception, ``KeyboardInterrupt`` and ``SystemExit`` included, becomes ``failed``; a call
    still running after ``timeout`` seconds is abandoned in its thread (it cannot be killed).
    """
    outcome: list[str] = []

    def call() -> None:
        try:
            fn()
            outcome.append("done")
        except BaseException as exc:  # every failure is reported, whatever it is
            outcome.append(failure(exc))

    worker = threading.Thread(target=call, name=f"hilsplc-{name}", daemon=True)
    t0 = time.monotonic()
    worker.start()
    while True:  # join in slices: a signal handler in the main thread still runs meanwhile
        left = timeout - (time.monotonic() - t0)
        if left <= 0 or not worker.is_alive():
            break
        worker.join(min(left, 0.05))
    if outcome:
        return outcome[0]
    return f"timed out after {timeout:g} s"


_Step = tuple[Callable[[], object], list[str], threading.Event]


class StepThread:
    """Steps run one at a time in one daemon thread, each waited for at most its deadline.

    :meth:`call` keeps the contract of :func:`run_with_deadline`; the thread is reused from one
    step to the next (a shutdown starts one thread, not one per step) and replaced after a step
    that timed out (the hung step keeps the old one). :meth:`close` lets the thread end."""

    def __init__(self) -> None:
        self._steps: queue.SimpleQueue[_Step | None] | None = None

    def _start(self, name: str) -> queue.SimpleQueue[_Step | None]:
        steps: queue.SimpleQueue[_Step | None] = queue.SimpleQueue()

        def loop() -> None:
            while (step := steps.get()) is not None:
                fn, outcome, done = step
                try:
                    fn()
                    outcome.append("done")
                except BaseException as exc:  # every failure is reported, whatever it is
                    outcome.append(failure(exc))
                done.set()

        threading.Thread(target=loop, name=f"hilsplc-{name}", daemon=True).start()
        self._steps = steps
        return steps

    def call(self, fn: Callable[[], object], timeout: float, name: str) -> str:
        """``"done"``, ``"failed: TYPE: msg"`` or ``"timed out after X s"`` (see :func:`run_with_deadline`)."""
        steps = self._steps if self._steps is not None else self._start(name)
        outcome: list[str] = []
        done = threading.Event()
        t0 = time.monotonic()
        steps.put((fn, outcome, done))
        while not done.is_set():  # wait in slices: a signal handler in the main thread still runs meanwhile
            left = timeout - (time.monotonic() - t0)
            if left <= 0:
                break
            done.wait(min(left, 0.05))
        if outcome:
            return outcome[0]
        steps.put(None)  # the hung thread ends after its step, if ever; the next step gets a new one
        self._steps = None
        return f"timed out after {timeout:g} s"

    def close(self) -> None:
        if self._steps is not None:
            self._steps.put(None)
            self._steps = None


def deadlines(assembly: Assembly) -> dict[str, float]:
    """Each device's deadline per lifecycle step [s], by name, from its instance spec
    (:attr:`~hilsplc.station.instances.InstanceSpec.stop_deadline`: the station's ``safe_timeout``, else the
    type's ``SAFE_TIMEOUT``)."""
    return {spec.name: spec.stop_deadline for spec in assembly.station.devices}


def shutdown(configured: Sequence[Device], devices: Sequence[Device], limits: Mapping[str, float]) -> ShutdownReport:
    """Stop ``devices`` (all of the station's, in station order) safely; report what happened.

    ``configured`` are the devices whose ``configure()`` was called (a prefix of ``devices``,
    in station order; a failed configure included). In reverse station order: ``safe()`` on
    every configured device, then ``deactivate()`` on those among them that were activated
    (``state == "active"``), then ``close()`` on every device; each step with the device's
    deadline, ``limits[name]`` (:func:`deadlines`; a device missing from it gets
    ``Device.SAFE_TIMEOUT``). Never raises; a device whose step timed out gets no later step.
    """
    report = ShutdownReport()
    hung: set[str] = set()
    was_active = {d.name for d in configured if d.state == "active"}
    runner = StepThread()
    try:
        _steps(configured, devices, report, hung, was_active, runner, limits)
    finally:
        runner.close()
    return report


def _steps(configured: Sequence[Device], devices: Sequence[Device], report: ShutdownReport, hung: set[str],
           was_active: set[str], runner: StepThread, limits: Mapping[str, float]) -> None:
    for step in STEPS:
        for dev in reversed(devices):
            if step != "close" and dev not in configured:
                report.record(dev, step, "skipped: never configured")
                continue
            if step == "deactivate" and dev.name not in was_active:
                report.record(dev, step, "skipped: never activated")
                continue
            if dev.name in hung:
                report.record(dev, step, "skipped: an earlier step timed out")
                continue
            outcome = runner.call(getattr(dev, step), limits.get(dev.name, Device.SAFE_TIMEOUT), f"{dev.name}-{step}")
            if outcome.startswith("timed out"):
                hung.add(dev.name)
            report.record(dev, step, outcome)


def apply_safe_outputs(assembly: Assembly) -> ShutdownReport:
    """Configure every device, apply its safe outputs and close it, without running a scan.

    For ``hilsplc safe`` (e.g. systemd's ``ExecStopPost=`` after a crash or a watchdog
    kill, when the run itself could not). Every device is opened with ``safe_open()`` (by
    default its ``configure()``; a device may open with fewer checks) in station order with
    its deadline (a failure is reported and the next one goes on), then :func:`shutdown`
    applies the safe outputs and closes them in reverse order; nothing is activated, so
    nothing is deactivated. A device counts as made safe only when its ``safe_open()`` and its
    ``safe()`` were both ``done`` (:meth:`ShutdownReport.not_applied` lists the others with why).

    A device whose port, adapter or bus channel another process holds (a run on the rig:
    :class:`~hilsplc.ports.PortBusyError`) is not seized: no later device is opened, those opened
    before it are made safe and closed, and :attr:`ShutdownReport.refused` says who holds what
    (``hilsplc safe`` then exits 2).
    """
    configured: list[Device] = []
    failed: list[str] = []
    open_failed: dict[str, str] = {}
    busy: list[PortBusyError] = []
    limits = deadlines(assembly)
    for dev in assembly.devices:
        configured.append(dev)
        outcome = run_with_deadline(_busy_apart(dev.safe_open, busy), limits[dev.name], f"{dev.name}-safe_open")
        if busy:  # a run holds this device's port: it is not seized, and no later device is opened
            break
        if outcome != "done":
            failed.append(f"device {dev.name!r}: safe_open() {outcome}")
            open_failed[dev.name] = outcome
    report = shutdown(configured, assembly.devices, limits)
    report.problems[:0] = failed
    report.open_failed = open_failed
    if busy:
        report.refused = str(busy[0])
    return report


def _busy_apart(step: Callable[[], object], busy: list[PortBusyError]) -> Callable[[], None]:
    """``step``, with a :class:`PortBusyError` kept in ``busy`` instead of raised."""
    def call() -> None:
        try:
            step()
        except PortBusyError as exc:
            busy.append(exc)
    return call


def guarded(fn: Callable[[], None], who: str, step: str) -> None:
    """Run one start-up step (``configure``, ``activate``, a block's ``reset``) of component ``who``: any
    failure is a :class:`~hilsplc.errors.FaultError` of that component naming the step (a stop request,
    a busy port and a fault pass through as they are)."""
    t0 = time.perf_counter()
    try:
        fn()
        log.info("%s: %s done in %.1f ms", who, step, (time.perf_counter() - t0) * 1e3)
    except (FaultError, StopNow, PortBusyError):
        raise
    except DeviceError as exc:  # the component names the device: do not name it twice
        raise FaultError(f"{step} failed: {exc.message}", component=who) from exc
    except HilsError as exc:
        raise FaultError(f"{step} failed: {exc}", component=who) from exc
    except (Exception, KeyboardInterrupt, SystemExit) as exc:  # plugin code: a fault of the component
        raise FaultError(f"{step} failed: {type(exc).__name__}: {exc}", component=who) from exc

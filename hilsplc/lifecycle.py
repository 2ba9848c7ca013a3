"""The device lifecycle outside the scan: the shutdown sequence, and safe outputs without a run.

The order across devices (the state of each device is its own, see :mod:`hilsplc.component`):

* ``configure()`` and ``activate()`` run in station order (the executive; a shared resource,
  declared before its users, is ready before they are);
* ``safe()``, ``deactivate()`` and ``close()`` run in **reverse** station order, one phase
  after the other: first every configured device gets its safe outputs, then every device
  that was activated (and only those) is deactivated, then every device is closed. Users
  of a shared resource are stopped and released before the resource itself.

:func:`shutdown` is what every exit path of a run ends with; :func:`apply_safe_outputs`
is ``hilsplc safe`` (for systemd's ``ExecStopPost=``). Both give every device its turn
whatever the others do, and return the failures as one message each.
"""
from __future__ import annotations

from collections.abc import Sequence

from .assembly import Assembly
from .component import Device


def _each(step: str, devices: Sequence[Device], problems: list[str]) -> None:
    """Call ``step`` on every device in reverse order; a failure becomes a message, the next one goes on."""
    for dev in reversed(devices):
        try:
            getattr(dev, step)()
        except BaseException as exc:  # keep going (a KeyboardInterrupt too): every device must get its turn
            problems.append(f"device {dev.name!r}: {step}() failed: {type(exc).__name__}: {exc}")


def shutdown(configured: Sequence[Device], devices: Sequence[Device]) -> list[str]:
    """Stop ``devices`` (all of the station's, in station order) safely; return the failures.

    ``configured`` are the devices whose ``configure()`` was called (a prefix of ``devices``,
    in station order; a failed configure included). In reverse station order: ``safe()`` on
    every configured device, then ``deactivate()`` on those among them that were activated
    (``state == "active"``), then ``close()`` on every device. Never raises: each failure
    (any exception, a ``KeyboardInterrupt`` included) becomes one message naming the device
    and the step, and the next device gets its turn.
    """
    problems: list[str] = []
    _each("safe", configured, problems)
    _each("deactivate", [d for d in configured if d.state == "active"], problems)
    _each("close", devices, problems)
    return problems


def apply_safe_outputs(assembly: Assembly) -> list[str]:
    """Configure every device, apply its safe outputs and close it, without running a scan.

    For ``hilsplc safe`` (e.g. systemd's ``ExecStopPost=`` after a crash or a watchdog
    kill, when the run itself could not). Every device is configured in station order (a
    failure is reported and the next one goes on), then :func:`shutdown` applies the safe
    outputs and closes them in reverse order; nothing is activated, so nothing is
    deactivated. Returns the failures, one line each.
    """
    problems: list[str] = []
    configured: list[Device] = []
    try:
        for dev in assembly.devices:
            configured.append(dev)
            try:
                dev.configure()
            except Exception as exc:
                problems.append(f"device {dev.name!r}: configure() failed: {type(exc).__name__}: {exc}")
    finally:
        problems += shutdown(configured, assembly.devices)
    return problems

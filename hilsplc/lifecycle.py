"""The device lifecycle outside the scan: the shutdown sequence, and safe outputs without a run.

:func:`shutdown` is what every exit path of a run ends with; :func:`apply_safe_outputs`
is ``hilsplc safe`` (for systemd's ``ExecStopPost=``). Both give every device its turn
whatever the others do, and return the failures as one message each.
"""
from __future__ import annotations

from collections.abc import Sequence

from .assembly import Assembly
from .component import Device


def shutdown(configured: Sequence[Device], devices: Sequence[Device]) -> list[str]:
    """Safe outputs and deactivate for every ``configured`` device, then close every device.

    Never raises: each failure (any exception, a ``KeyboardInterrupt`` included) becomes one
    message naming the device and the step, and the next device gets its turn.
    """
    problems: list[str] = []
    for step in ("safe", "deactivate"):
        for dev in configured:
            try:
                getattr(dev, step)()
            except BaseException as exc:  # keep going: every device must get its turn
                problems.append(f"device {dev.name!r}: {step}() failed: {type(exc).__name__}: {exc}")
    for dev in devices:
        try:
            dev.close()
        except BaseException as exc:
            problems.append(f"device {dev.name!r}: close() failed: {type(exc).__name__}: {exc}")
    return problems


def apply_safe_outputs(assembly: Assembly) -> list[str]:
    """Configure every device, apply its safe outputs and close it, without running a scan.

    For ``hilsplc safe`` (e.g. systemd's ``ExecStopPost=`` after a crash or a watchdog
    kill, when the run itself could not). Every device gets its turn whatever fails;
    returns the failures, one line each.
    """
    problems: list[str] = []
    for dev in assembly.devices:
        for step in ("configure", "safe", "deactivate"):
            try:
                getattr(dev, step)()
            except Exception as exc:
                problems.append(f"device {dev.name!r}: {step}() failed: {type(exc).__name__}: {exc}")
                if step == "configure":
                    break
    for dev in assembly.devices:
        try:
            dev.close()
        except Exception as exc:
            problems.append(f"device {dev.name!r}: close() failed: {type(exc).__name__}: {exc}")
    return problems

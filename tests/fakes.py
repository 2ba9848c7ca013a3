"""Small inline fake plugin for the tests: devices and blocks whose behaviour a test controls."""
from __future__ import annotations

import threading
from collections.abc import Mapping
from typing import Any

from hilsplc import Block, Context, Device, Param, Status, hookimpl

EVENTS: list[tuple[str, str]] = []
"""Every lifecycle call of a fake device, as (instance name, step): tests inspect and clear it."""

RELEASE = threading.Event()
"""Set by the tests' teardown: a fake step that hangs (``hangs_in``) returns then."""

_RAISES = {"ZeroDivisionError": ZeroDivisionError, "SystemExit": SystemExit,
           "KeyboardInterrupt": KeyboardInterrupt}

INSTANCES: list[Device] = []
"""Every fake device built since the current test began: conftest fails a test that leaves one open."""


class _FakeDevice(Device):
    """Registers each instance in INSTANCES (not a device type itself: it has neither read nor write)."""

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Context):
        super().__init__(name, params, ctx)
        INSTANCES.append(self)


class FakeSensor(_FakeDevice):
    """Writes a ramp into y; may fail, go stale or eat virtual time at a given scan (counted in reads)."""

    TYPE = "fake.sensor"
    SIMULATED = True
    PARAMS = (
        Param("slope", default=1.0),
        Param("fault_at", "int", default=-1, doc="return FAULT at this scan"),
        Param("stale_from", "int", default=-1, doc="return STALE from this scan on"),
        Param("stale_first", "int", default=0, doc="the first this many reads are STALE (nothing written)"),
        Param("bias", default=0.0, doc="y = bias + slope * t"),
        Param("raise_at", "int", default=-1, doc="raise RuntimeError at this scan"),
        Param("nonfinite_at", "int", default=-1, doc="read a NaN into y at this scan"),
        Param("slow_at", "int", default=-1, doc="advance virtual time at this scan"),
        Param("slow_periods", default=3.0, doc="by this many periods"),
        Param("slow_every", "bool", default=False, doc="from slow_at on, every scan is slow"),
        Param("configure_fails", "bool", default=False),
    )
    WRITES = {"y": "m"}

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Context):
        super().__init__(name, params, ctx)
        self.scan = 0
        self.closed = 0

    def on_bind(self) -> None:
        self._i = self.slot["y"]

    def on_configure(self) -> None:
        EVENTS.append((self.name, "configure"))
        if self.params["configure_fails"]:
            raise RuntimeError("sensor not found")

    def on_activate(self) -> None:
        EVENTS.append((self.name, "activate"))

    def read(self, t: float) -> Status:
        p = self.params
        k = self.scan
        self.scan += 1
        if k == p["raise_at"]:
            raise RuntimeError("wire came loose")
        if k == p["nonfinite_at"]:
            self.image[self._i] = float("nan")
            return Status.OK
        if k == p["fault_at"]:
            self.fault_reason = "overload"
            return Status.FAULT
        if k == p["slow_at"] or (p["slow_every"] and 0 <= p["slow_at"] <= k):
            self.ctx.clock.advance(p["slow_periods"] * self.ctx.period)
        if 0 <= p["stale_from"] <= k or k < p["stale_first"]:
            self.stale_reason = "no sample yet"
            return Status.STALE
        self.image[self._i] = p["bias"] + p["slope"] * t
        return Status.OK

    def on_safe(self) -> None:
        EVENTS.append((self.name, "safe"))

    def on_deactivate(self) -> None:
        EVENTS.append((self.name, "deactivate"))

    def on_close(self) -> None:
        self.closed += 1
        EVENTS.append((self.name, "close"))


class FakeActuator(_FakeDevice):
    """Takes u from the image; records every command and its safe output; may fail a step."""

    TYPE = "fake.actuator"
    SIMULATED = True
    PARAMS = (Param("safe_value", default=0.0),
              Param("write_fault_at", "int", default=-1, doc="write() returns FAULT at this scan"),
              Param("fails_in", "choice", default="none",
                    choices=("none", "configure", "activate", "safe", "deactivate", "close"),
                    doc="this lifecycle step raises (after recording its event)"),
              Param("fails_with", "choice", default="RuntimeError",
                    choices=("RuntimeError", "SystemExit", "KeyboardInterrupt"), doc="what fails_in raises"),
              Param("hangs_in", "choice", default="none",
                    choices=("none", "configure", "activate", "safe", "deactivate", "close"),
                    doc="this lifecycle step hangs (until fakes.RELEASE is set, at most 60 s)"))
    READS = {"u": "m"}

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Context):
        super().__init__(name, params, ctx)
        self.commands: list[float] = []
        self.output: float | None = None

    def _step(self, step: str) -> None:
        EVENTS.append((self.name, step))
        if self.params["hangs_in"] == step:
            RELEASE.wait(60.0)
        if self.params["fails_in"] == step:
            exc = {"SystemExit": SystemExit, "KeyboardInterrupt": KeyboardInterrupt}.get(
                self.params["fails_with"], RuntimeError)
            raise exc(f"{step} went wrong")

    def on_configure(self) -> None:
        self._step("configure")

    def on_activate(self) -> None:
        self._step("activate")

    def write(self, t: float) -> Status:
        if len(self.commands) == self.params["write_fault_at"]:
            self.fault_reason = "drive tripped"
            return Status.FAULT
        self.output = self.image[self.slot["u"]]
        self.commands.append(self.output)
        return Status.OK

    def on_safe(self) -> None:
        self.output = self.params["safe_value"]
        self._step("safe")

    def on_deactivate(self) -> None:
        self._step("deactivate")

    def on_close(self) -> None:
        self._step("close")


class Gain(Block):
    """u = k * y; raises at a given scan if asked."""

    TYPE = "fake.gain"
    PARAMS = (Param("k", default=2.0), Param("raise_at", "int", default=-1),
              Param("raises", "choice", default="ZeroDivisionError", choices=tuple(_RAISES),
                    doc="what raise_at raises"),
              Param("nonfinite_at", "int", default=-1, doc="write a non-finite u at this scan"),
              Param("nonfinite", "choice", default="nan", choices=("nan", "inf", "-inf")))
    READS = {"y": "m"}
    WRITES = {"u": "m"}

    def reset(self) -> None:
        self.scan = 0

    def update(self, t: float) -> None:
        if self.scan == self.params["raise_at"]:
            raise _RAISES[self.params["raises"]]("gain blew up")
        bad = self.scan == self.params["nonfinite_at"]
        self.scan += 1
        u = float(self.params["nonfinite"]) if bad else self.params["k"] * self.image[self.slot["y"]]
        self.image[self.slot["u"]] = u


class Noop(Block):
    """Copies in to out (ports renamed by the station)."""

    TYPE = "fake.noop"
    READS = {"a": "1"}
    WRITES = {"b": "1"}

    def update(self, t: float) -> None:
        img = self.image
        img[self._o] = img[self._i]

    def on_bind(self) -> None:
        self._i, self._o = self.slot["a"], self.slot["b"]


class Const(Block):
    """Writes a constant into out."""

    TYPE = "fake.const"
    PARAMS = (Param("value", default=1.0),)
    WRITES = {"b": "1"}

    def on_bind(self) -> None:
        self._o = self.slot["b"]

    def update(self, t: float) -> None:
        self.image[self._o] = self.params["value"]


TRACE: list[tuple[str, float, float]] = []
"""Every ``fake.trace`` update, as (instance name, t, input value): tests inspect and clear it."""


class Trace(Block):
    """Copies a to b (in m) and logs each call in TRACE."""

    TYPE = "fake.trace"
    READS = {"a": "m"}
    WRITES = {"b": "m"}

    def on_bind(self) -> None:
        self._i, self._o = self.slot["a"], self.slot["b"]

    def update(self, t: float) -> None:
        x = self.image[self._i]
        TRACE.append((self.name, t, x))
        self.image[self._o] = x


class RowCounter(Block):
    """Reads back the record while the run goes on: how many rows reached the file."""

    TYPE = "fake.row_counter"
    PARAMS = (Param("path", "str"),)
    WRITES = {"rows_seen": "1"}

    def update(self, t: float) -> None:
        with open(self.params["path"]) as f:
            n = sum(1 for _ in f) - 1  # minus the header
        self.image[self.slot["rows_seen"]] = float(n)


HILSPLC_CONTRACT = ">=1.0,<2"
"""The hilsplc contract versions this (test) plugin supports."""


@hookimpl
def hilsplc_device_types() -> list[type[Device]]:
    return [FakeSensor, FakeActuator]


@hookimpl
def hilsplc_block_types() -> list[type[Block]]:
    return [Gain, Noop, Const, RowCounter, Trace]

"""A witness plugin for tests that run ``hilsplc`` in a subprocess (``HILSPLC_PLUGINS=witness``).

``witness.output`` is an output device that appends every lifecycle step and its last command
to a log file (one line each, with the ``time.monotonic()`` it began at: flushed and fsynced),
so that a test can see from outside, even after the process was killed, whether the device was
made safe and closed, and what the last command was. ``witness.source`` is an input that writes
a ramp, and can be told to emit a non-finite value, go silent or raise at a given scan.
"""
from __future__ import annotations

import os
import time
from collections.abc import Mapping
from typing import Any

from hilsplc import Block, Context, Device, Param, Status, hookimpl


class WitnessOutput(Device):
    """Takes u; logs configure/activate/safe/deactivate/close (and the last command) to ``log``."""

    TYPE = "witness.output"
    SIMULATED = True
    PARAMS = (Param("log", "str", doc="the file to append the lifecycle to"),
              Param("configure_time", "float", default=0.0, unit="s", doc="configure() takes this long (a slow drive)"),
              Param("hang_in_safe", "bool", default=False, doc="safe() never returns"),
              Param("raise_in_safe", "bool", default=False, doc="safe() raises (after logging)"))
    SAFE_TIMEOUT = 10.0  # generous: each step fsyncs its log line, which a loaded CI disk can make slow
    READS = {"u": "1"}

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Context):
        super().__init__(name, params, ctx)
        self.last = 0.0

    def _log(self, step: str) -> None:
        with open(self.params["log"], "a") as f:
            f.write(f"{os.getpid()} {self.name} {step} {self.last!r} {time.monotonic()!r}\n")  # when the step began
            f.flush()
            os.fsync(f.fileno())

    def on_configure(self) -> None:
        self._log("configure")
        if self.params["configure_time"]:
            time.sleep(self.params["configure_time"])

    def on_activate(self) -> None:
        self._log("activate")

    def write(self, t: float) -> Status:
        self.last = self.image[self.slot["u"]]
        return Status.OK

    def on_safe(self) -> None:
        self.last = 0.0
        if self.params["hang_in_safe"]:
            import threading
            threading.Event().wait()
        self._log("safe")
        if self.params["raise_in_safe"]:
            raise OSError("drive did not acknowledge the stop")

    def on_deactivate(self) -> None:
        self._log("deactivate")

    def on_close(self) -> None:
        self._log("close")


class WitnessSource(Device):
    """Writes u = t (a ramp); may write NaN/inf, go silent (STALE) or raise from a given scan."""

    TYPE = "witness.source"
    SIMULATED = True
    PARAMS = (Param("bad_at", "int", default=-1, doc="from this scan on, misbehave as 'bad' says"),
              Param("bad", "choice", default="nan", choices=("nan", "inf", "silent", "raise", "slow", "warn")))
    WRITES = {"u": "1"}

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Context):
        super().__init__(name, params, ctx)
        self.scan = 0

    def read(self, t: float) -> Status:
        k, p = self.scan, self.params
        self.scan += 1
        if 0 <= p["bad_at"] <= k:
            bad = p["bad"]
            if bad == "silent":
                return Status.STALE
            if bad == "warn":  # a corrupt frame every 10th scan; the reading goes on
                if k % 10 == 0:
                    self.warn("corrupt_frame", "bad BCC")
                self.image[self.slot["u"]] = t
                return Status.OK
            if bad == "raise":
                raise OSError("device unplugged")
            if bad == "slow":
                import time
                time.sleep(3 * self.ctx.period)  # an overrun storm: every scan takes 3 periods
            else:
                self.image[self.slot["u"]] = float(bad)
                return Status.OK
        self.image[self.slot["u"]] = t
        return Status.OK


class WitnessScale(Block):
    """y = k u; writes a non-finite y from a given scan if asked."""

    TYPE = "witness.scale"
    PARAMS = (Param("k", default=1.0), Param("bad_at", "int", default=-1),
              Param("bad", "choice", default="nan", choices=("nan", "inf", "-inf")))
    READS = {"u": "1"}
    WRITES = {"y": "1"}

    def reset(self) -> None:
        self.scan = 0

    def update(self, t: float) -> None:
        bad = 0 <= self.params["bad_at"] <= self.scan
        self.scan += 1
        self.image[self.slot["y"]] = float(self.params["bad"]) if bad else self.params["k"] * self.image[self.slot["u"]]


HILSPLC_CONTRACT = ">=1.0,<2"
"""The hilsplc contract versions this (test) plugin supports."""


@hookimpl
def hilsplc_device_types() -> list[type[Device]]:
    return [WitnessOutput, WitnessSource]


@hookimpl
def hilsplc_block_types() -> list[type[Block]]:
    return [WitnessScale]

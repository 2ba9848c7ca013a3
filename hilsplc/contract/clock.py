"""The two clocks of the executive, behind one interface.

``now()`` is a monotonic time [s] with an arbitrary origin (the virtual clock starts at
0, the real-time clock is CLOCK_MONOTONIC); ``sleep_until(deadline)`` returns at or after
``deadline``. The executive's scan time is ``t = k * period`` from the first scan. Devices and
models read time only through the station's clock, so the same scan code runs in real time on a
rig and as fast as possible in simulation.

* :class:`VirtualClock` jumps to each deadline at once: deterministic, as fast as the
  code runs. ``advance(dt)`` lets a (fake) device consume virtual time.
* :class:`RealtimeClock` sleeps on CLOCK_MONOTONIC to absolute, phase-aligned
  deadlines (CPython 3.11's ``time.sleep`` uses an absolute deadline internally) and
  can spin on the last ``spin`` seconds for sub-10-microsecond wake-up lateness.
"""
from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    """What the executive and devices need of a clock."""

    virtual: bool

    def now(self) -> float:
        """The current station time [s]."""

    def sleep_until(self, deadline: float) -> None:
        """Return at (or, on a real clock, just after) ``deadline`` [s]."""


class VirtualClock:
    """Virtual time that jumps to the next deadline; starts at ``start`` [s]."""

    virtual = True

    def __init__(self, start: float = 0.0):
        self._t = float(start)

    def now(self) -> float:
        return self._t

    def sleep_until(self, deadline: float) -> None:
        if deadline > self._t:
            self._t = deadline

    def advance(self, dt: float) -> None:
        """Consume ``dt`` seconds of virtual time (a slow device, a long computation)."""
        if dt < 0:
            raise ValueError("virtual time cannot go back")
        self._t += dt


class RealtimeClock:
    """Monotonic wall time. ``spin`` [s]: sleep to ``deadline - spin``, then busy-wait."""

    virtual = False

    def __init__(self, spin: float = 0.0):
        if spin < 0:
            raise ValueError("spin must be >= 0")
        self.spin = spin

    now = staticmethod(time.monotonic)
    """CLOCK_MONOTONIC [s]; a plain builtin, so the hot path's ``clock.now`` costs no Python frame."""

    def sleep_until(self, deadline: float) -> None:
        now = time.monotonic
        remaining = deadline - now() - self.spin
        if remaining > 0:
            time.sleep(remaining)
        if self.spin:
            while now() < deadline:
                pass

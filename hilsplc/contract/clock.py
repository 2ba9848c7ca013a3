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
  spins through a margin before each deadline for microsecond wake-up lateness: a margin it
  learns from its own oversleeps (the default), or a fixed ``spin``.
"""
from __future__ import annotations

import heapq
import math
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


_monotonic, _sleep = time.monotonic, time.sleep  # module globals: a test may replace them

MARGIN_PERCENTILE = 1.0
"""The share of the recent oversleeps the learned margin covers (1: the largest of them). A quantile
below 1 (0.995 was tried) left 10 Hz runs on this VM with a p99 lateness of 21-34 us: at 10 Hz the
window holds 25 s of sleeps and the next long oversleep is often longer than all but the largest."""
MARGIN_GUARD = 20e-6
"""Added to that percentile [s]: the spin's own exit and the scan's first call."""
MARGIN_MAX_SHARE = 0.3
"""The learned margin is at most this share of the period ..."""
MARGIN_MAX = 2e-3
"""... and at most this [s] (2 % of a 10 Hz period): the CPU a spin may cost."""
MARGIN_MIN_SHARE = 0.01
"""... and at least this share of the period: 1 ms at 10 Hz (1 % of a core), where a VM's rare long
oversleeps (0.5-1 ms, seen here) are longer than any in the window; 10 us at 1 kHz."""
MARGIN_WINDOW = 256
"""Oversleeps kept: the margin follows the machine over the last this many sleeps."""
MARGIN_EVERY = 32
"""Sleeps between two updates of the margin."""


class RealtimeClock:
    """Monotonic wall time: sleep to ``deadline - margin``, then busy-wait to the deadline.

    ``spin`` [s] fixes the margin (0: no spin, a plain sleep). ``spin=None`` **learns** it: the clock
    keeps the oversleep of its own last :data:`MARGIN_WINDOW` sleeps (how much later than asked
    ``time.sleep`` returned) and, every :data:`MARGIN_EVERY` sleeps, sets the margin to the largest
    of them (:data:`MARGIN_PERCENTILE`) plus :data:`MARGIN_GUARD`, at least :data:`MARGIN_MIN_SHARE` of
    the period and at most ``min(MARGIN_MAX_SHARE * period, MARGIN_MAX)``. It starts at that bound
    (so the first scans are on time while it learns).
    So the margin fits this machine at 10 Hz and at 1 kHz alike: at 1 kHz with a 1 ns timer slack
    the oversleeps are tens of microseconds, at 10 Hz a VM's are hundreds. The update (a ``max``
    of 256 floats, a few us) runs before a sleep that has the time for it, never in the spin.
    """

    virtual = False

    def __init__(self, spin: float | None = 0.0, *, period: float = 0.0):
        if spin is not None and spin < 0:
            raise ValueError("spin must be >= 0")
        self.learned = spin is None
        self.bound = min(MARGIN_MAX_SHARE * period, MARGIN_MAX) if self.learned else float(spin or 0.0)
        self.floor = min(MARGIN_MIN_SHARE * period, self.bound) if self.learned else self.bound
        if self.learned and not self.bound > 0:
            raise ValueError("a learned spin margin needs the scan period")
        self.spin = self.bound
        """The margin in use [s]."""
        self._over = [0.0] * MARGIN_WINDOW
        self._n = 0
        self._due = False
        self.margins: list[float] = []
        """Every margin the clock set, in order (learned: one per update; :meth:`facts`)."""

    now = staticmethod(time.monotonic)
    """CLOCK_MONOTONIC [s]; a plain builtin, so the hot path's ``clock.now`` costs no Python frame."""

    def sleep_until(self, deadline: float) -> None:
        now = _monotonic
        spin = self.spin
        target = deadline - spin
        remaining = target - now()
        if remaining > 0:
            if self._due and remaining > 1e-3 * 0.2:  # the time for the update: take it before the sleep
                self._update()
                remaining = target - now()
            if remaining > 0:
                _sleep(remaining)
                if self.learned:
                    over = now() - target
                    k = self._n % MARGIN_WINDOW
                    self._over[k] = over if over > 0.0 else 0.0
                    self._n += 1
                    if not self._n % MARGIN_EVERY:
                        self._due = True
        if spin:
            while now() < deadline:
                pass

    def _update(self) -> None:
        self._due = False
        n = min(self._n, MARGIN_WINDOW)
        if n < MARGIN_EVERY:
            return
        k = n - math.ceil(MARGIN_PERCENTILE * n)  # how many of the largest lie above the quantile
        top = heapq.nlargest(k + 1, self._over[:n] if n < MARGIN_WINDOW else self._over)
        self.spin = min(max(top[-1] + MARGIN_GUARD, self.floor), self.bound)
        self.margins.append(self.spin)

    def facts(self) -> dict[str, object]:
        """For the run summary: ``learned``, the margin at the end and its range over the run [us], the
        sleeps measured, and the bound."""
        ms = self.margins or [self.spin]
        return {"learned": self.learned, "margin_us": round(self.spin * 1e6, 1),
                "min_us": round(min(ms) * 1e6, 1), "max_us": round(max(ms) * 1e6, 1),
                "sleeps_measured": self._n, "bound_us": round(self.bound * 1e6, 1)}

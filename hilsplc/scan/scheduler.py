"""Scheduler settings of the scan thread: CPU affinity, SCHED_FIFO, timer slack, and their restore.

:func:`apply_realtime` applies a station's ``scan.realtime`` options to the calling thread
and returns a warning for each setting the system refused (the run goes on without it);
:class:`SchedulerState` remembers the thread's settings before, to restore after the run.
"""
from __future__ import annotations

import ctypes
import os

from hilsplc.station.spec import RealtimeOptions

PR_SET_TIMERSLACK = 29
PR_GET_TIMERSLACK = 30


class SchedulerState:
    """The calling thread's scheduling policy, affinity and timer slack, to restore after a run."""

    def __init__(self) -> None:
        self.policy = os.sched_getscheduler(0)
        self.param = os.sched_getparam(0)
        self.affinity = os.sched_getaffinity(0)
        self.slack = _prctl(PR_GET_TIMERSLACK, 0)

    def restore(self) -> None:
        """Put every setting back; a setting that cannot be restored is left as it is."""
        for step in (lambda: os.sched_setscheduler(0, self.policy, self.param),
                     lambda: os.sched_setaffinity(0, self.affinity),
                     lambda: self.slack is not None and self.slack >= 0 and _prctl(PR_SET_TIMERSLACK, self.slack)):
            try:
                step()
            except OSError:
                pass


def _prctl(option: int, value: int) -> int | None:
    try:
        return int(ctypes.CDLL(None, use_errno=True).prctl(option, value, 0, 0, 0))
    except (OSError, AttributeError):
        return None


def apply_realtime(opts: RealtimeOptions) -> list[str]:
    """Apply the station's real-time options to the calling thread; return warnings for what failed."""
    warnings: list[str] = []
    if opts.cpus is not None:
        try:
            os.sched_setaffinity(0, set(opts.cpus))
        except (OSError, ValueError) as exc:
            warnings.append(f"cannot set CPU affinity to {list(opts.cpus)}: {exc}; running on any CPU")
    if opts.fifo_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(opts.fifo_priority))
        except (OSError, AttributeError) as exc:
            warnings.append(f"cannot switch to SCHED_FIFO priority {opts.fifo_priority} ({exc}); running under "
                            "the normal scheduler (grant CAP_SYS_NICE or LimitRTPRIO=, or run as root)")
    if opts.timer_slack and _prctl(PR_SET_TIMERSLACK, 1) != 0:  # 1 ns
        warnings.append("cannot set the timer slack to 1 ns (prctl failed)")
    return warnings


def describe_realtime(opts: RealtimeOptions) -> str:
    """One line saying what ``opts`` asks of the scan thread (for the log)."""
    parts = [("spin margin learned from the clock's oversleeps" if opts.spin is None
              else f"spin {opts.spin * 1e3:g} ms" if opts.spin else "no spin"),
             f"SCHED_FIFO {opts.fifo_priority}" if opts.fifo_priority is not None else "normal scheduler",
             f"CPUs {list(opts.cpus)}" if opts.cpus is not None else "any CPU",
             "timer slack 1 ns" if opts.timer_slack else "default timer slack"]
    return ", ".join(parts)

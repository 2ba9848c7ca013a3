"""Stop requests: what a signal does to a hilsplc process, from its first instruction to its exit.

:func:`install` puts handlers on SIGINT, SIGTERM and SIGHUP that only *record* the request in a
:class:`StopRequest`; the command's code looks at it where stopping is safe:

* before a run starts (loading and checking the station), the command ends with status 0 and
  says that it was stopped before anything was opened;
* during a run, the scan loop ends after the current scan, then every device is made safe;
* a **second** request while the run is still starting or scanning raises :class:`StopNow`
  in the main thread, so a device hung in ``configure()`` can still be interrupted: the
  executive then still makes every device safe;
* once the shutdown has begun (``shutting_down``), requests are recorded (``during_shutdown``,
  in the summary) and never obeyed, so a signal cannot cut the safe outputs short;
* after the run ended, they are recorded and ignored: the exit status is the run's.

The handlers stay installed until the process exits. This module imports only the standard
library, so that ``hilsplc.entry`` can install the handlers before anything heavy is imported.
"""
from __future__ import annotations

import signal
from types import FrameType

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""The stop signals: SIGHUP too, so a run started over ssh without nohup stops safely on hang-up."""


class StopNow(BaseException):
    """A second stop request: leave what is running now (not an error of any component)."""


class StopRequest:
    """Set from a signal handler (or another thread) to end the run after the current scan."""

    def __init__(self) -> None:
        self.requested = False
        self.why = ""
        self.shutting_down = False
        """Set by the executive before the safe outputs: further requests are only recorded."""
        self.during_shutdown: list[str] = []
        """Requests that arrived once the shutdown had begun (recorded, not obeyed)."""
        self.interruptible = True
        """False once the run has ended: a second request no longer raises."""

    def request(self, why: str) -> None:
        """Record a request (``why``: e.g. the signal's name); see the module docstring."""
        if self.shutting_down or not self.interruptible:
            self.during_shutdown.append(why)
            return
        if self.requested:
            self.why = f"{self.why}, then {why}: interrupted"
            raise StopNow(self.why)
        self.why = why
        self.requested = True


def install(stop: StopRequest) -> None:
    """Make every stop signal call ``stop.request(SIGNAME)`` from now until the process exits."""

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.request(signal.Signals(signum).name)

    for signum in SIGNALS:
        signal.signal(signum, on_signal)

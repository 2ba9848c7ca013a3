"""hilsplc.testing.EmulatorThread and the pty helpers the plugins' emulators share."""
from __future__ import annotations

import os
import sys

import pytest

from hilsplc.testing import EmulatorThread, close_fds, open_raw_pty, wait_until


class Ticker(EmulatorThread):
    def __init__(self) -> None:
        super().__init__()
        self.events: list[str] = []
        self.ticks = 0

    def _open(self) -> None:
        self.events.append("open")

    def _close(self) -> None:
        self.events.append("close")

    def _run(self) -> None:
        while not self._stop.wait(0.001):
            self.ticks += 1


def test_start_opens_once_runs_until_stop_and_stop_closes_idempotently() -> None:
    t = Ticker()
    assert t.start() is t and t.start() is t             # a second start while running: nothing
    wait_until(lambda: t.ticks > 2, 5.0, what="the thread ticking")
    t.stop()
    ticks = t.ticks
    assert t._thread is None and t.events == ["open", "close"]
    t.stop()                                              # idempotent: _close again is the subclass's to bear
    assert t.ticks == ticks
    with Ticker() as u:
        wait_until(lambda: u.ticks > 0, 5.0, what="the thread ticking")
    assert u.events == ["open", "close"] and u._thread is None


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a pty")
def test_open_raw_pty_is_raw_and_the_master_does_not_block() -> None:
    master, slave, port = open_raw_pty()
    try:
        client = os.open(port, os.O_RDWR | os.O_NOCTTY)
        os.write(master, b"a\rb\n")
        assert os.read(client, 16) == b"a\rb\n"             # no CR/LF translation
        with pytest.raises(BlockingIOError):
            os.read(master, 16)                           # nothing echoed back, and no blocking
        os.close(client)
    finally:
        close_fds(master, slave, -1)
    close_fds(master)                                     # already closed: ignored

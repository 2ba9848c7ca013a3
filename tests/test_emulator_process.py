"""hilsplc.testing.EmulatorProcess: an emulator's command line in a child process, for plugin tests."""
from __future__ import annotations

import pytest

from hilsplc.testing import EmulatorProcess

ECHO = """import sys
print("/dev/pts/99", flush=True)
print("ready", flush=True)
for line in sys.stdin:
    print("got " + line.strip(), flush=True)
"""
SERVES_ON = """import signal, sys, time
print("/dev/pts/98", flush=True)
for line in sys.stdin:
    pass
while True:           # stdin closed: serve until a signal
    time.sleep(0.1)
"""


@pytest.fixture
def modules(tmp_path):
    (tmp_path / "emu_echo.py").write_text(ECHO)
    (tmp_path / "emu_serves_on.py").write_text(SERVES_ON)
    (tmp_path / "emu_silent.py").write_text("")
    (tmp_path / "emu_unready.py").write_text('print("/dev/pts/97", flush=True)\nprint("booting", flush=True)\n')
    return tmp_path


def test_the_port_the_commands_and_the_end_at_eof(modules):
    with EmulatorProcess("emu_echo", ready=True, cwd=modules) as emu:
        assert emu.port == "/dev/pts/99"
        assert emu.command("state") == "got state"
    assert emu.proc.returncode == 0  # it ended at the end of its stdin, no signal needed


def test_one_that_serves_on_after_eof_is_terminated(modules):
    emu = EmulatorProcess("emu_serves_on", cwd=modules, ends_at_eof=False)
    emu.close()
    assert emu.proc.returncode == -15


def test_no_port_or_no_ready_is_an_error_and_leaves_no_child(modules):
    with pytest.raises(RuntimeError, match="printed no port"):
        EmulatorProcess("emu_silent", cwd=modules)
    with pytest.raises(RuntimeError, match="expected 'ready', got 'booting'"):
        EmulatorProcess("emu_unready", ready=True, cwd=modules)

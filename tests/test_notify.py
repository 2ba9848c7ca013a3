"""systemd notification: READY once active, WATCHDOG from the scan loop, STOPPING at the end."""
from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading

import pytest
from conftest import ROOT

from hilsplc.systemd.notify import Notifier

# real-time tests on a shared CI machine: count overruns, never fault on them
TOLERANT = ("--set", "scan.overrun.max_scan_periods=1e6", "--set", "scan.overrun.max_consecutive=1000000000")


def test_notifier_from_env_and_abstract_address():
    assert Notifier.from_env({}) is None
    n = Notifier.from_env({"NOTIFY_SOCKET": "@hilsplc-test", "WATCHDOG_USEC": "2000000"})
    assert n is not None and n.watchdog_interval == 1.0
    n.send("X=1")  # nobody listens: must not raise
    n.close()
    other_pid = Notifier.from_env({"NOTIFY_SOCKET": "/x", "WATCHDOG_USEC": "100", "WATCHDOG_PID": "1"})
    assert other_pid.watchdog_interval is None


@pytest.mark.realtime
@pytest.mark.slow
def test_run_notifies_systemd(tmp_path):
    path = str(tmp_path / "notify.sock")
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    server.bind(path)
    server.settimeout(0.2)
    messages = []
    done = threading.Event()

    def listen():  # read as systemd does: at once (the socket's queue is short)
        while not done.is_set():
            try:
                messages.append(server.recv(4096).decode())
            except TimeoutError:
                pass

    listener = threading.Thread(target=listen)
    listener.start()
    env = dict(os.environ, NOTIFY_SOCKET=path, WATCHDOG_USEC="200000")
    r = subprocess.run([sys.executable, "-m", "hilsplc", "run", str(ROOT / "stations/sim-exp1-hils.yaml"),
                        "--clock", "realtime", "--duration", "1", "--set", "scan.period=0.01", *TOLERANT,
                        "--out", str(tmp_path / "run")], capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 0, r.stderr
    done.set()
    listener.join()
    server.close()
    assert messages[0].startswith("READY=1")
    assert messages[-1].startswith("STOPPING=1") and "duration" in messages[-1]
    beats = [m for m in messages if m.startswith("WATCHDOG=1\nSTATUS=t=")]
    assert 7 <= len(beats) <= 11, messages  # every 0.1 s over 1 s

"""The status observers (status.json, the terminal line) and hilsplc status, from hand-made snapshots."""
from __future__ import annotations

import io
import json
import os
import pty
import signal
import subprocess
import sys

import pytest
from conftest import ROOT

from hilsplc.scan.status import StatusFile, TerminalLine, boot_id, process_start, read_run
from hilsplc.testing import wait_until


@pytest.fixture
def run_pid():
    """The pid of a live process whose command line names hilsplc (which alone no longer makes it the run)."""
    p = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()", "hilsplc", "run"],
                         stdin=subprocess.PIPE)
    yield p.pid
    p.stdin.close()
    p.wait(timeout=30)


def snap(**kw):
    base = {"state": "running", "station": "rig", "clock": "virtual", "period": 0.1, "t": 2.9, "duration": 12.0,
            "scans": 30, "overruns": 0, "skipped": 0, "lateness_p99_us": None, "execution_p99_us": 40.0,
            "devices": {"force": {"ok": 29, "stale": 1, "fault": 0, "warnings": 0}}, "warnings": [],
            "fault": None, "ended": None, "exit_code": None, "wall": 0.5, "pid": os.getpid()}
    base.update(kw)
    return base


def hilsplc(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "hilsplc", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


def test_status_file_is_replaced_atomically(tmp_path):
    obs = StatusFile(tmp_path, background=False)
    obs(snap())
    first = json.loads((tmp_path / "status.json").read_text())
    assert first["scans"] == 30 and first["state"] == "running" and first["host"] and first["updated"] > 0
    obs(snap(scans=62, t=6.0, lateness_p99_us=float("nan")))  # a NaN still gives valid JSON
    second = json.loads((tmp_path / "status.json").read_text())
    assert second["scans"] == 62 and second["lateness_p99_us"] is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["status.json"]  # no temporary file left


def test_status_file_write_failure_leaves_no_temp_and_does_not_raise(tmp_path, monkeypatch, caplog):
    obs = StatusFile(tmp_path, background=False)
    obs(snap())

    def refuse(src, dst):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(os, "replace", refuse)
    obs(snap(scans=99))
    obs(snap(scans=100))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["status.json"]
    assert json.loads((tmp_path / "status.json").read_text())["scans"] == 30  # the last good one stays whole
    warnings = [r for r in caplog.records if "cannot write" in r.getMessage()]
    assert len(warnings) == 1 and "Permission denied" in warnings[0].getMessage()  # rate-limited
    monkeypatch.undo()
    obs(snap(scans=101))
    assert json.loads((tmp_path / "status.json").read_text())["scans"] == 101  # it recovers


def test_status_file_writes_from_a_thread_and_the_end_at_once(tmp_path):
    obs = StatusFile(tmp_path)
    obs(snap(scans=1))
    assert obs.flush() and json.loads((tmp_path / "status.json").read_text())["scans"] == 1
    obs(snap(scans=2))
    obs(snap(state="ended", ended="duration", scans=3))  # written before the call returns
    assert json.loads((tmp_path / "status.json").read_text())["scans"] == 3
    obs(snap(scans=4))  # nothing after the end
    obs._thread.join(timeout=30)
    assert not obs._thread.is_alive() and json.loads((tmp_path / "status.json").read_text())["scans"] == 3


def test_status_file_never_creates_the_run_directory(tmp_path, caplog):
    StatusFile(tmp_path / "not-yet", background=False)(snap())
    assert not (tmp_path / "not-yet").exists() and not caplog.records


class Tty(io.StringIO):
    def isatty(self):
        return True


@pytest.fixture(autouse=True)
def _wide_terminal(monkeypatch):
    """The terminal line is cut to the terminal's width (``COLUMNS`` first): these tests read whole lines, on
    a terminal of 120 columns whatever runs them (pytest-xdist sets COLUMNS=80 in its workers)."""
    monkeypatch.setenv("COLUMNS", "120")


def test_terminal_line_is_cut_to_the_terminal_width(monkeypatch):
    monkeypatch.setenv("COLUMNS", "40")
    out = Tty()
    TerminalLine(out)(snap(clock="realtime", duration=None, overruns=4, lateness_p99_us=123.4,
                           fault={"reason": "stale", "component": "devices.force"}))
    line = out.getvalue().removeprefix("\r\033[K")
    assert len(line) == 39 and line.endswith("…") and "\n" not in line


def test_terminal_line_on_a_tty():
    out = Tty()
    line = TerminalLine(out)
    line(snap(state="running", scans=0, t=0.0))
    line(snap())
    line(snap(state="ended", ended="duration", t=11.9, scans=120, exit_code=0))
    text = out.getvalue()
    assert text.count("\r\033[K") == 3 and text.endswith("\n") and text.count("\n") == 1
    assert "t 3.0 / 12 s (25 %)" in text and "30 scans" in text and "1 stale" in text
    assert "t 12.0 / 12 s (100 %)" in text
    assert "ran its full duration" in text.split("\r\033[K")[-1]


def test_terminal_line_real_time_shows_overruns_and_lateness():
    out = Tty()
    TerminalLine(out)(snap(clock="realtime", duration=None, overruns=4, lateness_p99_us=123.4,
                           fault={"reason": "stale", "component": "devices.force"}))
    text = out.getvalue()
    assert "t 3.0 s" in text and "4 overruns" in text and "late p99 123 us" in text
    assert "FAULT devices.force: stale" in text


def test_terminal_line_writes_nothing_when_not_a_tty():
    out = io.StringIO()
    line = TerminalLine(out)
    line(snap())
    line(snap(state="ended", ended="duration"))
    assert out.getvalue() == ""


def test_status_of_a_running_run(tmp_path, run_pid):
    StatusFile(tmp_path, background=False)(snap(warnings=["x: slow"], pid=run_pid, pid_start=process_start(run_pid),
                                                 boot_id=boot_id()))
    r = hilsplc("status", tmp_path)
    assert r.returncode == 0, r.stderr
    assert f"running (process {run_pid} alive, updated" in r.stdout
    assert "t 3.0 / 12 s (25 %), 30 scans, 0 overruns" in r.stdout
    assert "device force: OK 29, STALE 1, FAULT 0, warnings 0" in r.stdout and "warning: x: slow" in r.stdout
    j = json.loads(hilsplc("status", tmp_path, "--json").stdout)
    assert j["alive"] is True and j["scans"] == 30


def test_status_of_a_killed_run(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    StatusFile(tmp_path, background=False)(snap(pid=int(dead.stdout)))
    run = read_run(tmp_path)
    assert run["alive"] is False
    assert run["alive_how"] == ""
    start = process_start(os.getpid())
    StatusFile(tmp_path, background=False)(snap(pid=os.getpid(), pid_start=start - 1))  # alive: the pid was reused
    run = read_run(tmp_path)
    assert run["alive"] is False and run["alive_how"].startswith(f"pid {os.getpid()} is now another process")
    r = hilsplc("status", tmp_path, "--watch")  # returns: the run will never end
    assert r.returncode == 0 and "NOT RUNNING" in r.stdout and "hilsplc safe" in r.stdout


def test_status_json_records_the_start_time_and_boot_of_the_run_s_own_process(tmp_path):
    StatusFile(tmp_path, background=False)(snap())
    data = json.loads((tmp_path / "status.json").read_text())
    assert data["pid"] == os.getpid() and data["pid_start"] == process_start(os.getpid()) > 0
    assert data["boot_id"] == boot_id() and len(data["boot_id"]) == 36
    run = read_run(tmp_path)
    assert run["alive"] is True and run["alive_how"] == ""  # the run's own process: pid and start time match


def test_a_live_process_named_hilsplc_with_another_start_time_is_not_the_run(tmp_path, run_pid):
    wait_until(lambda: b"hilsplc" in open(f"/proc/{run_pid}/cmdline", "rb").read(), 10, what="the exec")
    StatusFile(tmp_path, background=False)(snap(pid=run_pid, pid_start=process_start(run_pid) + 1,
                                                 boot_id=boot_id()))
    r = hilsplc("status", tmp_path)
    assert r.returncode == 0, r.stderr
    assert f"NOT RUNNING: process {run_pid} is gone (pid {run_pid} is now another process" in r.stdout
    assert json.loads(hilsplc("status", tmp_path, "--json").stdout)["alive"] is False


def test_a_pid_of_an_earlier_boot_is_not_the_run(tmp_path):
    StatusFile(tmp_path, background=False)(snap(boot_id="00000000-0000-0000-0000-000000000000"))
    run = read_run(tmp_path)
    assert run["alive"] is False and run["alive_how"].startswith("the machine was rebooted since")


def test_an_older_status_json_without_a_start_time_is_judged_by_the_pid_alone(tmp_path, run_pid):
    (tmp_path / "status.json").write_text(json.dumps(snap(pid=run_pid)))  # as an older hilsplc wrote it
    r = hilsplc("status", tmp_path)
    assert r.returncode == 0, r.stderr
    assert (f"running (process {run_pid} alive; judged by the pid alone: status.json has no start time "
            f"(an older record)") in r.stdout
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    (tmp_path / "status.json").write_text(json.dumps(snap(pid=int(dead.stdout))))
    assert read_run(tmp_path)["alive"] is False


def test_status_of_a_finished_run_reads_the_summary(tmp_path):
    StatusFile(tmp_path, background=False)(snap())  # the last status before the end
    summary = {"station": "rig", "clock": "realtime", "period": 0.1, "requested_duration": 12.0, "ended": "fault",
               "reason": "devices.force: stale", "exit_code": 3, "scans": 40, "skipped_scans": 2, "duration": 4.0,
               "wall_time": 4.1, "warnings": ["w1"], "fault": {"reason": "stale", "component": "devices.force"},
               "timing": {"overruns": 1, "lateness": {"p99": 55.0}, "execution": {"p99": 41.0}}}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    run = read_run(tmp_path)
    assert (run["state"], run["scans"], run["t"], run["overruns"], run["exit_code"]) == ("ended", 40, 3.9, 1, 3)
    assert run["devices"]["force"]["stale"] == 1  # the counts come from the last status
    r = hilsplc("status", tmp_path.parent / tmp_path.name, "--watch")
    assert r.returncode == 0
    assert "ended by a fault: devices.force: stale, exit status 3" in r.stdout
    assert "FAULT in devices.force: stale" in r.stdout and "lateness p99 55 us" in r.stdout
    assert "t 4.0 / 12 s (33 %), 40 scans, 1 overruns, 2 skipped" in r.stdout
    (tmp_path / "status.json").unlink()  # an older run, or a status never written: the summary alone
    assert read_run(tmp_path.parent)["scans"] == 40  # a folder of runs: its newest run


def test_status_of_no_run_is_a_user_error(tmp_path):
    r = hilsplc("status", tmp_path)
    assert r.returncode == 2 and "not a run directory" in r.stderr and "Traceback" not in r.stderr
    (tmp_path / "status.json").write_text("{not json")
    r = hilsplc("status", tmp_path)
    assert r.returncode == 2 and "status.json: cannot read" in r.stderr


def test_status_watch_follows_the_run_until_it_ends(tmp_path, run_pid):
    obs = StatusFile(tmp_path, background=False)
    obs(snap(pid=run_pid))
    p = subprocess.Popen([sys.executable, "-m", "hilsplc", "status", str(tmp_path), "--watch", "--json",
                          "--interval", "0.05"], stdout=subprocess.PIPE, text=True)
    try:
        first = json.loads(p.stdout.readline())
        assert first["state"] == "running"
        obs(snap(state="ended", ended="stopped", exit_code=0, scans=50, t=4.9))
        lines = p.stdout.read().splitlines()
        assert p.wait(timeout=30) == 0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert json.loads(lines[-1])["state"] == "ended" and json.loads(lines[-1])["scans"] == 50


@pytest.mark.parametrize("value", ["0", "-1", "nan"])
def test_status_watch_interval_must_be_positive(tmp_path, value):
    StatusFile(tmp_path, background=False)(snap())
    r = hilsplc("status", tmp_path, "--watch", "--interval", value)
    assert r.returncode == 2 and "--interval" in r.stderr



# ---- end to end, through hilsplc run ---------------------------------------------------------------

STATION = ROOT / "stations/sim-exp1-hils.yaml"
TOLERANT = ("--set", "scan.overrun.max_scan_periods=1e6", "--set", "scan.overrun.max_consecutive=1000000000")


@pytest.mark.slow
def test_a_virtual_run_leaves_its_final_status(tmp_path):
    out = tmp_path / "run"
    r = hilsplc("run", STATION, "--duration", "2", "--out", out)
    assert r.returncode == 0, r.stderr
    status = json.loads((out / "status.json").read_text())
    assert (status["state"], status["ended"], status["scans"], status["exit_code"]) == ("ended", "duration", 20, 0)
    assert status["devices"]["force"]["ok"] == 20 and not list(out.glob(".status*"))
    assert "\r" not in r.stderr  # stderr is not a terminal: no live line
    s = hilsplc("status", out)
    assert s.returncode == 0 and "ran its full duration, exit status 0" in s.stdout
    assert "t 2.0 / 2 s (100 %), 20 scans" in s.stdout and "device force: OK 20, STALE 0, FAULT 0" in s.stdout


def start_realtime(out, *extra):
    return subprocess.Popen([sys.executable, "-m", "hilsplc", "run", str(STATION), "--clock", "realtime",
                             "--duration", "600", *TOLERANT, "--out", str(out), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def running_status(out):
    try:
        s = json.loads((out / "status.json").read_text())
    except (OSError, ValueError):
        return None
    return s if s["state"] == "running" and s["scans"] > 0 else None


@pytest.mark.realtime
@pytest.mark.slow
def test_a_real_time_run_publishes_its_status_while_it_runs(tmp_path):
    out = tmp_path / "run"
    p = start_realtime(out)
    try:
        first = wait_until(lambda: running_status(out), 30, what="a status.json with scans")
        later = wait_until(lambda: (s := running_status(out)) and s["scans"] > first["scans"] and s, 30,
                           what="a newer status.json")
        assert later["pid"] == p.pid and later["lateness_p99_us"] is not None
        s = hilsplc("status", out)
        assert f"running (process {p.pid} alive" in s.stdout and "lateness p99" in s.stdout
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=60) == 0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    s = hilsplc("status", out)
    assert "stopped by SIGTERM, exit status 0" in s.stdout, s.stdout


@pytest.mark.realtime
@pytest.mark.slow
def test_status_of_a_run_killed_with_sigkill(tmp_path):
    out = tmp_path / "run"
    p = start_realtime(out)
    try:
        wait_until(lambda: running_status(out), 30, what="a status.json with scans")
    finally:
        p.kill()
        p.wait()
    s = hilsplc("status", out)
    assert "NOT RUNNING" in s.stdout and f"process {p.pid} is gone" in s.stdout


def test_the_live_line_on_a_terminal(tmp_path):
    master, slave = pty.openpty()
    p = subprocess.Popen([sys.executable, "-m", "hilsplc", "run", str(STATION), "--duration", "2", "--out",
                          str(tmp_path / "run")], stdout=subprocess.DEVNULL, stderr=slave)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:  # EIO: the process closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    assert p.wait(timeout=60) == 0
    text = b"".join(chunks).decode()
    assert "\r\x1b[K" in text and "t 2.0 / 2 s (100 %)" in text and "ran its full duration" in text
    assert text.endswith("\n")

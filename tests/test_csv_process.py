"""record.csv_writer: process: the CSV rows formatted and written by a writer process fed through shared
memory. The files are the scan thread's, byte for byte; a killed run loses no committed row; a full disk,
a dead writer and a writer that falls behind fault the record with the reason."""
from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT

from hilsplc.analysis.runs import load_run
from hilsplc.errors import RecordError
from hilsplc.scan.executive import EXIT_OK
from hilsplc.session import Session
from hilsplc.testing import wait_until

EXP1 = ROOT / "stations/sim-exp1-hils.yaml"
TASKS = ROOT / "stations/sim-exp1-hils-1khz-sensor.yaml"
sys.path.insert(0, str(ROOT / "bench"))


def run(station: Path, out: Path, *sets: str, duration: float = 5.0):
    session = Session(station, overrides=list(sets))
    return session.executive(out, duration=duration).run()


@pytest.mark.parametrize("station, sets, files", [
    (EXP1, (), ("scan.csv",)),
    (EXP1, ("record.every=3",), ("scan.csv",)),
    (TASKS, ("tasks.fast.record_every=7",), ("scan.csv", "scan.fast.csv")),
])
def test_the_writer_process_writes_the_scan_threads_files_byte_for_byte(tmp_path, station, sets, files):
    a = run(station, tmp_path / "scan", *sets, "record.csv_writer=scan")
    b = run(station, tmp_path / "process", *sets, "record.csv_writer=process")
    assert a.exit_code == b.exit_code == EXIT_OK
    for f in files:
        assert (tmp_path / "scan" / f).read_bytes() == (tmp_path / "process" / f).read_bytes(), f
    assert load_run(tmp_path / "process").t.size == a.summary["scans"] // (3 if "record.every=3" in sets else 1) + (
        1 if "record.every=3" in sets else 0)


def test_the_writer_process_is_the_default_and_a_station_resolves_as_before():
    st = Session(EXP1).station
    assert st.record.csv_writer == "process" and "csv_writer" not in st.resolved["record"]
    st = Session(EXP1, overrides=["record.csv_writer=scan"]).station
    assert st.record.csv_writer == "scan" and st.resolved["record"]["csv_writer"] == "scan"


def test_a_dead_writer_is_seen_by_health_and_faults_the_record(tmp_path):
    session = Session(EXP1, overrides=["record.csv_writer=process"])
    rec = session.recorder(tmp_path / "run")
    rec.open({"station": "x", "ended": None})
    row = rec.bind_row()
    row(0.0)
    assert rec.health() is None
    assert rec._proc is not None
    rec._proc.proc.kill()
    rec._proc.proc.wait()
    assert "the CSV writer process ended early" in (rec.health() or "")
    problems = rec.close({"station": "x", "ended": "duration"})
    assert any("ended early" in p for p in problems)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["ended"] == "fault" and summary["fault"]["component"] == "record"


def test_a_writer_that_falls_behind_a_whole_ring_raises_record_error(tmp_path, monkeypatch):
    import hilsplc.record.ring as ring
    monkeypatch.setattr(ring, "capacity_for", lambda width: 8)
    session = Session(EXP1, overrides=["record.csv_writer=process"])
    rec = session.recorder(tmp_path / "run")
    rec.open({"station": "x", "ended": None})
    assert rec._proc is not None
    os.kill(rec._proc.proc.pid, signal.SIGSTOP)  # the writer stalls
    try:
        row = rec.bind_row()
        for k in range(8):
            row(k * 0.1)
        with pytest.raises(RecordError, match="fell behind by 8 rows"):
            row(0.8)
    finally:
        os.kill(rec._proc.proc.pid, signal.SIGCONT)
    rec.close({"station": "x", "ended": "fault"})
    assert len((tmp_path / "run" / "scan.csv").read_text().splitlines()) == 1 + 8  # every row it had taken


def test_a_full_disk_under_the_writer_is_seen_by_health_with_the_reason(tmp_path, monkeypatch):
    import hilsplc.record.csv_process as cp
    full = os.open("/dev/full", os.O_WRONLY)  # every write: ENOSPC
    real_init = cp.CsvWriterProcess.__init__

    def init(self, tables, values, name="scan.csv"):
        real_init(self, [cp.TableSpec(full, t.columns, t.every, t.end) for t in tables], values, name)

    monkeypatch.setattr(cp.CsvWriterProcess, "__init__", init)
    session = Session(EXP1, overrides=["record.csv_writer=process"])
    rec = session.recorder(tmp_path / "run")
    try:
        rec.open({"station": "x", "ended": None})
        rec.bind_row()(0.0)
        wait_until(lambda: rec.health() is not None, 10, what="the writer's failure")
        assert rec.health() == f"/dev/full: {os.strerror(28)}"
    finally:
        problems = rec.close({"station": "x", "ended": "duration"})
        os.close(full)
    assert problems and problems[0] == f"/dev/full: {os.strerror(28)}"


def test_a_ring_that_cannot_be_made_says_so(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "hilsplc", "run", str(EXP1), "--set", "record.csv_writer=process",
                        "--duration", "1", "--out", str(out)], capture_output=True, text=True, timeout=120, cwd=ROOT,
                       preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000)))
    assert r.returncode == 3 and "the CSV writer's ring of" in r.stderr and "cannot be made" in r.stderr, r.stderr


@pytest.mark.realtime
@pytest.mark.slow
def test_sigkill_at_1khz_with_1000_signals_loses_no_committed_row(tmp_path):
    from scale import station_text
    station = tmp_path / "chain.yaml"
    text = station_text(999, "csv-p")  # record: {format: csv, csv_writer: process}
    assert "csv_writer: process" in text
    station.write_text(text.replace("scan: {period: 1 ms}", "scan: {period: 1 ms, clock: realtime, "
                                    "overrun: {max_consecutive: 100000, max_scan_periods: 1000}}"))
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "hilsplc", "run", str(station), "--duration", "120",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    csv = out / "scan.csv"

    def rows() -> int:
        try:
            return csv.read_bytes().count(b"\n") - 1
        except FileNotFoundError:
            return 0

    wait_until(lambda: rows() >= 500, 60, interval=0.05, what=lambda: f"500 rows in {csv}, {rows()}")
    writers = _writers_of(proc.pid)
    assert len(writers) == 1
    proc.kill()
    proc.wait(timeout=10)
    seen = rows()
    wait_until(lambda: not _alive(writers[0]), 10, what="the writer process to finish its rows and exit")
    lines = csv.read_text().splitlines()
    assert len(lines[0].split(",")) == 1 + 1000
    assert len(lines) - 1 >= seen and all(len(line.split(",")) == 1001 for line in lines[1:])
    times = [round(float(line.split(",")[0]) * 1000) for line in lines[1:]]
    assert times[0] == 0 and all(b > a for a, b in zip(times, times[1:]))


def _writers_of(parent: int) -> list[int]:
    """The pids of the writer processes (hilsplc.record.csv_process) whose parent is ``parent``."""
    pids = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                stat = (p / "stat").read_text()
                cmd = (p / "cmdline").read_bytes()
            except OSError:
                continue
            if b"hilsplc.record.csv_process" in cmd and int(stat[stat.rindex(")") + 2:].split()[1]) == parent:
                pids.append(int(p.name))
    return pids


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return not Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] == "Z"


def test_a_helper_process_imports_what_the_run_imports(tmp_path, monkeypatch):
    """The writers are ``python -m`` of a hilsplc module: a child started plainly finds nothing that the
    run put on its ``sys.path`` itself (a source tree run from ``bench/``). module_argv gives it ours."""
    from hilsplc.contract.child import module_argv
    pkg = tmp_path / "only_here"
    pkg.mkdir()
    (pkg / "probe_child.py").write_text("import sys\nprint('found', *sys.argv[1:])\n")
    monkeypatch.syspath_prepend(str(pkg))
    plain = subprocess.run([sys.executable, "-m", "probe_child", "a"], capture_output=True, text=True,
                           cwd=tmp_path)
    assert plain.returncode != 0 and "No module named probe_child" in plain.stderr  # the old way: lost
    ours = subprocess.run(module_argv("probe_child", "a", "b c"), capture_output=True, text=True, cwd=tmp_path)
    assert ours.returncode == 0, ours.stderr
    assert ours.stdout == "found a b c\n"

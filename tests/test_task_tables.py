"""The record's tables of a multi-task run (scan.TASK.csv) and decimated tables (record.every): what a full
disk, a deleted or replaced table, a failed open and a decimated record do, as scan.csv's tests say of it."""
from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest
from test_tasks import TWO, table

from hilsplc.analysis.runs import load_run
from hilsplc.contract.clock import VirtualClock
from hilsplc.errors import RecordError, StationError
from hilsplc.record.recorder import Recorder
from hilsplc.scan.executive import EXIT_FAULT, EXIT_OK, Executive
from hilsplc.scan.tasks import record_every, record_layout
from hilsplc.station.assembly import build

ENOSPC = os.strerror(errno.ENOSPC)


def recorder_of(station, out: Path) -> tuple[Recorder, object]:
    assembly = build(station, VirtualClock())
    cols, tables = record_layout(assembly)
    every, task_every = record_every(station)
    rec = Recorder(out, assembly.image, station_text=station.text, fsync_interval=0, columns=cols, tables=tables,
                   every=every, task_every=task_every)
    return rec, assembly


def test_a_full_disk_on_a_task_table_faults_the_run_and_leaves_only_complete_rows(station_from, tmp_path,
                                                                                   monkeypatch):
    rec, assembly = recorder_of(station_from(TWO), tmp_path / "run")
    real, state = os.pwrite, {"rows": 20, "full": False}

    def pwrite(fd: int, data: bytes, offset: int) -> int:
        fast = os.readlink(f"/proc/self/fd/{fd}").endswith("scan.fast.csv")
        if fast and state["full"]:
            raise OSError(errno.ENOSPC, ENOSPC)
        if fast and bytes(data[:1]).isdigit():
            if state["rows"] == 0:
                state["full"] = True
                return real(fd, bytes(data[:len(data) // 2]), offset)  # a short write, then nothing fits
            state["rows"] -= 1
        return real(fd, data, offset)

    monkeypatch.setattr(os, "pwrite", pwrite)
    result = Executive(assembly, recorder=rec, duration=0.1).run()
    monkeypatch.setattr(os, "pwrite", real)
    assert result.exit_code == EXIT_FAULT and result.fault["component"] == "record"
    assert f"scan.fast.csv: {ENOSPC}" in result.reason
    text = (tmp_path / "run" / "scan.fast.csv").read_text()
    assert text.endswith("\n") and len(text.splitlines()) == 1 + 20  # the header and the 20 rows that fit
    assert result.summary["safe_state"]["actuator"]["safe"] == "done"


@pytest.mark.parametrize("how, says", [("delete", "scan.fast.csv was deleted"),
                                        ("replace", "scan.fast.csv was replaced by another file"),
                                        ("move", "scan.fast.csv was moved away")])
def test_health_sees_a_task_table_deleted_replaced_or_moved(station_from, tmp_path, how, says):
    rec, _ = recorder_of(station_from(TWO), tmp_path / "run")
    rec.open({"station": "two", "ended": None})
    try:
        assert rec.health() is None
        path = tmp_path / "run" / "scan.fast.csv"
        if how == "delete":
            path.unlink()
        elif how == "replace":
            path.rename(tmp_path / "old.csv")
            path.write_text("t[s]\n")
        else:
            path.rename(tmp_path / "elsewhere.csv")
        assert rec.health() is not None and says in rec.health()
    finally:
        problems = rec.close({"station": "two", "ended": "duration"})
    assert any(says in p for p in problems)


def test_a_failed_open_removes_the_task_tables_it_made(station_from, tmp_path, monkeypatch):
    rec, _ = recorder_of(station_from(TWO), tmp_path / "run")
    real = os.pwrite

    def pwrite(fd: int, data: bytes, offset: int) -> int:
        if os.readlink(f"/proc/self/fd/{fd}").endswith("scan.fast.csv"):
            raise OSError(errno.ENOSPC, ENOSPC)
        return real(fd, data, offset)

    monkeypatch.setattr(os, "pwrite", pwrite)
    with pytest.raises(RecordError, match=f"scan.fast.csv: {ENOSPC}"):
        rec.open({"station": "two", "ended": None})
    monkeypatch.setattr(os, "pwrite", real)
    assert not (tmp_path / "run").exists() or not any((tmp_path / "run").iterdir())


def test_a_task_table_that_cannot_be_cut_back_at_close_is_a_problem(station_from, tmp_path, monkeypatch):
    rec, assembly = recorder_of(station_from(TWO), tmp_path / "run")
    rec.open({"station": "two", "ended": None})
    real = os.fsync
    fast_fd = rec.task_tables["fast"].fd

    def fsync(fd: int) -> None:
        if fd == fast_fd:
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    problems = rec.close({"station": "two", "ended": "duration"})
    assert any(p.endswith(f"scan.fast.csv: {os.strerror(errno.EIO)}") for p in problems), problems


# ---- record.every -----------------------------------------------------------------------------

def test_record_every_keeps_every_nth_scan_with_its_number_and_the_statistics_of_all(station_from, tmp_path):
    st = station_from(TWO.split("tasks:")[0].replace("1 ms", "0.1") + "record: {every: 3}\ndevices:\n"
                      "  sensor: {type: fake.sensor}\nblocks:\n  g: {type: fake.gain}\n")
    assert st.record.every == 3 and st.resolved["record"]["every"] == 3
    out = tmp_path / "run"
    rec, assembly = recorder_of(st, out)
    result = Executive(assembly, recorder=rec, duration=1.0).run()
    assert result.exit_code == EXIT_OK and result.scans == 10
    lines = (out / "scan.csv").read_text().splitlines()
    assert lines[0].startswith("t[s],scan[1],y[m]")
    assert [row.split(",")[:2] for row in lines[1:]] == [["0.0", "0"], ["0.3", "3"], ["0.6", "6"], ["0.9", "9"]]
    assert result.summary["record_every"] == 3 and result.summary["timing"]["execution"]["count"] == 10
    assert result.summary["replayable"] is False and "record.every" in result.summary["replay"]["not_replayable"]
    run = load_run(out)
    assert list(run.t) == [0.0, 0.3, 0.6, 0.9] and list(run.columns["scan"]) == [0, 3, 6, 9]


def test_a_task_decimates_its_own_table(station_from, tmp_path):
    st = station_from(TWO.replace("fast: {period: 1 ms}", "fast: {period: 1 ms, record_every: 4}"))
    assert st.resolved["tasks"]["fast"]["record_every"] == 4
    rec, assembly = recorder_of(st, tmp_path / "run")
    result = Executive(assembly, recorder=rec, duration=0.01).run()
    assert result.exit_code == EXIT_OK
    fast, slow = table(tmp_path / "run" / "scan.fast.csv"), table(tmp_path / "run" / "scan.csv")
    assert [r["scan"] for r in fast] == [0, 4, 8] and [r["t"] for r in fast] == [0.0, 0.004, 0.008]
    assert [r["t"] for r in slow] == [0.0, 0.005] and "scan" not in slow[0]
    assert load_run(tmp_path / "run", "fast").t.size == 3


@pytest.mark.parametrize("text, key", [
    ("record: {every: 0}\n", "record.every"),
    ("record: {every: 1.5}\n", "record.every"),
])
def test_record_every_is_checked(station_from, text, key):  # (with MCAP it is allowed: test_record_mcap.py)
    with pytest.raises(StationError) as info:
        station_from("station: {name: x}\nscan: {period: 0.1}\nblocks:\n  c: {type: fake.const}\n" + text)
    assert info.value.key == key


def test_a_task_record_every_is_checked(station_from):
    with pytest.raises(StationError) as info:
        station_from(TWO.replace("fast: {period: 1 ms}", "fast: {period: 1 ms, record_every: 0}"))
    assert info.value.key == "tasks.fast.record_every"

"""The run record under failure: a full disk, a deleted or moved run directory, an unwritable --out.

The contract is :class:`hilsplc.record.recorder.Recorder`'s docstring: a failed row raises RecordError and
leaves no partial row, ``health()`` names what happened to the directory, ``close()`` returns the
problems (never raises for an OSError) and writes the final summary wherever that is still
possible, and a failed ``open()`` leaves nothing behind that it created.
"""
from __future__ import annotations

import errno
import json
import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path

import fakes
import pytest
from conftest import FAKE_STATION, ROOT

from hilsplc.contract.clock import VirtualClock
from hilsplc.errors import RecordError
from hilsplc.record.recorder import Recorder
from hilsplc.scan.executive import EXIT_FAULT, Executive
from hilsplc.station.assembly import build

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux file-system semantics")

ENOSPC = os.strerror(errno.ENOSPC)  # "No space left on device"


class FullDisk:
    """os.pwrite as a disk that fills up: ``rows`` more rows of scan.csv fit, the next one only half,
    and from then on every write fails with ENOSPC, as on a real full file system. With
    ``overwrite=True`` a write within a file's allocated size still succeeds (ext4, tmpfs); without,
    even that fails (a copy-on-write file system)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, rows: int, *, overwrite: bool = False):
        self.rows = rows
        self.full = False
        self.overwrite = overwrite
        self._real = os.pwrite
        monkeypatch.setattr(os, "pwrite", self.pwrite)

    def pwrite(self, fd: int, data: bytes, offset: int) -> int:
        if self.full:
            if self.overwrite and offset + len(data) <= os.fstat(fd).st_size:
                return self._real(fd, data, offset)
            raise OSError(errno.ENOSPC, ENOSPC)
        if os.readlink(f"/proc/self/fd/{fd}").endswith("/scan.csv") and bytes(data[:1]).isdigit():
            if self.rows == 0:
                self.full = True
                return self._real(fd, bytes(data[:len(data) // 2]), offset)  # a short write: the disk filled
            self.rows -= 1
        return self._real(fd, data, offset)


def lines(path: Path) -> list[str]:
    return path.read_text().splitlines()


def assert_complete_rows(csv: Path, rows: int) -> None:
    """scan.csv holds the header and exactly ``rows`` complete rows, and ends with a newline."""
    data = csv.read_bytes()
    assert data.endswith(b"\n"), data[-80:]
    text = lines(csv)
    assert len(text) == rows + 1, text[-3:]
    ncol = len(text[0].split(","))
    assert all(len(row.split(",")) == ncol for row in text[1:])


def assert_no_temporary_file(run_dir: Path) -> None:
    assert not (run_dir / "summary.json.tmp").exists(), sorted(p.name for p in run_dir.iterdir())


@pytest.fixture
def fake(station_from):
    """(assembly, station) of the fake station: a sensor, a gain, an actuator."""
    st = station_from(FAKE_STATION)
    return build(st, VirtualClock()), st


@pytest.fixture
def recorder(fake, tmp_path):
    """An open Recorder of the fake station in tmp_path/run (no fsync thread); closed at teardown."""
    assembly, st = fake
    rec = Recorder(tmp_path / "run", assembly.image, station_text=st.text, fsync_interval=0)
    rec.open({"station": "fake", "ended": None})
    yield rec
    rec.close()


def run_with(fake, out: Path, **kw: object) -> tuple[Recorder, object]:
    assembly, st = fake
    rec = Recorder(out, assembly.image, station_text=st.text, fsync_interval=0)
    return rec, Executive(assembly, recorder=rec, duration=2.0, **kw).run()


# --------------------------------------------------------------------------- a full disk

def test_a_full_disk_mid_row_raises_record_error_and_leaves_no_partial_row(recorder, monkeypatch, caplog):
    disk = FullDisk(monkeypatch, rows=3)
    row = recorder.bind_row()
    for k in range(3):
        row(k * 0.1)
    with pytest.raises(RecordError, match=f"run/scan.csv: {ENOSPC}$") as info:
        row(0.3)
    assert disk.full
    assert_complete_rows(recorder.csv_path, 3)  # cut back at once, before close
    assert recorder.health() == str(info.value)
    with caplog.at_level(logging.ERROR, logger="hilsplc"):
        problems = recorder.close({"station": "fake", "ended": "fault"})
    assert problems[0] == str(info.value)
    assert f"summary.json: {ENOSPC}" in problems  # the disk is still full: said, never raised
    assert f"summary.json: {ENOSPC}" in caplog.text
    assert_complete_rows(recorder.csv_path, 3)
    assert json.loads((recorder.dir / "summary.json").read_text())["ended"] is None
    assert_no_temporary_file(recorder.dir)


def test_on_a_full_disk_the_final_summary_overwrites_the_space_the_first_one_reserved(recorder, monkeypatch):
    first = (recorder.dir / "summary.json").read_bytes()
    assert len(first) >= 64 * 1024 and json.loads(first)["ended"] is None  # blank-padded, valid JSON
    FullDisk(monkeypatch, rows=1, overwrite=True)
    row = recorder.bind_row()
    row(0.0)
    with pytest.raises(RecordError) as info:
        row(0.1)
    problems = recorder.close({"station": "fake", "ended": "fault", "timing": {"p99": 1.5}})
    assert problems == [str(info.value)]  # the summary got written: not a problem
    summary = json.loads((recorder.dir / "summary.json").read_text())
    assert summary["ended"] == "fault" and summary["record_problems"] == problems
    assert summary["timing"] == {"p99": 1.5}
    assert_complete_rows(recorder.csv_path, 1)
    assert_no_temporary_file(recorder.dir)


def test_a_full_disk_faults_the_run_through_the_executive(fake, tmp_path, monkeypatch):
    FullDisk(monkeypatch, rows=5)
    rec, result = run_with(fake, tmp_path / "run")
    assert result.exit_code == EXIT_FAULT and result.ended == "fault"
    assert result.fault["component"] == "record"
    assert f"scan.csv: {ENOSPC}" in result.fault["reason"]
    assert ("actuator", "safe") in fakes.EVENTS and ("actuator", "close") in fakes.EVENTS
    assert result.scans == 5
    assert_complete_rows(tmp_path / "run" / "scan.csv", 5)
    assert_no_temporary_file(tmp_path / "run")
    assert any(ENOSPC in p for p in rec.problems)


def test_a_row_on_dev_full_raises_record_error_naming_the_file(recorder):
    row = recorder.bind_row()
    row(0.0)
    full = os.open("/dev/full", os.O_WRONLY)
    try:
        os.dup2(full, recorder._fd)  # scan.csv's descriptor now writes to a device that is always full
    finally:
        os.close(full)
    with pytest.raises(RecordError, match=f"scan.csv: {ENOSPC}") as info:
        row(0.1)
    assert recorder.health() == str(info.value)
    problems = recorder.close({"ended": "fault"})  # nothing raised: the problems are returned
    assert problems and problems[0] == str(info.value)


def test_close_cuts_a_trailing_partial_row(recorder):
    row = recorder.bind_row()
    row(0.0)
    row(0.1)
    with open(recorder.csv_path, "ab") as f:  # half a row past the last complete one
        f.write(b"0.2,0.3")
    assert recorder.close({"ended": "duration"}) == []
    assert_complete_rows(recorder.csv_path, 2)


def test_a_failed_summary_write_removes_its_temporary_file(recorder, monkeypatch):
    real_fsync = os.fsync

    def fsync(fd: int) -> None:
        if os.readlink(f"/proc/self/fd/{fd}").endswith("summary.json.tmp"):
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        real_fsync(fd)
    monkeypatch.setattr(os, "fsync", fsync)
    with pytest.raises(OSError):
        recorder.write_summary({"ended": "duration"})
    assert_no_temporary_file(recorder.dir)
    assert json.loads((recorder.dir / "summary.json").read_text())["ended"] is None  # the old one, whole
    problems = recorder.close({"ended": "duration"})
    assert problems == [f"summary.json: {os.strerror(errno.EIO)}"]
    assert_no_temporary_file(recorder.dir)


def test_the_fsync_thread_records_its_error_for_health(fake, tmp_path, monkeypatch):
    from hilsplc.testing import wait_until
    assembly, st = fake
    rec = Recorder(tmp_path / "run", assembly.image, station_text=st.text, fsync_interval=0.01)
    rec.open({"ended": None})
    real_fsync = os.fsync
    csv_fd = rec._fd

    def fsync(fd: int) -> None:
        if fd == csv_fd:
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        real_fsync(fd)
    monkeypatch.setattr(os, "fsync", fsync)
    reason = wait_until(rec.health, 10, what="the fsync thread's error in health()")
    assert reason == f"{rec.csv_path}: fsync failed: {os.strerror(errno.EIO)}"
    monkeypatch.setattr(os, "fsync", real_fsync)
    problems = rec.close({"ended": "duration"})
    assert problems == [reason]
    summary = json.loads((rec.dir / "summary.json").read_text())
    assert summary["record_problems"] == [reason]
    assert summary["ended"] == "fault" and summary["fault"]["component"] == "record"  # never a clean run


# --------------------------------------------------------------------------- the run directory goes away

def test_health_is_none_while_the_record_is_fine(recorder):
    row = recorder.bind_row()
    for k in range(3):
        row(k * 0.1)
        assert recorder.health() is None
    assert recorder.close({"ended": "duration"}) == []
    assert json.loads((recorder.dir / "summary.json").read_text())["ended"] == "duration"


def test_a_deleted_run_directory_is_seen_by_health_in_a_scan_loop(fake, tmp_path, caplog):
    """The executive's use of health(), driven by hand: a block deletes the run directory at scan 5;
    the health check after that scan names it, and the run would fault with component record."""
    assembly, st = fake
    out = tmp_path / "run"
    rec = Recorder(out, assembly.image, station_text=st.text, fsync_interval=0)
    rec.open({"ended": None})
    row = rec.bind_row()
    gain = assembly.blocks[0]
    gain.reset()
    faulted_at = None
    for k in range(20):
        if k == 5:
            shutil.rmtree(out)  # as a block (or an engineer) might, mid-run
        gain.update(k * 0.1)
        row(k * 0.1)  # writes to an unlinked file succeed silently: only health() can tell
        if (reason := rec.health()) is not None:
            faulted_at = k
            break
    assert faulted_at == 5 and reason == f"run directory {out} was deleted"
    with caplog.at_level(logging.ERROR, logger="hilsplc"):
        problems = rec.close({"ended": "fault"})
    assert problems == [reason, f"summary.json not written: the run directory {out} was deleted"]
    assert "summary.json not written" in caplog.text  # on stderr, since there is no file to say it
    assert not out.exists()


def deleting_at(assembly, st, out: Path, at: float) -> Recorder:
    """A Recorder of ``out``, and the station's block made to delete ``out`` at scan time ``at``."""
    gain = assembly.blocks[0]
    update = gain.update

    def deleting_update(t: float) -> None:
        if t == at:
            shutil.rmtree(out)
        update(t)
    gain.update = deleting_update  # type: ignore[method-assign]
    return Recorder(out, assembly.image, station_text=st.text, fsync_interval=0)


def test_a_run_directory_deleted_under_the_executive_is_reported_by_close(fake, tmp_path, caplog):
    assembly, st = fake
    out = tmp_path / "run"
    rec = deleting_at(assembly, st, out, 0.5)
    with caplog.at_level(logging.ERROR, logger="hilsplc"):
        result = Executive(assembly, recorder=rec, duration=2.0).run()
    assert result.exit_code == 3 and result.fault["component"] == "record"
    assert result.reason == f"run directory {out} was deleted"
    assert rec.problems[0] == f"run directory {out} was deleted"
    assert f"summary.json not written: the run directory {out} was deleted" in rec.problems
    assert "was deleted" in caplog.text
    assert ("actuator", "close") in fakes.EVENTS


def test_a_deleted_scan_csv_is_seen_by_health(recorder):
    row = recorder.bind_row()
    row(0.0)
    recorder.csv_path.unlink()
    assert recorder.health() == f"{recorder.csv_path} was deleted"
    problems = recorder.close({"ended": "duration"})
    assert problems == [f"{recorder.csv_path} was deleted"]
    summary = json.loads((recorder.dir / "summary.json").read_text())
    assert summary["ended"] == "fault" and summary["fault"]["component"] == "record"
    assert summary["record_problems"] == problems


def test_a_replaced_scan_csv_is_seen_by_health(recorder):
    recorder.bind_row()(0.0)
    os.rename(recorder.csv_path, recorder.dir / "old.csv")
    recorder.csv_path.write_text("someone else's\n")
    assert recorder.health() == f"{recorder.csv_path} was replaced by another file"


def test_a_moved_run_directory_keeps_its_rows_and_gets_its_summary_in_its_new_place(recorder, tmp_path):
    row = recorder.bind_row()
    row(0.0)
    new = tmp_path / "elsewhere"
    os.rename(recorder.dir, new)
    assert recorder.health() == f"run directory {recorder.dir} was moved away (now at {new})"
    row(0.1)
    problems = recorder.close({"ended": "fault"})
    assert problems[-1] == f"summary.json written in the run directory's new place, {new}"
    assert_complete_rows(new / "scan.csv", 2)
    assert json.loads((new / "summary.json").read_text())["record_problems"] == problems[:-1]
    assert not recorder.dir.exists()


def test_a_replaced_run_directory_is_seen_by_health(recorder, tmp_path):
    os.rename(recorder.dir, tmp_path / "elsewhere")
    recorder.dir.mkdir()
    assert recorder.health() == f"run directory {recorder.dir} was replaced by another (now at {tmp_path}/elsewhere)"


def test_health_keeps_the_first_reason(recorder, tmp_path):
    recorder.csv_path.unlink()
    first = recorder.health()
    os.rename(recorder.dir, tmp_path / "elsewhere")
    assert recorder.health() == first == f"{recorder.csv_path} was deleted"


# --------------------------------------------------------------------------- open() fails

def nothing_left(tmp_path: Path, before: set[Path]) -> None:
    assert set(tmp_path.rglob("*")) == before, sorted(set(tmp_path.rglob("*")) - before)


def test_a_full_disk_at_open_leaves_nothing_it_created(fake, tmp_path, monkeypatch):
    before = set(tmp_path.rglob("*"))
    disk = FullDisk(monkeypatch, rows=0)
    disk.full = True
    assembly, st = fake
    rec = Recorder(tmp_path / "new" / "runs" / "run", assembly.image, station_text=st.text, fsync_interval=0)
    with pytest.raises(RecordError) as info:
        rec.open({"ended": None})
    assert str(info.value) == f"cannot write run directory {rec.dir}: station.yaml: {ENOSPC}"
    nothing_left(tmp_path, before)  # the three directories it made are gone again


@pytest.mark.parametrize("fail_on", ["summary.json.tmp", "scan.csv"])
def test_a_failure_late_in_open_removes_the_files_it_wrote(fake, tmp_path, monkeypatch, fail_on):
    real_pwrite = os.pwrite

    def pwrite(fd: int, data: bytes, offset: int) -> int:
        if os.readlink(f"/proc/self/fd/{fd}").endswith("/" + fail_on):
            raise OSError(errno.EDQUOT, os.strerror(errno.EDQUOT))
        return real_pwrite(fd, data, offset)
    monkeypatch.setattr(os, "pwrite", pwrite)
    out = tmp_path / "run"
    out.mkdir()  # an empty directory that exists is used, and kept
    assembly, st = fake
    rec = Recorder(out, assembly.image, station_text=st.text, fsync_interval=0)
    with pytest.raises(RecordError, match=os.strerror(errno.EDQUOT)):
        rec.open({"ended": None})
    assert out.is_dir() and list(out.iterdir()) == []
    assert rec.close({"ended": "fault"}) == []  # nothing was opened: nothing written, nothing to report


def test_a_file_where_the_run_directory_should_be(fake, tmp_path):
    (tmp_path / "run").write_text("a file")
    assembly, st = fake
    rec = Recorder(tmp_path / "run", assembly.image, station_text=st.text, fsync_interval=0)
    with pytest.raises(RecordError, match="run: not a directory \\(a file of that name is in the way\\)"):
        rec.open({"ended": None})
    assert (tmp_path / "run").read_text() == "a file"
    rec = Recorder(tmp_path / "run" / "sub", assembly.image, station_text=st.text, fsync_interval=0)
    with pytest.raises(RecordError, match="Not a directory"):
        rec.open({"ended": None})


@pytest.mark.skipif(not Path("/sys/kernel").is_dir(), reason="needs sysfs")
def test_an_unwritable_out_faults_the_run_without_a_traceback(tmp_path):
    out = "/sys/hilsplc-test-run"  # no one can create a directory in sysfs, root included
    r = subprocess.run([sys.executable, "-m", "hilsplc", "run", str(ROOT / "stations" / "sim-exp1-hils.yaml"),
                        "--duration", "1", "--out", out], capture_output=True, text=True, timeout=120)
    assert r.returncode == EXIT_FAULT, r.stderr
    assert f"cannot write run directory {out}: " in r.stderr and "Traceback" not in r.stderr
    assert not Path(out).exists()


@pytest.mark.realtime
@pytest.mark.slow
def test_a_run_directory_deleted_mid_run_faults_the_run_within_a_second(fake, tmp_path):
    """On the real-time clock the executive asks the record's health about once a second."""
    from hilsplc.contract.clock import RealtimeClock
    _, st = fake
    assembly = build(st, RealtimeClock())
    out = tmp_path / "run"
    rec = deleting_at(assembly, st, out, 0.5)
    result = Executive(assembly, recorder=rec, duration=30.0).run()
    assert result.exit_code == 3 and result.fault["component"] == "record"
    assert result.fault["reason"] == f"run directory {out} was deleted"
    assert result.summary["duration"] < 3.0  # stopped at the next beat, not at the end of the 30 s
    assert ("actuator", "safe") in fakes.EVENTS and ("actuator", "close") in fakes.EVENTS

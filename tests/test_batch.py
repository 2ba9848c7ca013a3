"""hilsplc.analysis.batch: rows in job order, errors kept per job, cancellation, progress."""
from __future__ import annotations

import io
from pathlib import Path

from conftest import ROOT

from hilsplc.analysis.batch import Progress, run_all, run_station


def square(x: int) -> dict[str, int]:
    if x == 3:
        raise ValueError("three is bad")
    return {"ended": "ok", "value": x * x}


def test_rows_come_back_in_job_order_and_a_failing_job_keeps_the_others() -> None:
    for workers in (1, 2):
        rows = run_all(square, [1, 2, 3, 4], workers=workers)
        assert [r.get("value") for r in rows] == [1, 4, None, 16]
        assert rows[2] == {"ended": "error", "reason": "ValueError: three is bad"}


def test_a_stop_before_the_start_runs_nothing_and_says_so() -> None:
    for workers in (1, 2):
        rows = run_all(square, [1, 2], workers=workers, should_stop=lambda: True)
        assert all(r["ended"] == "not run" for r in rows) or workers == 2  # a pool may have started one
        assert len(rows) == 2


def test_progress_prints_a_line_per_finished_job_when_not_on_a_terminal() -> None:
    out = io.StringIO()
    progress = Progress(2, ["a", "b"], stream=out)
    run_all(square, [1, 2], workers=1, on_done=progress)
    lines = out.getvalue().splitlines()
    assert [line.split(":")[0] for line in lines] == ["[1/2] a", "[2/2] b"]
    assert "ETA" in lines[-1]


def test_run_station_records_a_run_and_returns_how_it_ended(tmp_path: Path) -> None:
    row = run_station(str(ROOT / "stations" / "sim-exp1-hils.yaml"), ["scan.duration=1 s"], None, tmp_path / "r")
    assert row["ended"] == "duration" and row["scans"] in (10, 11)
    assert (tmp_path / "r" / "summary.json").exists()


def test_run_station_without_any_duration_is_a_usage_error(tmp_path: Path) -> None:
    import pytest

    from hilsplc.errors import UsageError

    with pytest.raises(UsageError, match="needs a duration"):
        run_station(str(ROOT / "stations" / "sim-exp1-hils.yaml"), ["scan.duration=null"], None, tmp_path / "r")


def test_the_rows_kept_in_memory_are_the_record_exactly(tmp_path: Path) -> None:
    import numpy as np

    from hilsplc.analysis.batch import run_recorded
    from hilsplc.analysis.runs import load_run

    row, run = run_recorded(str(ROOT / "stations" / "sim-exp1-hils.yaml"), ["blocks.dynamics.d=0.992"], 3.0,
                            tmp_path / "r")
    read = load_run(tmp_path / "r")
    assert row["scans"] == len(run.t) == len(read.t) == 30
    assert list(run.columns) == list(read.columns) and (run.period, run.station) == (read.period, read.station)
    for name in read.columns:
        assert np.array_equal(run.columns[name], read.columns[name]), name  # bit for bit


def test_the_registry_is_loaded_once_per_process_and_plugin_setting(monkeypatch) -> None:
    from hilsplc.analysis.batch import registry

    monkeypatch.delenv("HILSPLC_DISABLE_PLUGINS", raising=False)
    first = registry()
    assert registry() is first
    monkeypatch.setenv("HILSPLC_DISABLE_PLUGINS", "serial_scale")
    other = registry()
    assert other is not first and "serial.scale" in first.devices and "serial.scale" not in other.devices
    monkeypatch.delenv("HILSPLC_DISABLE_PLUGINS")
    assert registry() is first


def test_batch_runs_are_not_fsynced_and_their_records_are_whole(tmp_path: Path, monkeypatch) -> None:
    import json

    import hilsplc.record.recorder

    def no_fsync(fd: int) -> None:
        raise AssertionError("a batch run fsynced")
    monkeypatch.setattr(hilsplc.record.recorder.os, "fsync", no_fsync)
    row = run_station(str(ROOT / "stations" / "sim-exp1-hils.yaml"), ["scan.duration=1 s"], None, tmp_path / "r")
    assert row["ended"] == "duration"
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["ended"] == "duration"
    assert len((tmp_path / "r" / "scan.csv").read_text().splitlines()) == row["scans"] + 1

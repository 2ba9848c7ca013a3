"""The public run API (hilsplc.run, hilsplc.Session): docs/api.md's examples run as written, and the contract."""
from __future__ import annotations

import contextlib
import io
import re

import pytest
from conftest import ROOT

import hilsplc
from hilsplc.station.spec import Station

DOC = ROOT / "docs" / "api.md"


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


@pytest.mark.parametrize("index", range(len(python_blocks())))
def test_the_docs_examples_run_and_print_what_they_say(index, tmp_path):
    code = python_blocks()[index]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, f"{DOC}:block{index}", "exec"), {"OUT": tmp_path})
    printed = out.getvalue().splitlines()
    promised = [line.split("#", 1)[1].strip() for line in code.splitlines()
                if "print(" in line and "#" in line.split("print(", 1)[1]]
    said = [p for p in printed if p]
    for want in promised:
        assert any(p.endswith(want) or p == want for p in said), f"{want!r} not printed: {said}"


def test_run_returns_the_record_and_refuses_a_used_directory(tmp_path):
    path = hilsplc.station_path("sim-exp1-hils.yaml")
    result = hilsplc.run(path, duration=0.5, out=tmp_path / "a")
    assert (result.ended, result.scans, result.exit_code, result.record) == ("duration", 5, 0, tmp_path / "a")
    assert (tmp_path / "a" / "scan.csv").read_text().count("\n") == 6
    with pytest.raises(hilsplc.UsageError, match="exists and is not an empty directory"):
        hilsplc.run(path, duration=0.5, out=tmp_path / "a")


def test_a_bad_override_is_a_station_error_before_anything_runs(tmp_path):
    with pytest.raises(hilsplc.StationError, match="blocks.dynamics.d"):
        hilsplc.run(hilsplc.station_path("sim-exp1-hils.yaml"), duration=0.5, out=tmp_path / "x",
                    overrides=["blocks.dynamics.d=lots"])
    assert not (tmp_path / "x").exists()


def test_a_session_runs_once_and_rebuilds(tmp_path):
    session = hilsplc.Session(hilsplc.station_path("sim-exp1-hils.yaml"))
    assert isinstance(session.station, Station) and session.clock_name == "virtual"
    assert session.run(tmp_path / "1", duration=0.3).scans == 3
    with pytest.raises(hilsplc.UsageError, match="has run already"):
        session.run(tmp_path / "2", duration=0.3)
    assert session.rebuild().run(tmp_path / "2", duration=0.3).scans == 3


def test_from_text_and_no_record(registry):
    text = (ROOT / "stations" / "sim-exp1-hils.yaml").read_text()
    session = hilsplc.Session.from_text(text, source="inline", overrides=["scan.duration=0.2"], registry=registry)
    result = session.run(record=False)
    assert (result.scans, result.record) == (2, None)


def test_the_same_seed_gives_the_same_record(tmp_path):
    path = hilsplc.station_path("sim-exp1-hils.yaml")
    hilsplc.run(path, duration=1.0, out=tmp_path / "a", seed=7)
    hilsplc.run(path, duration=1.0, out=tmp_path / "b", seed=7)
    assert (tmp_path / "a" / "scan.csv").read_bytes() == (tmp_path / "b" / "scan.csv").read_bytes()


def test_unknown_station_name_lists_the_shipped_ones():
    with pytest.raises(hilsplc.UsageError, match="sim-exp1-hils.yaml"):
        hilsplc.station_path("nope.yaml")


def test_bad_clock_and_seed_are_usage_errors():
    path = hilsplc.station_path("sim-exp1-hils.yaml")
    with pytest.raises(hilsplc.UsageError, match="clock"):
        hilsplc.Session(path, clock="wall")  # type: ignore[arg-type]
    with pytest.raises(hilsplc.UsageError, match="2\\*\\*63"):
        hilsplc.Session(path, seed=-1)

"""Logging: line format for terminals and journald, levels from the station, plugin loggers, rate limiting."""
from __future__ import annotations

import io
import logging
import os
import subprocess
import sys
import tempfile

import pytest
from conftest import ROOT

from hilsplc.contract.logs import LogSpec, RateLimitedLog, component_logger, configure_logging
from hilsplc.errors import StationError
from hilsplc.station.spec import LOG_SCHEMA


@pytest.fixture(autouse=True)
def _restore_logging():
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    configure_logging(False)  # forget the levels a test set
    for h in list(root.handlers):
        if h not in handlers:
            root.removeHandler(h)
    root.setLevel(level)


class Tty(io.StringIO):
    def isatty(self):
        return True


def emit(stream, *, verbose=False, spec=None):
    configure_logging(verbose, spec, stream=stream)
    logging.getLogger("hilsplc").info("configure done")
    logging.getLogger("hilsplc").warning("overrun at t=%g", 1.5)
    logging.getLogger("hilsplc.serial_scale.x").warning("no reply")
    logging.getLogger("canopen").info("chatter")
    logging.getLogger("canopen").warning("bus error")
    return stream.getvalue()


def test_plain_lines_when_stderr_is_not_a_terminal(monkeypatch):
    monkeypatch.delenv("JOURNAL_STREAM", raising=False)
    text = emit(io.StringIO())
    assert text.splitlines() == ["hilsplc: WARNING: overrun at t=1.5",
                                 "hilsplc: WARNING: hilsplc.serial_scale.x: no reply",
                                 "hilsplc: WARNING: canopen: bus error"]
    assert "\r" not in text and "\033" not in text


def test_verbose_lowers_hilsplc_but_not_the_libraries(monkeypatch):
    monkeypatch.delenv("JOURNAL_STREAM", raising=False)
    text = emit(io.StringIO(), verbose=True)
    assert "hilsplc: INFO: configure done" in text and "chatter" not in text and "canopen: bus error" in text


def test_station_levels_win(monkeypatch):
    monkeypatch.delenv("JOURNAL_STREAM", raising=False)
    spec = LogSpec("error", {"canopen": "info", "hilsplc.serial_scale": "error"})
    text = emit(io.StringIO(), verbose=False, spec=spec)
    assert text.splitlines() == ["hilsplc: INFO: canopen: chatter", "hilsplc: WARNING: canopen: bus error"]
    text = emit(io.StringIO())  # configured again: the station's levels are gone
    assert "chatter" not in text and "no reply" in text


def test_terminal_gets_colour_and_clears_the_status_line(monkeypatch):
    monkeypatch.delenv("JOURNAL_STREAM", raising=False)
    monkeypatch.delenv("NO_COLOR", raising=False)
    text = emit(Tty())
    assert text.startswith("\r\033[Khilsplc: \033[33mWARNING\033[0m: overrun")
    monkeypatch.setenv("NO_COLOR", "1")
    assert "\033[33m" not in emit(Tty())


def test_journal_lines_carry_their_priority(monkeypatch):
    with tempfile.TemporaryFile("w+") as f:
        st = os.fstat(f.fileno())
        monkeypatch.setenv("JOURNAL_STREAM", f"{st.st_dev}:{st.st_ino}")
        configure_logging(False, None, stream=f)
        logging.getLogger("hilsplc").warning("w")
        logging.getLogger("hilsplc").error("e")
        f.seek(0)
        assert f.read().splitlines() == ["<4>hilsplc: WARNING: w", "<3>hilsplc: ERROR: e"]


def test_rate_limited_log_counts_what_it_suppressed(caplog):
    now = [0.0]
    rl = RateLimitedLog(logging.getLogger("hilsplc"), 10.0, clock=lambda: now[0])
    with caplog.at_level(logging.WARNING, logger="hilsplc"):
        assert rl.warning("overrun", "overrun at t=%g", 1.0)
        for k in range(5):
            now[0] = 1.0 + k
            assert not rl.warning("overrun", "overrun at t=%g", now[0])
        assert rl.warning("stale", "force stale")  # another key is not limited by the first
        now[0] = 10.0
        assert rl.warning("overrun", "overrun at t=%g", 10.0)
        now[0] = 11.0
        rl.warning("overrun", "overrun at t=%g", 11.0)
        rl.flush()
    assert [r.getMessage() for r in caplog.records] == [
        "overrun at t=1", "force stale", "overrun at t=10 (5 more suppressed)", "overrun: 1 more suppressed"]
    assert rl.suppressed("overrun") == 0


def test_component_logger_is_named_after_the_plugin(registry):
    scale = registry.devices["serial.scale"].cls
    assert component_logger(scale, "x_scale").name == "hilsplc.serial_scale.x_scale"
    assert component_logger(registry.blocks["hils.dynamics"].cls, "dyn").name == "hilsplc.blocks.dyn"
    fake = registry.devices["fake.sensor"].cls  # registered without an entry point: its TYPE's prefix
    assert component_logger(fake, "s").name == "hilsplc.fake.s"


def test_component_log_property(registry):
    from hilsplc.testing import standalone
    blk, _, _ = standalone(registry.blocks["hils.slip"].cls, r=0.1)
    assert blk.log.name == "hilsplc.blocks.b" and blk.log is logging.getLogger("hilsplc.blocks.b")
    blk.log = []  # a component may still use the name for its own attribute
    assert blk.log == []


def test_station_log_section(station_from):
    st = station_from("station: {name: s}\nscan: {period: 0.1}\nblocks: {c: {type: hils.constant_load}}\n"
                      "log: {level: info, loggers: {canopen: error}}\n")
    assert st.log == LogSpec("info", {"canopen": "error"}) and st.resolved["log"]["level"] == "info"
    with pytest.raises(StationError) as e:
        station_from("station: {name: s}\nscan: {period: 0.1}\nblocks: {c: {type: hils.constant_load}}\n"
                     "log: {loggers: {canopen: loud}}\n")
    assert str(e.value).endswith(":4:26: log.loggers.canopen: expected a level, one of debug, info, warning, "
                                 "error, critical, got 'loud'")
    with pytest.raises(StationError) as e:
        station_from("station: {name: s}\nscan: {period: 0.1}\nblocks: {c: {type: hils.constant_load}}\n"
                     "log: {levl: info}\n")
    assert "log.levl: unknown key" in str(e.value)


def test_every_log_key_is_documented():
    text = (ROOT / "docs/stations.md").read_text()
    assert "## `log`" in text
    for name in LOG_SCHEMA.names():
        assert f"| `{name}` |" in text, name


@pytest.mark.slow
def test_station_log_levels_reach_a_run(tmp_path):
    station = tmp_path / "s.yaml"
    station.write_text((ROOT / "stations/sim-exp1-hils.yaml").read_text() + "\nlog: {level: info}\n")
    r = subprocess.run([sys.executable, "-m", "hilsplc", "run", str(station), "--duration", "0.5", "--out",
                        str(tmp_path / "run")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "hilsplc: INFO: ran its full duration" in r.stderr and "\r" not in r.stderr

"""Shared fixtures: a registry with the built-ins and the inline fake plugin, station helpers."""
from __future__ import annotations

import os
import shutil
import sys
import tempfile
import textwrap
from pathlib import Path

import pytest
from hypothesis import settings

sys.path.insert(0, str(Path(__file__).parent))  # for `import fakes`: hence the noqa: E402 below

import fakes  # noqa: E402

from hilsplc.contract.clock import VirtualClock  # noqa: E402
from hilsplc.errors import StationError  # noqa: E402
from hilsplc.record.recorder import Recorder  # noqa: E402
from hilsplc.scan.executive import Executive  # noqa: E402
from hilsplc.station.assembly import build  # noqa: E402
from hilsplc.station.registry import load_registry  # noqa: E402
from hilsplc.station.spec import parse_station  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
FAULT_RESULTS = pytest.StashKey[str]()

settings.register_profile("hilsplc", derandomize=True)
"""The property tests draw the same examples on every run (a suite that passes passes again); the
``explore`` profile draws new ones: ``HYPOTHESIS_PROFILE=explore pytest tests``."""
settings.register_profile("explore", derandomize=False, max_examples=1000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "hilsplc"))


def pytest_configure(config: pytest.Config) -> None:
    """The session's folder of fault-injection outcomes (tests/test_fault_injection.py), made by the controller
    (or the one process without xdist) before any worker starts, so that every worker inherits its name."""
    if not hasattr(config, "workerinput"):
        where = tempfile.mkdtemp(prefix="hilsplc-faults-")
        os.environ["HILSPLC_FAULT_RESULTS"] = where
        config.stash[FAULT_RESULTS] = where


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """At the end of the session (in the controller): docs/reliability.md from every worker's outcomes, when
    the fault-injection campaigns ran (not when -k or -m selected a few of them)."""
    where = session.config.stash.get(FAULT_RESULTS, None)
    if where is None:
        return
    try:
        from test_fault_injection import collected, write_report
        results = collected(Path(where))
        if len(results) >= 3:
            write_report(results)
    finally:
        shutil.rmtree(where, ignore_errors=True)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The ``timing`` tests (wall-clock cost checks) run only when ``-m`` names them: ``pytest -m timing``
    runs them; a plain ``pytest`` and the fast tier ``pytest -m "not slow"`` leave them out (a loaded machine
    must not fail the suite on a cost it cannot keep; ``bench/`` measures the costs). A hook of the whole
    session: it sees the plugins' tests too."""
    if "timing" in (config.option.markexpr or ""):
        return
    kept, timing = [], []
    for item in items:
        (timing if item.get_closest_marker("timing") else kept).append(item)
    if timing:
        config.hook.pytest_deselected(items=timing)
        items[:] = kept


@pytest.fixture(scope="session")
def registry():
    reg = load_registry({"fakes": fakes})
    assert not reg.problems and not reg.warnings, reg.problems + reg.warnings
    return reg


@pytest.fixture(autouse=True)
def _clear_events():
    fakes.EVENTS.clear()
    fakes.TRACE.clear()
    yield
    fakes.EVENTS.clear()
    fakes.TRACE.clear()


def open_fakes() -> list[str]:
    """The fake devices (tests/fakes.py) built during this test and left open: configured or
    active, never closed; one description each."""
    return [f"{d.name!r} ({d.TYPE}, {d.state})" for d in fakes.INSTANCES if d.state in ("configured", "active")]


@pytest.fixture(autouse=True)
def _fake_devices_closed(request):
    """Fails a test that leaves a fake device open (configured or activated, but not closed)."""
    fakes.INSTANCES.clear()
    yield
    left = open_fakes()
    fakes.INSTANCES.clear()
    if left:
        pytest.fail(f"{request.node.nodeid} left fake devices open (never closed): {', '.join(left)}", pytrace=False)


@pytest.fixture
def station_from(registry, tmp_path):
    """station_from(yaml_text, overrides=()) -> Station, written to tmp_path/station.yaml."""
    def make(text: str, overrides=()):
        path = tmp_path / "station.yaml"
        path.write_text(textwrap.dedent(text))
        return parse_station(path.read_text(), registry, source=str(path), path=path, overrides=overrides)
    return make


@pytest.fixture
def block_error(station_from):
    """block_error("{type: hils.slip, r: 0}") -> the StationError of a one-block station ``b``."""
    def error(block: str) -> StationError:
        text = f"station: {{name: one}}\nscan: {{period: 0.1}}\nblocks:\n  b: {block}\n"
        with pytest.raises(StationError) as info:
            build(station_from(text), VirtualClock())
        return info.value
    return error


def param_error(cls, **params) -> StationError:
    """The StationError of building block ``cls`` standalone (instance ``b``) with ``params``."""
    from hilsplc.testing import standalone
    with pytest.raises(StationError) as info:
        standalone(cls, **params)
    return info.value


def assert_names_key(err: StationError, key: str | None, message: str) -> None:
    """``err`` is about ``blocks.b.<key>`` (``blocks.b`` when key is None) and says ``message``."""
    assert err.key == ("blocks.b" if key is None else f"blocks.b.{key}"), str(err)
    assert message in str(err), str(err)


@pytest.fixture
def run_station(tmp_path):
    """run_station(station, duration, record=True) -> (result, assembly, run_dir)."""
    counter = {"n": 0}

    def run(station, duration, record=True, clock=None):
        counter["n"] += 1
        clock = clock or VirtualClock()
        assembly = build(station, clock)
        out = tmp_path / f"run{counter['n']}"
        rec = Recorder(out, assembly.image, station_text=station.text, fsync_interval=0) if record else None
        result = Executive(assembly, recorder=rec, duration=duration).run()
        return result, assembly, out
    return run


FAKE_STATION = """
station: {name: fake}
scan: {period: 0.1}
devices:
  sensor: {type: fake.sensor}
  actuator: {type: fake.actuator, safe_value: -1.0}
blocks:
  gain: {type: fake.gain, k: 3}
"""

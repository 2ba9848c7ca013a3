"""Safe under every failure (the executive's part): deadlines on the shutdown, non-finite values,
SystemExit and KeyboardInterrupt from plugin code, signals at any moment, observers."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import fakes
import pytest
from conftest import FAKE_STATION, ROOT

from hilsplc.contract.clock import VirtualClock
from hilsplc.scan.executive import EXIT_FAULT, EXIT_OK, Executive
from hilsplc.scan.lifecycle import apply_safe_outputs
from hilsplc.scan.stop import StopRequest
from hilsplc.station.assembly import build
from hilsplc.testing import wait_until

TWO_OUTPUTS = FAKE_STATION.replace("blocks:", "  drive2: {type: fake.actuator, safe_value: -2.0}\nblocks:")


@pytest.fixture(autouse=True)
def _release_hung_steps():
    fakes.RELEASE.clear()
    yield
    fakes.RELEASE.set()  # let the abandoned worker threads of hung steps finish


@pytest.mark.parametrize("value, message", [("0", "must be from 10 ms to 10 min"), ("1 h", "must be from 10 ms"),
                                            ("fast", "safe_timeout"), ("nan", "safe_timeout")])
def test_safe_timeout_is_checked(station_from, value, message):
    from hilsplc.errors import StationError
    with pytest.raises(StationError, match=message) as info:
        station_from(FAKE_STATION, [f"devices.actuator.safe_timeout={value}"])
    assert info.value.key == "devices.actuator.safe_timeout"


@pytest.mark.parametrize("step", ["safe", "deactivate", "close"])
def test_a_hung_step_does_not_keep_the_other_devices_from_going_safe(station_from, tmp_path, step):
    st = station_from(TWO_OUTPUTS, [f"devices.actuator.hangs_in={step}", "devices.actuator.safe_timeout=200 ms"])
    assert st.resolved["devices"]["actuator"]["safe_timeout"] == 0.2
    assert st.resolved["devices"]["drive2"]["safe_timeout"] == 2.0  # the type's SAFE_TIMEOUT
    assembly = build(st, VirtualClock())
    t0 = time.monotonic()
    result = Executive(assembly, duration=0.5).run()
    assert time.monotonic() - t0 < 30  # bounded (a hang guard, not a timing assertion)
    sensor, actuator, drive2 = assembly.devices
    assert drive2.output == -2.0 and drive2.state == "closed" and sensor.state == "closed"
    safe_state = result.summary["safe_state"]
    assert safe_state["actuator"][step] == "timed out after 0.2 s"
    later = {"safe": ["deactivate", "close"], "deactivate": ["close"], "close": []}[step]
    for s in later:
        assert safe_state["actuator"][s] == "skipped: an earlier step timed out"
    assert safe_state["drive2"] == safe_state["sensor"] == {"safe": "done", "deactivate": "done", "close": "done"}
    if step == "safe":
        assert result.exit_code == EXIT_FAULT and result.fault["component"] == "devices.actuator"
    else:
        assert result.exit_code == EXIT_OK
        assert f"device 'actuator': {step}() timed out after 0.2 s" in result.summary["warnings"]
    fakes.RELEASE.set()
    if step == "close":  # the abandoned close() finishes in its own thread once released
        wait_until(lambda: actuator.state == "closed", timeout=10, what="the released close() to finish")
    else:
        actuator.close()  # what the shutdown had to leave undone (its thread held the device)


def test_the_shutdown_takes_each_deadline_from_the_instance_spec(station_from, monkeypatch):
    """The spec's safe_timeout, else the type's SAFE_TIMEOUT; nothing is pushed onto (or read from) the device."""
    from hilsplc.scan.lifecycle import deadlines
    monkeypatch.setattr(fakes.FakeSensor, "SAFE_TIMEOUT", 3.5)
    st = station_from(TWO_OUTPUTS, ["devices.actuator.hangs_in=safe", "devices.actuator.safe_timeout=200 ms"])
    assembly = build(st, VirtualClock())
    assert deadlines(assembly) == {"sensor": 3.5, "actuator": 0.2, "drive2": 2.0}
    actuator = assembly.devices[1]
    assert "safe_timeout" not in vars(actuator)
    actuator.safe_timeout = 60.0  # an attribute of the plugin's object is no deadline
    result = Executive(assembly, duration=0.3).run()
    assert result.summary["safe_state"]["actuator"]["safe"] == "timed out after 0.2 s"
    assert result.exit_code == EXIT_FAULT and result.fault["component"] == "devices.actuator"
    fakes.RELEASE.set()
    actuator.close()  # what the shutdown had to leave undone (its thread held the device)


def test_hilsplc_safe_gives_a_hung_configure_its_deadline(station_from):
    st = station_from(TWO_OUTPUTS, ["devices.actuator.hangs_in=configure", "devices.actuator.safe_timeout=0.2"])
    report = apply_safe_outputs(build(st, VirtualClock()))
    assert report.problems[0] == "device 'actuator': safe_open() timed out after 0.2 s"
    assert report.steps["drive2"] == {"safe": "done", "deactivate": "skipped: never activated", "close": "done"}


@pytest.mark.parametrize("kind", ["SystemExit", "KeyboardInterrupt"])
def test_systemexit_or_keyboardinterrupt_in_a_block_is_a_fault_of_the_block(station_from, run_station, kind):
    result, assembly, out = run_station(station_from(FAKE_STATION, ["blocks.gain.raise_at=2",
                                                                    f"blocks.gain.raises={kind}"]), duration=1.0)
    assert result.exit_code == EXIT_FAULT and result.fault["component"] == "blocks.gain"
    assert f"{kind} in blocks: gain blew up" in result.reason and result.scans == 2
    assert json.loads((out / "summary.json").read_text())["ended"] == "fault"
    assert assembly.devices[1].output == -1.0


@pytest.mark.parametrize("kind", ["SystemExit", "KeyboardInterrupt"])
def test_systemexit_or_keyboardinterrupt_in_configure_is_a_fault_of_the_device(station_from, run_station, kind):
    st = station_from(FAKE_STATION, ["devices.actuator.fails_in=configure", f"devices.actuator.fails_with={kind}"])
    result, assembly, _ = run_station(st, duration=1.0)
    assert result.exit_code == EXIT_FAULT and result.fault["component"] == "devices.actuator"
    assert f"configure failed: {kind}: configure went wrong" in result.reason
    assert [d.state for d in assembly.devices] == ["closed", "closed"]


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_a_non_finite_block_output_never_reaches_a_write(station_from, run_station, value):
    st = station_from(FAKE_STATION, ["blocks.gain.nonfinite_at=3", f"blocks.gain.nonfinite={value}"])
    result, assembly, out = run_station(st, duration=1.0)
    actuator = assembly.devices[1]
    assert result.exit_code == EXIT_FAULT and result.scans == 3
    assert result.fault["component"] == "blocks.gain"
    assert f"signal u is {float(value)!r}: a non-finite value never reaches an output" in result.reason
    assert len(actuator.commands) == 3 and all(c == c and abs(c) < 1e300 for c in actuator.commands)
    assert actuator.output == -1.0
    rows = (out / "scan.csv").read_text().splitlines()
    assert len(rows) == 1 + 3 and "nan" not in rows[-1] and "inf" not in rows[-1]


def test_a_non_finite_read_is_blamed_on_the_device_not_on_the_block_it_spread_to(station_from, run_station):
    result, assembly, _ = run_station(station_from(FAKE_STATION, ["devices.sensor.nonfinite_at=4"]), duration=1.0)
    assert result.fault["component"] == "devices.sensor" and result.scans == 4
    assert "signal y is nan" in result.reason and "(also non-finite: u)" in result.reason
    assert len(assembly.devices[1].commands) == 4


def test_a_finite_overflow_of_the_sum_is_no_fault(station_from, run_station):
    # y = 1e308 t; u = 1.5 y stays finite up to t = 0.9 s, but y + u overflows from t = 0.8 s
    result, _, _ = run_station(station_from(FAKE_STATION, ["devices.sensor.slope=1e308", "blocks.gain.k=1.5"]),
                               duration=1.0)
    assert result.exit_code == EXIT_OK and result.scans == 10
    # u = 2.5 y overflows to inf itself at t = 0.8 s: that is a fault
    result, _, _ = run_station(station_from(FAKE_STATION, ["devices.sensor.slope=1e308", "blocks.gain.k=2.5"]),
                               duration=1.0)
    assert result.exit_code == EXIT_FAULT and result.scans == 8
    assert result.fault["component"] == "blocks.gain" and "signal u is inf" in result.reason


def test_signals_during_the_shutdown_are_recorded_not_obeyed(station_from, run_station):
    st = station_from(TWO_OUTPUTS)
    assembly = build(st, VirtualClock())
    stop = StopRequest()
    drive2 = assembly.devices[2]
    original = type(drive2).safe

    def safe_and_signal(self):  # a signal arrives while the outputs are being made safe
        if self is drive2:
            stop.request("SIGTERM")
            stop.request("SIGINT")
        original(self)

    type(drive2).safe = safe_and_signal
    try:
        result = Executive(assembly, stop=stop, duration=0.5).run()
    finally:
        type(drive2).safe = original
    assert result.exit_code == EXIT_OK and result.ended == "duration"
    assert result.summary["signals_during_shutdown"] == ["SIGTERM", "SIGINT"]
    assert all(d.state == "closed" for d in assembly.devices) and assembly.devices[1].output == -1.0


def test_observers_see_the_start_every_second_and_the_end(station_from):
    st = station_from(FAKE_STATION)
    assembly = build(st, VirtualClock())
    seen = []

    def broken(_snap):
        raise RuntimeError("observer bug")

    result = Executive(assembly, duration=2.0, observers=[seen.append, broken]).run()
    assert result.exit_code == EXIT_OK
    assert seen[0]["state"] == "running" and seen[0]["scans"] == 0
    last = seen[-1]
    assert last["state"] == "ended" and last["ended"] == "duration" and last["exit_code"] == 0
    assert last["scans"] == 20 and last["devices"]["sensor"] == {"ok": 20, "stale": 0, "fault": 0, "warnings": 0,
                                                                  "state": "OK", "reason": ""}
    assert last["pid"] == os.getpid() and last["station"] == "fake"


@pytest.mark.realtime
@pytest.mark.slow
def test_observers_get_a_snapshot_about_every_second_in_real_time(station_from):
    from hilsplc.contract.clock import RealtimeClock
    st = station_from(FAKE_STATION, ["scan.period=0.05"])
    seen = []
    result = Executive(build(st, RealtimeClock()), duration=2.5, observers=[seen.append]).run()
    assert result.exit_code == EXIT_OK
    running = [s for s in seen if s["state"] == "running"]
    assert len(running) >= 3 and [s["scans"] for s in running[1:3]] == [20, 40]
    assert running[-1]["lateness_p99_us"] is not None


def _hilsplc(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "hilsplc", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


EARLY_SIGNAL = """
import os, signal, sys
import hilsplc.entry as entry
real_install = entry.install

def install(stop):  # the handlers are in place: signal at once, before numpy and the plugins load
    real_install(stop)
    os.kill(os.getpid(), signal.SIGTERM)

entry.install = install
sys.argv = ["hilsplc", *sys.argv[1:]]
sys.exit(entry.main())
"""


@pytest.mark.realtime
@pytest.mark.slow
def test_a_signal_right_after_start_up_stops_before_anything_opens(tmp_path):
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-c", EARLY_SIGNAL, "run", "stations/sim-exp1-hils.yaml", "--clock",
                        "realtime", "--duration", "30", "--out", str(out)], cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert "stopped by SIGTERM before the run started (nothing was opened)" in p.stderr
    assert not out.exists() and "Traceback" not in p.stderr


def test_a_signal_during_another_command_ends_it_with_128_plus_the_signal():
    p = subprocess.run([sys.executable, "-c", EARLY_SIGNAL.replace("SIGTERM", "SIGHUP"), "plugins"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert "Traceback" not in p.stderr
    # plugins finishes its listing (the request is only recorded), or is stopped with 128 + SIGHUP
    assert p.returncode in (0, 129), p.stderr


@pytest.mark.slow
def test_an_unwritable_out_says_nothing_was_started(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    p = _hilsplc("run", "stations/sim-exp1-hils.yaml", "--duration", "1", "--out", str(blocker / "run"))
    _, stderr = p.communicate(timeout=60)
    assert p.returncode in (2, 3), stderr
    assert "safe outputs written" not in stderr and "Traceback" not in stderr


def test_hilsplc_safe_opens_a_device_with_its_own_safe_open_not_its_full_configure(station_from):
    """A device whose full configure would refuse (a busy port, an identity check) is still stopped."""
    import fakes as fk

    class QuickStop(fk.FakeActuator):
        TYPE = "fake.quick_stop"

        def on_configure(self) -> None:
            raise RuntimeError("identity check failed: the port is busy")

        def on_safe_open(self) -> None:
            fk.EVENTS.append((self.name, "safe_open"))

    st = station_from(FAKE_STATION)
    assembly = build(st, VirtualClock())
    actuator = assembly.devices[1]
    actuator.__class__ = QuickStop  # the same instance, with the plugin's own minimal open
    report = apply_safe_outputs(assembly)
    assert report.problems == []
    assert ("actuator", "safe_open") in fk.EVENTS and ("actuator", "safe") in fk.EVENTS
    assert actuator.output == -1.0 and actuator.state == "closed"
    assert ("sensor", "configure") in fk.EVENTS  # the default safe_open is the full configure

"""The executive: lifecycle, safe outputs on every exit path, overruns, stale data, records."""
from __future__ import annotations

import json

import fakes
import pytest
from conftest import FAKE_STATION

from hilsplc.contract.clock import VirtualClock
from hilsplc.contract.component import Status
from hilsplc.scan.executive import EXIT_FAULT, EXIT_OK, Executive, StopRequest
from hilsplc.station.assembly import build


def sensor_actuator(assembly):
    return assembly.devices[0], assembly.devices[1]


def assert_safe_and_closed(assembly):
    sensor, actuator = sensor_actuator(assembly)
    ev = fakes.EVENTS
    for name in ("sensor", "actuator"):
        assert (name, "safe") in ev, ev
        assert (name, "close") in ev, ev
        # safe comes before close
        assert ev.index((name, "safe")) < ev.index((name, "close"))
    assert actuator.output == -1.0  # the safe value, not the last command
    assert sensor.closed == 1


def test_normal_end(station_from, run_station):
    result, assembly, out = run_station(station_from(FAKE_STATION), duration=1.0)
    assert result.exit_code == EXIT_OK and result.ended == "duration"
    assert result.scans == 10
    sensor, actuator = sensor_actuator(assembly)
    # u = 3 * y = 3 * t
    assert actuator.commands == pytest.approx([3 * 0.1 * k for k in range(10)])
    assert_safe_and_closed(assembly)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended"] == "duration" and summary["scans"] == 10 and summary["duration"] == 1.0
    assert summary["station"] == "fake" and len(summary["station_hash"]) == 64
    assert summary["versions"]["hilsplc"]
    assert set(summary["timing"]["blocks"]) == {"gain"}
    assert summary["timing"]["devices"]["sensor"]["read"]["count"] == 1  # sampled: scan 0 (of 0..9)
    assert summary["timing"]["phases"]["read"]["count"] == 10


def test_fault_status_from_device(station_from, run_station):
    result, assembly, out = run_station(station_from(FAKE_STATION, ["devices.sensor.fault_at=4"]), duration=2.0)
    assert result.exit_code == EXIT_FAULT and result.ended == "fault"
    assert result.fault["component"] == "devices.sensor" and "overload" in result.fault["reason"]
    assert result.scans == 4
    assert_safe_and_closed(assembly)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended"] == "fault" and summary["fault"]["component"] == "devices.sensor"
    # nothing recorded is lost: the 4 completed scans are in the record
    assert len((out / "scan.csv").read_text().splitlines()) == 1 + 4


def test_exception_inside_a_block(station_from, run_station):
    result, assembly, _ = run_station(station_from(FAKE_STATION, ["blocks.gain.raise_at=3"]), duration=2.0)
    assert result.exit_code == EXIT_FAULT
    assert result.fault["component"] == "blocks.gain"
    assert "ZeroDivisionError" in result.fault["reason"]
    assert_safe_and_closed(assembly)


def test_exception_inside_a_device_read(station_from, run_station):
    result, assembly, _ = run_station(station_from(FAKE_STATION, ["devices.sensor.raise_at=2"]), duration=2.0)
    assert result.exit_code == EXIT_FAULT and result.fault["component"] == "devices.sensor"
    assert_safe_and_closed(assembly)


def test_configure_failure_still_closes_everything(station_from, run_station):
    result, assembly, _ = run_station(station_from(FAKE_STATION, ["devices.sensor.configure_fails=true"]),
                                   duration=1.0)
    assert result.exit_code == EXIT_FAULT and result.scans == 0
    assert "configure failed" in result.reason and "sensor not found" in result.reason
    assert ("sensor", "close") in fakes.EVENTS and ("actuator", "close") in fakes.EVENTS
    # the actuator was never configured: it gets no safe() call, but it is closed
    assert ("actuator", "configure") not in fakes.EVENTS


def test_stop_request_ends_normally(station_from):
    st = station_from(FAKE_STATION)
    assembly = build(st, VirtualClock())
    stop = StopRequest()

    class StopAt5(fakes.Gain):
        pass

    calls = {"n": 0}
    original = assembly.blocks[0].update

    def update(t):
        calls["n"] += 1
        if calls["n"] == 5:
            stop.request("SIGTERM")
        original(t)

    assembly.blocks[0].update = update
    result = Executive(assembly, stop=stop, duration=None).run()
    assert result.exit_code == EXIT_OK and result.ended == "stopped" and result.reason == "SIGTERM"
    assert result.scans == 5
    assert_safe_and_closed(assembly)


def test_overrun_of_three_periods_skips_exactly_two_scans(station_from, run_station):
    result, assembly, out = run_station(station_from(FAKE_STATION, ["devices.sensor.slow_at=5"]), duration=2.0)
    assert result.exit_code == EXIT_OK
    timing = result.summary["timing"]
    assert timing["overruns"] == 1
    assert timing["skipped_scans"] == 2
    assert result.scans == 20 - 2
    times = [float(line.split(",")[0]) for line in (out / "scan.csv").read_text().splitlines()[1:]]
    # scan 5 ran at t = 0.5 and took 3 periods: slots 0.6 and 0.7 are skipped, the next scan is at 0.8
    assert times[4:7] == [0.4, 0.5, 0.8]


def test_consecutive_overruns_fault(station_from, run_station):
    st = station_from(FAKE_STATION, ["devices.sensor.slow_at=3", "devices.sensor.slow_every=true",
                                     "devices.sensor.slow_periods=1.5", "scan.overrun.max_consecutive=4"])
    result, assembly, _ = run_station(st, duration=5.0)
    assert result.exit_code == EXIT_FAULT and result.fault["component"] == "scan"
    assert "4 consecutive overruns" in result.reason
    assert result.summary["timing"]["longest_consecutive_overruns"] == 4
    assert_safe_and_closed(assembly)


def test_one_long_scan_faults(station_from, run_station):
    st = station_from(FAKE_STATION, ["devices.sensor.slow_at=2", "devices.sensor.slow_periods=12"])
    result, assembly, _ = run_station(st, duration=5.0)
    assert result.exit_code == EXIT_FAULT and "took 12.0 periods (limit 10)" in result.reason
    assert_safe_and_closed(assembly)


def test_grace_scans(station_from, run_station):
    st = station_from(FAKE_STATION, ["devices.sensor.slow_at=1", "devices.sensor.slow_periods=12",
                                     "scan.overrun.grace_scans=5"])
    result, _, _ = run_station(st, duration=3.0)
    assert result.exit_code == EXIT_OK and result.summary["timing"]["overruns"] == 1


def test_stale_sensor_faults_after_its_limit(station_from, run_station):
    st = station_from(FAKE_STATION, ["devices.sensor.stale_from=3", "devices.sensor.stale_limit=2"])
    result, assembly, out = run_station(st, duration=5.0)
    assert result.exit_code == EXIT_FAULT and result.fault["component"] == "devices.sensor"
    assert "no fresh data for 3 consecutive scans (stale_limit 2)" in result.reason
    # scans 3 and 4 were stale but within the limit: they ran and kept the last value of y
    rows = (out / "scan.csv").read_text().splitlines()[1:]
    assert len(rows) == 5
    assert rows[3].split(",")[1] == rows[2].split(",")[1] == rows[4].split(",")[1]
    assert_safe_and_closed(assembly)


def test_rows_reach_the_file_every_scan(station_from, run_station, tmp_path):
    # a block reads the record back during the run: the previous scan's row is already in the file
    csv = tmp_path / "run1" / "scan.csv"
    row_counter = f"  count: {{type: fake.row_counter, path: '{csv}'}}\n"
    st = station_from(FAKE_STATION.replace("blocks:\n", "blocks:\n" + row_counter))
    result, _, out = run_station(st, duration=1.0)
    assert out == tmp_path / "run1"
    rows = [line.split(",") for line in csv.read_text().splitlines()]
    col = rows[0].index("rows_seen[1]")
    assert [float(r[col]) for r in rows[1:]] == [float(k) for k in range(10)]


def test_virtual_clock_is_deterministic(station_from, run_station):
    st = station_from("""
        station: {name: det, seed: 7}
        scan: {period: 0.1}
        devices:
          testbed: {type: sim.testbed}
          force: {type: sim.force_sensor, noise: 0.2}
          wheel: {type: sim.wheel_motor}
          carriage: {type: sim.carriage, signals: {v_cmd: v}}
        blocks:
          command: {type: hils.wheel_command, omega: 10 deg/s}
          dynamics: {type: hils.dynamics, form: effective_mass, loads: []}
    """)
    _, _, out1 = run_station(st, duration=5.0)
    _, _, out2 = run_station(st, duration=5.0)
    a, b = (out1 / "scan.csv").read_bytes(), (out2 / "scan.csv").read_bytes()
    assert a == b and len(a.splitlines()) == 51
    # another seed gives another noise sequence
    from hilsplc.record.recorder import Recorder
    assembly = build(st, VirtualClock(), seed=8)
    rec = Recorder(out1.parent / "other", assembly.image, station_text=st.text, fsync_interval=0)
    Executive(assembly, recorder=rec, duration=5.0).run()
    assert (out1.parent / "other" / "scan.csv").read_bytes() != a


def test_header_has_units(station_from, run_station):
    _, _, out = run_station(station_from(FAKE_STATION), duration=0.3)
    assert (out / "scan.csv").read_text().splitlines()[0] == "t[s],y[m],u[m],status__sensor[1],status__actuator[1]"
    assert (out / "station.yaml").read_text() == station_from(FAKE_STATION).text


def test_second_stop_request_interrupts_a_hung_configure(station_from, monkeypatch):
    st = station_from(FAKE_STATION)
    assembly = build(st, VirtualClock())
    stop = StopRequest()

    def hung_configure(self):
        fakes.EVENTS.append(("sensor", "configure"))
        stop.request("SIGINT")
        stop.request("SIGINT")  # the second one raises, as it would from the signal handler
        raise AssertionError("not reached")

    monkeypatch.setattr(fakes.FakeSensor, "on_configure", hung_configure)  # the hook: configure() keeps the state logic
    result = Executive(assembly, stop=stop, duration=1.0).run()
    assert result.exit_code == EXIT_OK and result.ended == "stopped"
    assert "interrupted" in result.reason
    assert ("sensor", "safe") in fakes.EVENTS and ("actuator", "close") in fakes.EVENTS


def test_signals_during_shutdown_do_not_skip_safe_outputs(station_from):
    st = station_from(FAKE_STATION)
    assembly = build(st, VirtualClock())
    stop = StopRequest()
    sensor, actuator = assembly.devices
    original_safe = sensor.safe

    def slow_safe():  # SIGINT twice while the first device applies its safe outputs
        stop.request("SIGINT")
        stop.request("SIGINT")
        original_safe()

    sensor.safe = slow_safe
    result = Executive(assembly, stop=stop, duration=1.0).run()
    assert result.exit_code == EXIT_OK
    assert ("actuator", "safe") in fakes.EVENTS and ("actuator", "close") in fakes.EVENTS
    assert actuator.output == -1.0


def test_a_refused_run_directory_is_left_untouched(station_from, tmp_path):
    from hilsplc.record.recorder import Recorder
    out = tmp_path / "old"
    out.mkdir()
    (out / "summary.json").write_text("the old run")
    st = station_from(FAKE_STATION)
    assembly = build(st, VirtualClock())
    rec = Recorder(out, assembly.image, station_text=st.text, fsync_interval=0)
    result = Executive(assembly, recorder=rec, duration=1.0).run()
    assert result.exit_code == EXIT_FAULT and "not empty" in result.reason
    assert (out / "summary.json").read_text() == "the old run"
    assert ("actuator", "close") in fakes.EVENTS


def test_a_fault_keeps_the_image_of_the_faulting_scan(station_from, run_station):
    result, _, _ = run_station(station_from(FAKE_STATION, ["blocks.gain.raise_at=3"]), duration=2.0)
    assert result.fault["image"]["y"] == pytest.approx(0.3)


def test_apply_safe_outputs_without_a_run(station_from):
    from hilsplc.scan.lifecycle import apply_safe_outputs
    st = station_from(FAKE_STATION, ["devices.sensor.configure_fails=true"])
    assembly = build(st, VirtualClock())
    problems = apply_safe_outputs(assembly).problems
    assert problems == ["device 'sensor': safe_open() failed: RuntimeError: sensor not found"]
    assert ("actuator", "safe") in fakes.EVENTS and ("actuator", "close") in fakes.EVENTS
    assert ("sensor", "close") in fakes.EVENTS and assembly.devices[1].output == -1.0


# ---- priming: the inputs are read until OK before scan 1 --------------------------------------

def test_an_input_stale_for_its_first_reads_shows_its_real_value_in_scan_1(station_from, run_station):
    st = station_from(FAKE_STATION, ["devices.sensor.stale_first=2", "devices.sensor.bias=5",
                                     "devices.sensor.stale_limit=3"])
    result, assembly, out = run_station(st, duration=1.0)
    assert result.exit_code == EXIT_OK and result.scans == 10
    sensor, actuator = sensor_actuator(assembly)
    rows = (out / "scan.csv").read_text().splitlines()[1:]
    assert [float(v) for v in rows[0].split(",")[:2]] == [0.0, 5.0]  # t = 0 s, y = 5: not the image's initial 0
    assert actuator.commands[0] == 15.0 and actuator.commands == pytest.approx([15 + 0.3 * k for k in range(10)])
    # two STALE priming reads one period apart, the OK one, then scan 1 read again (it had waited)
    assert sensor.scan == 3 + 10
    assert assembly.clock.now() == pytest.approx(0.2 + 0.9)  # the schedule started after the priming
    assert result.summary["device_counts"]["sensor"]["stale"] == 0  # the priming is no scan
    assert result.summary["priming"] == {"waits": 2, "reads": {"sensor": 3}}


def test_priming_reads_count_as_scan_1_when_they_are_ok_at_once(station_from, run_station):
    result, assembly, _ = run_station(station_from(FAKE_STATION), duration=1.0)
    sensor, _ = sensor_actuator(assembly)
    assert result.scans == 10 and sensor.scan == 10  # no extra read: a simulated run is unchanged
    assert result.summary["priming"] == {"waits": 0, "reads": {"sensor": 1}}
    assert assembly.clock.now() == pytest.approx(0.9)


def test_an_input_never_ok_faults_before_scan_1_naming_the_device(station_from, run_station):
    st = station_from(FAKE_STATION, ["devices.sensor.stale_first=100", "devices.sensor.stale_limit=2"])
    result, assembly, out = run_station(st, duration=1.0)
    assert result.exit_code == EXIT_FAULT and result.ended == "fault" and result.scans == 0
    assert result.fault["component"] == "devices.sensor"
    assert result.reason == ("devices.sensor: no fresh data before the first scan: 3 reads STALE, one scan period "
                             "apart (stale_limit 2): no sample yet")
    sensor, actuator = sensor_actuator(assembly)
    assert sensor.scan == 3 and actuator.commands == []  # nothing was written before scan 1
    assert assembly.clock.now() == pytest.approx(0.2)    # one period between two tries
    assert_safe_and_closed(assembly)
    assert (out / "scan.csv").read_text().count("\n") == 1  # the header only
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_code"] == EXIT_FAULT and summary["priming"] == {"waits": 2, "reads": {"sensor": 3}}


@pytest.mark.parametrize("override, reason", [
    ("devices.sensor.fault_at=0", "devices.sensor: overload"),
    ("devices.sensor.raise_at=0", "devices.sensor: RuntimeError in read before the first scan: wire came loose"),
])
def test_a_priming_read_that_faults_or_raises_faults_the_run(station_from, run_station, override, reason):
    result, assembly, _ = run_station(station_from(FAKE_STATION, [override]), duration=1.0)
    assert result.exit_code == EXIT_FAULT and result.scans == 0 and result.reason == reason
    assert result.fault["component"] == "devices.sensor"
    assert_safe_and_closed(assembly)


@pytest.mark.parametrize("requests, reason, reads", [
    (["SIGTERM"], "SIGTERM", 6),                                   # the read in progress ends, then the stop
    (["SIGTERM", "SIGINT"], "SIGTERM, then SIGINT: interrupted", 5),  # StopNow leaves the read at once
])
def test_a_stop_during_the_priming_stops_safely_before_scan_1(station_from, requests, reason, reads):
    st = station_from(FAKE_STATION, ["devices.sensor.stale_first=1000", "devices.sensor.stale_limit=null"])
    assembly = build(st, VirtualClock())
    stop = StopRequest()
    sensor, actuator = sensor_actuator(assembly)
    original = sensor.read

    def read(t: float) -> int:
        if sensor.scan == 5:
            for why in requests:  # as the signal handler does; a second one raises StopNow
                stop.request(why)
        return original(t)

    sensor.read = read
    result = Executive(assembly, stop=stop, duration=1.0).run()
    assert result.exit_code == EXIT_OK and result.ended == "stopped" and result.reason == reason
    assert result.scans == 0 and actuator.commands == [] and sensor.scan == reads
    assert_safe_and_closed(assembly)


def test_end_of_scan_actions_run_between_priming_tries_and_no_output_is_written(station_from):
    from hilsplc import Device
    order: list[str] = []

    class Bus(Device):
        """A bus whose SYNC makes the sensor's data arrive."""
        TYPE = "test.sync_bus"
        SIMULATED = True
        SHARED_RESOURCE = True

        def end_of_scan(self, t: float) -> int:
            order.append(f"sync@{t:g}")
            return Status.OK

    st = station_from(FAKE_STATION, ["devices.sensor.stale_first=2", "devices.sensor.bias=1"])
    assembly = build(st, VirtualClock())
    assembly.devices.insert(0, Bus("bus", {}, assembly.devices[0].ctx))
    sensor, actuator = assembly.devices[1], assembly.devices[2]
    read, write = sensor.read, actuator.write
    sensor.read = lambda t: order.append(f"read@{t:g}") or read(t)
    actuator.write = lambda t: order.append(f"write@{t:g}") or write(t)
    result = Executive(assembly, duration=0.1).run()
    assert result.exit_code == EXIT_OK and actuator.commands == [3.0]
    assert order == ["read@0", "sync@0", "read@0", "sync@0", "read@0",  # the priming
                     "read@0", "write@0", "sync@0"]                      # scan 1


def test_an_end_of_scan_action_that_fails_during_the_priming_names_its_device(station_from):
    from hilsplc import Device

    class Bus(Device):
        TYPE = "test.dead_bus"
        SIMULATED = True
        SHARED_RESOURCE = True

        def end_of_scan(self, t: float) -> int:
            self.fault_reason = "bus off"
            return Status.FAULT

    assembly = build(station_from(FAKE_STATION, ["devices.sensor.stale_first=1"]), VirtualClock())
    assembly.devices.insert(0, Bus("bus", {}, assembly.devices[0].ctx))
    result = Executive(assembly, duration=1.0).run()
    assert result.exit_code == EXIT_FAULT and result.scans == 0
    assert result.fault["component"] == "devices.bus" and result.fault["reason"] == "bus off"

"""The scan loop's plan, rare branches and timing: what the restructured loop must keep doing."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest
from conftest import FAKE_STATION, ROOT

from hilsplc.contract.clock import VirtualClock
from hilsplc.contract.component import Status
from hilsplc.scan.executive import EXIT_FAULT, EXIT_OK, Executive
from hilsplc.scan.timing import CHUNK
from hilsplc.station.assembly import build


def test_grace_overruns_do_not_count_towards_the_limit_but_stay_in_the_longest_run(station_from, run_station):
    # every scan from the first overruns by half a period; the first 3 are grace scans
    st = station_from(FAKE_STATION, ["devices.sensor.slow_at=0", "devices.sensor.slow_every=true",
                                     "devices.sensor.slow_periods=1.5", "scan.overrun.max_consecutive=4",
                                     "scan.overrun.grace_scans=3"])
    result, _, _ = run_station(st, duration=5.0)
    assert result.exit_code == EXIT_FAULT and "4 consecutive overruns (limit 4)" in result.reason
    assert result.scans == 3 + 4  # 3 grace scans, then 4 counted ones
    assert result.summary["timing"]["longest_consecutive_overruns"] == 7


def test_stale_count_restarts_after_a_fresh_scan(station_from, run_station):
    st = station_from(FAKE_STATION, ["devices.sensor.stale_limit=2"])
    assembly = build(st, VirtualClock())
    sensor = assembly.devices[0]
    fresh = sensor.read
    # scan 1 is OK (a sensor STALE at t = 0 is primed before scan 1: test_executive.py); then never
    # more than 2 stale scans in a row
    pattern = "O" + "SSO" * 9

    def read(t: float) -> int:
        k = round(t / 0.1)
        return Status.STALE if pattern[k] == "S" else fresh(t)

    sensor.read = read
    result = Executive(assembly, duration=2.7).run()
    assert result.exit_code == EXIT_OK and result.scans == 27

    pattern = "OSOSSS" + "O" * 30
    assembly = build(st, VirtualClock())
    sensor = assembly.devices[0]
    fresh = sensor.read
    sensor.read = read
    result = Executive(assembly, duration=2.7).run()
    assert result.exit_code == EXIT_FAULT and result.scans == 5
    assert "no fresh data for 3 consecutive scans (stale_limit 2)" in result.reason


@pytest.mark.parametrize("where, component, phase", [
    ("devices.sensor.raise_at=3", "devices.sensor", "read"),
    ("blocks.gain.raise_at=3", "blocks.gain", "blocks"),
])
def test_an_exception_names_its_component_and_phase(station_from, run_station, where, component, phase):
    result, _, _ = run_station(station_from(FAKE_STATION, [where]), duration=1.0)
    assert result.exit_code == EXIT_FAULT and result.fault["component"] == component
    assert f" in {phase}: " in result.reason and result.scans == 3


def test_an_exception_in_an_output_write_names_the_output(station_from, run_station):
    st = station_from(FAKE_STATION)
    assembly = build(st, VirtualClock())
    actuator = assembly.devices[1]

    def write(t: float) -> int:
        if t > 0.25:
            raise OSError("bus off")
        return Status.OK

    actuator.write = write
    result = Executive(assembly, duration=1.0).run()
    assert result.fault["component"] == "devices.actuator" and "OSError in write: bus off" in result.reason
    assert result.scans == 3


def test_timing_counts_every_completed_scan_across_fold_boundaries(station_from, run_station):
    n = 2 * CHUNK + 7
    st = station_from(FAKE_STATION, ["scan.timing=detailed", "scan.period=0.01"])
    result, _, _ = run_station(st, duration=n * 0.01, record=False)
    tm = result.summary["timing"]
    assert result.scans == n and tm["detailed"] is True
    assert tm["execution"]["count"] == tm["phases"]["read"]["count"] == n
    assert tm["blocks"]["gain"]["count"] == tm["devices"]["actuator"]["write"]["count"] == n
    assert tm["period"]["count"] == n - 1 and tm["period"]["p50"] == pytest.approx(10_000, rel=1e-6)
    assert {"p50", "p99", "max"} <= set(tm["blocks"]["gain"])
    assert "p99" in tm["execution"] and tm["lateness"]["max"] == 0.0


def test_components_are_timed_on_every_16th_scan_by_default_and_faults_still_name_them(station_from, run_station):
    n = 100
    st = station_from(FAKE_STATION, ["scan.period=0.01"])
    result, _, _ = run_station(st, duration=n * 0.01, record=False)
    tm = result.summary["timing"]
    assert tm["execution"]["count"] == tm["phases"]["write"]["count"] == n
    assert tm["blocks"]["gain"]["count"] == tm["devices"]["sensor"]["read"]["count"] == 7  # scans 0, 16, ... 96
    assert tm["phases"]["blocks"]["mean"] > 0 and tm["blocks"]["gain"]["mean"] > 0
    for k in (17, 32):  # an unsampled scan and a sampled one: the fault names its component either way
        for where, who in ((f"devices.sensor.raise_at={k}", "devices.sensor"), (f"blocks.gain.raise_at={k}",
                                                                                   "blocks.gain"),
                           (f"devices.actuator.write_fault_at={k}", "devices.actuator")):
            result, _, _ = run_station(station_from(FAKE_STATION, ["scan.period=0.01", where]), duration=1.0)
            assert result.fault["component"] == who and result.scans == k, (where, result.reason)


def test_a_scan_cut_short_by_a_fault_is_not_timed(station_from, run_station):
    result, _, _ = run_station(station_from(FAKE_STATION, ["blocks.gain.raise_at=5"]), duration=1.0)
    tm = result.summary["timing"]
    assert result.scans == 5 and tm["execution"]["count"] == 5 and tm["phases"]["blocks"]["count"] == 5
    assert tm["devices"]["sensor"]["read"]["count"] == 1  # per component: the sampled scans (0, 16, ...)
    assert "p99" not in tm["blocks"]["gain"]  # summary timing by default: count, mean, min, max


def test_the_spin_margin_is_learned_by_default_and_can_be_fixed_or_turned_off(station_from):
    st = station_from(FAKE_STATION.replace("{period: 0.1}", "{period: 1 ms}"))
    assert st.scan.realtime.spin is None and st.resolved["scan"]["realtime"]["spin"] is None  # learned
    off = station_from(FAKE_STATION, ["scan.realtime.spin=0"])
    assert off.scan.realtime.spin == 0.0
    fixed = station_from(FAKE_STATION, ["scan.realtime.spin=0.5 ms"])
    assert fixed.scan.realtime.spin == pytest.approx(0.5e-3)


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "tests")}
    return subprocess.run([sys.executable, "-m", "hilsplc.cli", *args], capture_output=True, text=True,
                          timeout=60, env=env, cwd=ROOT)


@pytest.mark.slow
def test_verbose_logs_the_configure_time_details(tmp_path):
    out = tmp_path / "run"
    quiet = _cli("run", "stations/sim-exp1-hils.yaml", "--duration", "0.5", "--out", str(tmp_path / "q"))
    assert quiet.returncode == 0 and "INFO" not in quiet.stderr
    loud = _cli("-v", "run", "stations/sim-exp1-hils.yaml", "--duration", "0.5", "--out", str(out))
    assert loud.returncode == 0, loud.stderr
    for line in ("INFO: plugins: ", "INFO: station 'sim-exp1-hils' from stations/sim-exp1-hils.yaml",
                 "INFO: devices.testbed: configure done in", "INFO: devices.wheel: activate done in",
                 "INFO: blocks.dynamics: reset done in", "INFO: ran its full duration; 5 scans"):
        assert line in loud.stderr, loud.stderr


def test_a_write_that_returns_fault_names_the_output_and_its_reason(station_from):
    st = station_from(FAKE_STATION.replace("blocks:", "  second: {type: fake.actuator}\nblocks:"))
    assembly = build(st, VirtualClock())
    second = assembly.devices[2]

    def write(t: float) -> int:
        if t > 0.15:
            second.fault_reason = "drive tripped"
            return Status.FAULT
        return Status.OK

    second.write = write
    result = Executive(assembly, duration=1.0).run()
    assert result.exit_code == EXIT_FAULT and result.scans == 2
    assert result.fault == {"reason": "drive tripped", "component": "devices.second", "image": result.fault["image"]}


@pytest.mark.parametrize("period, value, scans", [("0.1", None, 3), ("1 ms", None, 100), ("1 ms", "50 ms", 50),
                                                 ("0.1", "50 ms", 1), ("0.1", "0.35 s", 3), ("1 ms", "7", 7),
                                                 ("0.1", "null", None)])
def test_stale_limit_in_scans_or_time_with_a_default_that_fits_any_period(station_from, period, value, scans):
    over = [f"scan.period={period}"] + ([f"devices.sensor.stale_limit={value}"] if value is not None else [])
    st = station_from(FAKE_STATION, over)
    assert st.devices[0].stale_limit == scans and st.resolved["devices"]["sensor"]["stale_limit"] == scans


def test_a_stale_fault_quotes_the_device_reason(station_from):
    st = station_from(FAKE_STATION, ["devices.sensor.stale_limit=2"])
    assembly = build(st, VirtualClock())
    sensor = assembly.devices[0]

    fresh = sensor.read

    def read(t: float) -> int:
        if t == 0.0:
            return fresh(t)
        sensor.stale_reason = "no frame for 12 ms"
        return Status.STALE

    sensor.read = read
    result = Executive(assembly, duration=1.0).run()
    assert result.reason.endswith("no fresh data for 3 consecutive scans (stale_limit 2): no frame for 12 ms")


def test_end_of_scan_actions_run_after_every_write_in_station_order(station_from):
    from hilsplc import Device
    order: list[str] = []

    class Bus(Device):
        """A shared bus that sends SYNC after every output has been written."""
        TYPE = "test.bus"
        SIMULATED = True
        SHARED_RESOURCE = True

        def end_of_scan(self, t: float) -> Status:
            order.append(f"{self.name}.sync@{t:g}")
            return Status.OK

    st = station_from(FAKE_STATION.replace("blocks:", "  drive2: {type: fake.actuator}\nblocks:"))
    assembly = build(st, VirtualClock())
    bus = Bus("bus", {}, assembly.devices[0].ctx)
    assembly.devices.insert(0, bus)  # declared first, like a resource in a station
    for dev in assembly.devices[1:]:
        if dev.has_write:
            write = dev.write

            def logged(t: float, _w=write, _n=dev.name) -> int:
                order.append(f"{_n}.write@{t:g}")
                return _w(t)
            dev.write = logged
    result = Executive(assembly, duration=0.2).run()
    assert result.exit_code == EXIT_OK
    assert order == ["actuator.write@0", "drive2.write@0", "bus.sync@0",
                     "actuator.write@0.1", "drive2.write@0.1", "bus.sync@0.1"]
    assert result.summary["timing"]["devices"]["bus"]["end_of_scan"]["count"] == 1  # sampled: scan 0


def test_an_end_of_scan_action_that_fails_faults_the_run_naming_its_device(station_from):
    from hilsplc import Device

    class Bus(Device):
        """A bus whose SYNC cannot be sent."""
        TYPE = "test.bus2"
        SIMULATED = True
        SHARED_RESOURCE = True

        def end_of_scan(self, t: float) -> Status:
            self.fault_reason = "bus off"
            return Status.FAULT if t > 0.15 else Status.OK

    assembly = build(station_from(FAKE_STATION), VirtualClock())
    assembly.devices.append(Bus("bus", {}, assembly.devices[0].ctx))
    result = Executive(assembly, duration=1.0).run()
    assert result.exit_code == EXIT_FAULT and result.fault["component"] == "devices.bus"
    assert result.fault["reason"] == "bus off" and result.scans == 2


def test_a_shared_resource_declared_after_its_user_is_refused(station_from):
    from hilsplc.errors import StationError
    text = ("station: {name: s}\nscan: {period: 0.1}\ndevices:\n"
            "  force: {type: sim.force_sensor}\n  testbed: {type: sim.testbed}\n")
    with pytest.raises(StationError) as info:
        build(station_from(text), VirtualClock())
    assert info.value.key == "devices.force" and "declared after it" in str(info.value)
    assert str(info.value.location).endswith(":4:10")


@pytest.mark.parametrize("method, value, shown", [
    ("read", None, "None"), ("read", True, "True"), ("read", 0, "0"),
    ("write", None, "None"), ("write", False, "False"),
])
def test_a_status_that_is_no_status_faults_the_first_scan(station_from, method, value, shown):
    assembly = build(station_from(FAKE_STATION), VirtualClock())
    dev = assembly.devices[0 if method == "read" else 1]
    setattr(dev, method, lambda t: value)  # the instance: what the plan binds
    result = Executive(assembly, duration=1.0).run()
    assert result.exit_code == EXIT_FAULT and result.scans == 0
    assert result.fault["component"] == f"devices.{dev.name}"
    assert result.reason == (f"devices.{dev.name}: {method}() returned {shown}, not a hilsplc.Status "
                             "(return Status.OK)")
    assert [d.state for d in assembly.devices] == ["closed", "closed"]


def test_an_end_of_scan_that_returns_no_status_faults_the_first_scan(station_from):
    from hilsplc import Device

    class Bus(Device):
        TYPE = "test.bus3"
        SIMULATED = True
        SHARED_RESOURCE = True

        def end_of_scan(self, t):
            return None

    assembly = build(station_from(FAKE_STATION), VirtualClock())
    assembly.devices.append(Bus("bus", {}, assembly.devices[0].ctx))
    result = Executive(assembly, duration=1.0).run()
    assert result.exit_code == EXIT_FAULT and result.fault["component"] == "devices.bus"
    assert result.fault["reason"] == "end_of_scan() returned None, not a hilsplc.Status (return Status.OK)"


def test_the_status_check_leaves_the_bare_methods_after_the_first_scan(station_from):
    assembly = build(station_from(FAKE_STATION), VirtualClock())
    sensor, actuator = assembly.devices
    ex = Executive(assembly, duration=0.3)
    result = ex.run()
    assert result.exit_code == EXIT_OK and result.scans == 3
    plan = ex._scan_plan
    assert plan.in_fns == [sensor.read] and plan.out_fns == [actuator.write]  # the wrappers are gone


def test_a_true_status_after_the_first_scan_is_still_no_stale(station_from):
    """A non-Status that is true reaches the rare branch, whatever the scan: it is named, not counted as STALE."""
    assembly = build(station_from(FAKE_STATION), VirtualClock())
    sensor = assembly.devices[0]
    fresh = sensor.read
    sensor.read = lambda t: True if t > 0.25 else fresh(t)
    result = Executive(assembly, duration=1.0).run()
    assert result.exit_code == EXIT_FAULT and result.scans == 3
    assert result.fault["reason"] == "read() returned True, not a hilsplc.Status (return Status.OK)"


def test_a_fault_without_a_reason_names_the_status_not_its_repr(station_from):
    assembly = build(station_from(FAKE_STATION), VirtualClock())
    assembly.devices[1].write = lambda t: Status.FAULT
    result = Executive(assembly, duration=1.0).run()
    assert result.fault["reason"] == "write() returned Status.FAULT (no fault_reason set)"
    assert "<Status" not in result.reason


def test_a_stale_write_counts_against_the_stale_limit(station_from):
    st = station_from(FAKE_STATION, ["devices.actuator.stale_limit=2"])
    assembly = build(st, VirtualClock())
    actuator = assembly.devices[1]
    sent = actuator.write
    pattern = "OSSOSSO" * 3 + "SSS" + "O" * 10  # 2 in a row are allowed, the third faults

    def write(t: float) -> Status:
        if pattern[round(t / 0.1)] == "S":
            actuator.stale_reason = "transmit queue full"
            return Status.STALE
        return sent(t)

    actuator.write = write
    ex = Executive(assembly, duration=3.0)
    result = ex.run()
    assert result.exit_code == EXIT_FAULT and result.fault["component"] == "devices.actuator"
    assert result.scans == 23  # scan 23 (0-based) is the third STALE write in a row
    assert result.fault["reason"] == ("outputs not sent for 3 consecutive scans (stale_limit 2): "
                                      "transmit queue full")
    assert "<Status" not in result.reason
    assert ex._scan_plan.stale_total("actuator") == 4 * 3 + 3
    assert result.summary["device_counts"]["actuator"] == {"ok": 23 - 15, "stale": 15, "fault": 1, "warnings": 0,
                                                           "state": "FAULT", "reason": result.fault["reason"]}


def test_a_device_stale_in_read_and_write_counts_each_scan_once(station_from):
    """A device that both reads and writes: one STALE scan is one, however many of its calls were STALE."""
    from hilsplc import Device

    class Both(Device):
        TYPE = "test.both"
        SIMULATED = True
        reads = 0

        def read(self, t: float) -> Status:  # OK once (the priming's read, scan 1's), then STALE
            self.reads += 1
            return Status.OK if self.reads == 1 else Status.STALE

        def write(self, t: float) -> Status:
            return Status.STALE

    st = station_from(FAKE_STATION, ["devices.sensor.stale_limit=4"])
    assembly = build(st, VirtualClock())
    sensor = assembly.devices[0]
    both = Both("sensor", {}, sensor.ctx)  # stands in for the sensor, with its spec (stale_limit 4)
    both.bind(sensor.image, sensor.slot)
    assembly.devices[0] = both
    ex = Executive(assembly, duration=2.0)
    result = ex.run()
    assert result.exit_code == EXIT_FAULT and result.scans == 4
    assert "no fresh data for 5 consecutive scans (stale_limit 4)" in result.reason
    assert ex._scan_plan.stale_total("sensor") == 5

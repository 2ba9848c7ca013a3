"""Device warnings (Device.warn): counted per device and kind, shown, logged, and faulted on max_warnings;
a device's fault names it once."""
from __future__ import annotations

import logging

import pytest
from conftest import FAKE_STATION

from hilsplc.contract.clock import RealtimeClock, VirtualClock
from hilsplc.errors import DeviceError, StationError
from hilsplc.scan.executive import EXIT_FAULT, EXIT_OK, Executive
from hilsplc.station.assembly import build


def corrupting(assembly, every: int):
    """Make the sensor warn "corrupt_frame" on every ``every``-th scan (and still read)."""
    sensor = assembly.devices[0]
    read = sensor.read
    count = [0]

    def warn_and_read(t: float) -> int:
        count[0] += 1
        if count[0] % every == 0:
            sensor.warn("corrupt_frame", "bad BCC")
        return read(t)

    sensor.read = warn_and_read
    return sensor


def test_warnings_are_counted_and_reported_in_the_summary(station_from, caplog):
    assembly = build(station_from(FAKE_STATION), VirtualClock())
    corrupting(assembly, 10)
    with caplog.at_level(logging.WARNING, logger="hilsplc.devices"):
        result = Executive(assembly, duration=10.0).run()
    assert result.exit_code == EXIT_OK and result.scans == 100
    assert result.summary["device_warnings"] == {"sensor": {"corrupt_frame": 10}}
    assert result.summary["device_counts"]["sensor"]["warnings"] == 10
    assert "device 'sensor': 10 new warnings, 10 in all (corrupt_frame 10); last: corrupt_frame: bad BCC" in caplog.text


@pytest.mark.slow
def test_max_warnings_faults_the_run_when_the_share_is_exceeded(station_from):
    over = ["scan.period=0.01", "devices.sensor.max_warnings={per_scan: 0.05, window: 2 s}"]
    st = station_from(FAKE_STATION, over)
    assert st.devices[0].max_warnings.per_scan == 0.05 and st.devices[0].max_warnings.window == 2.0
    assembly = build(st, RealtimeClock())
    corrupting(assembly, 10)  # 10 % of the scans
    result = Executive(assembly, duration=5.0).run()
    assert result.exit_code == EXIT_FAULT and result.fault["component"] == "devices.sensor"
    assert "max_warnings: 0.05 per scan over 2 s" in result.reason
    assert result.summary["duration"] < 4.0


@pytest.mark.slow
def test_a_share_under_max_warnings_is_no_fault(station_from):
    st = station_from(FAKE_STATION, ["scan.period=0.01", "devices.sensor.max_warnings={per_scan: 0.2}"])
    assembly = build(st, RealtimeClock())
    corrupting(assembly, 10)
    result = Executive(assembly, duration=2.5).run()
    assert result.exit_code == EXIT_OK and result.summary["device_warnings"]["sensor"]["corrupt_frame"] >= 20


@pytest.mark.parametrize("value", ["0.1", "{per_scan: x}", "{window: 1 s}", "{per_scan: 0.1, window: 2 h}",
                                   "{per_scan: -1}", "{per_scan: 0.1, extra: 1}"])
def test_max_warnings_is_checked(station_from, value):
    with pytest.raises(StationError) as info:
        station_from(FAKE_STATION, [f"devices.sensor.max_warnings={value}"])
    assert info.value.key == "devices.sensor.max_warnings"


def test_a_device_error_names_the_device_once(station_from):
    assembly = build(station_from(FAKE_STATION), VirtualClock())
    sensor = assembly.devices[0]

    def on_configure(self) -> None:
        raise DeviceError(self.name, "port /dev/ttyUSB0 not found")

    original = type(sensor).on_configure
    type(sensor).on_configure = on_configure  # the hook: the base's configure() keeps the state logic
    try:
        result = Executive(assembly, duration=1.0).run()
    finally:
        type(sensor).on_configure = original
    assert result.exit_code == EXIT_FAULT
    assert result.reason == "devices.sensor: configure failed: port /dev/ttyUSB0 not found"


def test_the_console_shows_the_warnings(tmp_path, capsys, monkeypatch):
    from hilsplc import cli
    monkeypatch.setenv("HILSPLC_PLUGINS", "witness")  # tests/ is on sys.path (conftest)
    path = tmp_path / "st.yaml"
    path.write_text(f"station: {{name: w}}\nscan: {{period: 0.1, duration: 2}}\ndevices:\n"
                    f"  source: {{type: witness.source, bad_at: 0, bad: warn}}\n"
                    f"  out: {{type: witness.output, log: '{tmp_path / 'log'}'}}\n")
    assert cli.main(["run", str(path), "--out", str(tmp_path / "run"), "-q"]) == 0
    assert "  warnings of source: corrupt_frame 2\n" in capsys.readouterr().out

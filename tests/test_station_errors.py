"""Station-file errors: each names the file, line and column, and the key."""
from __future__ import annotations

import re

import pytest
from conftest import FAKE_STATION

from hilsplc.contract.clock import VirtualClock
from hilsplc.errors import StationError, WiringError
from hilsplc.station.assembly import build


def error_of(station_from, text, overrides=()):
    with pytest.raises(StationError) as info:
        station = station_from(text, overrides)
        build(station, VirtualClock())
    return info.value


def test_valid_station(station_from):
    st = station_from(FAKE_STATION)
    assert st.name == "fake" and st.scan.period == 0.1
    assert [d.name for d in st.devices] == ["sensor", "actuator"]
    assert st.default_clock == "virtual"


@pytest.mark.parametrize("text, line, col, key, message", [
    # unknown top-level section, with a hint
    ("station: {name: x}\nscan: {period: 0.1}\nblock: {}\n", 3, 1, "block", "did you mean 'blocks'"),
    # unknown key in scan
    ("station: {name: x}\nscan:\n  period: 0.1\n  perod: 2\nblocks: {c: {type: fake.const}}\n",
     4, 3, "scan.perod", "did you mean 'period'"),
    # wrong unit
    ("station: {name: x}\nscan:\n  period: 3 N\nblocks: {c: {type: fake.const}}\n",
     3, 11, "scan.period", "cannot convert"),
    # out of bounds
    ("station: {name: x}\nscan: {period: -1}\nblocks: {c: {type: fake.const}}\n",
     2, 16, "scan.period", "must be at least 0.001 s"),
    # unknown type, with a hint
    ("station: {name: x}\nscan: {period: 0.1}\nblocks:\n  c:\n    type: fake.cnst\n",
     5, 11, "blocks.c.type", "did you mean 'fake.const'"),
    # unknown block parameter
    ("station: {name: x}\nscan: {period: 0.1}\nblocks:\n  c:\n    type: fake.const\n    valu: 3\n",
     6, 5, "blocks.c.valu", "did you mean 'value'"),
    # bad parameter type
    ("station: {name: x}\nscan: {period: 0.1}\nblocks:\n  c:\n    type: fake.const\n    value: [1]\n",
     6, 12, "blocks.c.value", "expected a number"),
    # duplicate key
    ("station: {name: x}\nscan: {period: 0.1}\nscan: {period: 0.2}\n", 3, 1, "scan", "duplicate key"),
    # missing section
    ("station: {name: x}\nblocks: {c: {type: fake.const}}\n", 1, 1, "scan", "missing section"),
    # missing type
    ("station: {name: x}\nscan: {period: 0.1}\nblocks:\n  c: {value: 1}\n", 4, 6, "blocks.c", "missing 'type'"),
])
def test_errors_name_file_line_column_key(station_from, tmp_path, text, line, col, key, message):
    err = error_of(station_from, text)
    text_err = str(err)
    assert text_err.startswith(f"{tmp_path / 'station.yaml'}:{line}:{col}: {key}: "), text_err
    assert message in text_err


def test_invalid_yaml_has_position(station_from, tmp_path):
    err = error_of(station_from, "station: {name: x\nscan: [\n")
    assert re.match(rf"{re.escape(str(tmp_path / 'station.yaml'))}:\d+:\d+: invalid YAML", str(err)), str(err)


def test_set_override_goes_through_validation(station_from):
    st = station_from(FAKE_STATION, ["blocks.gain.k=5", "scan.period=20 ms"])
    assert st.resolved["blocks"]["gain"]["k"] == 5.0
    assert st.scan.period == pytest.approx(0.02)
    err = error_of(station_from, FAKE_STATION, ["blocks.gain.kk=5"])
    assert str(err).startswith("--set blocks.gain.kk=5: blocks.gain.kk: unknown key (did you mean 'k'?)")
    err = error_of(station_from, FAKE_STATION, ["scan.period=fast"])
    assert "--set scan.period=fast: scan.period:" in str(err)
    err = error_of(station_from, FAKE_STATION, ["nokey"])
    assert "expected KEY=VALUE" in str(err)


WIRING = "station: {name: w}\nscan: {period: 0.1}\nblocks:\n"


def test_read_but_never_written(station_from):
    err = error_of(station_from, WIRING + "  n: {type: fake.noop}\n")
    assert isinstance(err, WiringError)
    assert "signal 'a' is read by blocks.n but written by no device or block" in str(err)
    assert ":4:" in str(err)


def test_written_twice(station_from):
    err = error_of(station_from, WIRING + "  c1: {type: fake.const}\n  c2: {type: fake.const}\n")
    assert isinstance(err, WiringError)
    assert "signal 'b' is written by both blocks.c1 and blocks.c2" in str(err)
    assert ":5:" in str(err)


def test_unit_mismatch(station_from):
    # fake.sensor writes y in [m]; fake.noop reads its port a in [1]
    text = ("station: {name: w}\nscan: {period: 0.1}\ndevices:\n  s: {type: fake.sensor}\nblocks:\n"
            "  n: {type: fake.noop, signals: {a: y}}\n")
    err = error_of(station_from, text)
    assert isinstance(err, WiringError)
    assert "signal 'y' is written by devices.s in [m] but read by blocks.n in [1]" in str(err)


def test_unknown_port_in_signals(station_from):
    err = error_of(station_from, WIRING + "  c: {type: fake.const, signals: {bb: out}}\n")
    assert "blocks.c.signals.bb: no port 'bb' (did you mean 'b'?)" in str(err)


def test_renamed_ports_wire(station_from):
    st = station_from(WIRING + "  c: {type: fake.const, signals: {b: x}}\n  n: {type: fake.noop, signals: {a: x}}\n")
    assembly = build(st, VirtualClock())
    assert assembly.image.names == ("x", "b")
    assert assembly.image.header() == ["x[1]", "b[1]"]


@pytest.mark.parametrize("name", ["a,b", "t", "1x", "x y"])
def test_signal_names_are_checked(station_from, name):
    err = error_of(station_from, WIRING + f"  c: {{type: fake.const, signals: {{b: '{name}'}}}}\n")
    assert "invalid signal name" in str(err) and "blocks.c.signals.b" in str(err)


def test_yaml_merge_keys_override(station_from):
    st = station_from(WIRING + "  base: &base {type: fake.const, value: 1}\n"
                      "  c2: {<<: *base, value: 2, signals: {b: b2}}\n")
    assert st.resolved["blocks"]["c2"]["value"] == 2.0


def test_reference_to_a_missing_testbed_is_a_station_error(station_from, tmp_path):
    err = error_of(station_from, "station: {name: x}\nscan: {period: 0.1}\ndevices:\n"
                                 "  f: {type: sim.force_sensor, testbed: nope}\n")
    assert str(err).startswith(f"{tmp_path / 'station.yaml'}:4:6: devices.f.testbed: 'nope' is not a sim.testbed")


def test_a_resource_not_found_names_the_devices_of_its_class(station_from, tmp_path):
    """Component.resource: the parameter, the name given, and the station's devices of the class asked for."""
    err = error_of(station_from, "station: {name: x}\nscan: {period: 0.1}\ndevices:\n"
                                 "  bed: {type: sim.testbed}\n  other: {type: sim.testbed}\n"
                                 "  g: {type: sim.force_sensor, testbed: bed, signals: {F_hat: F2}}\n"
                                 "  f: {type: sim.force_sensor, testbed: nope}\n")
    assert str(err) == (f"{tmp_path / 'station.yaml'}:7:6: devices.f.testbed: 'nope' is not a sim.testbed device "
                        f"of this station (sim.testbed devices: bed, other)")
    err = error_of(station_from, "station: {name: x}\nscan: {period: 0.1}\ndevices:\n"
                                 "  f: {type: sim.force_sensor, testbed: testbed}\n")
    assert err.message == ("'testbed' is not a sim.testbed device of this station "
                           "(sim.testbed devices: none; declare one before 'f')")


def test_a_resource_of_another_class_says_what_it_is(station_from):
    err = error_of(station_from, "station: {name: x}\nscan: {period: 0.1}\ndevices:\n"
                                 "  bed: {type: sim.testbed}\n  g: {type: sim.force_sensor, testbed: bed}\n"
                                 "  f: {type: sim.force_sensor, testbed: g, signals: {F_hat: F2}}\n")
    assert err.key == "devices.f.testbed" and err.message == "'g' is not a sim.testbed device: it is a sim.force_sensor"


def test_the_resource_helper_returns_the_device_of_the_class():
    from hilsplc.sim.devices import ForceSensor
    from hilsplc.sim.testbed import Testbed
    from hilsplc.testing import standalone
    bed, _, _ = standalone(Testbed, name="bed")
    sensor, _, _ = standalone(ForceSensor, name="f", testbed="bed", lookup={"bed": bed}.__getitem__)
    assert sensor.resource("testbed", Testbed) is bed
    with pytest.raises(StationError, match=r"^devices\.f\.testbed: 'bed' is not a sim\.force_sensor device: it is a "
                                           r"sim\.testbed$"):
        sensor.resource("testbed", ForceSensor)

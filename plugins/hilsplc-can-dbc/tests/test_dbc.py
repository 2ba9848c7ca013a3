"""The DBC plan: ports and units from the DBC, and every parameter checked against the file at build time."""
from __future__ import annotations

from pathlib import Path

import pytest

from hilsplc import StationError
from hilsplc.testing import standalone
from hilsplc_can_dbc import DbcDevice
from hilsplc_can_dbc.emulator import EXAMPLE_DBC

from .conftest import COMMAND, SENSOR


def build(**params: object) -> DbcDevice:
    params.setdefault("dbc", str(EXAMPLE_DBC))
    dev, _, _ = standalone(DbcDevice, period=0.01, name="dbc", **params)
    return dev


def dbc_with(tmp_path: Path, old: str, new: str) -> str:
    path = tmp_path / "odd.dbc"
    text = EXAMPLE_DBC.read_text()
    assert old in text
    path.write_text(text.replace(old, new))
    return str(path)


def test_the_plugin_is_installed():
    from hilsplc import load_registry
    reg = load_registry()
    assert reg.devices["dbc.device"].plugin.distribution == "hilsplc-can-dbc"


def test_ports_and_units_come_from_the_dbc():
    dev = build(inputs=SENSOR, outputs=COMMAND)
    ports = dev.ports()
    assert dict(ports.writes) == {"F_hat": "N", "Fz": "N", "T": "degC"}
    assert dict(ports.reads) == {"omega": "deg/s"}
    assert dev.plan.rx[0].max_age == pytest.approx(0.030)  # 3 x GenMsgCycleTime 10 ms


def test_units_override_converts_within_a_dimension():
    dev = build(outputs=COMMAND, units={"omega": "rad/s"})
    assert dict(dev.ports().reads) == {"omega": "rad/s"}
    assert dev.plan.outputs["omega"].to_port == pytest.approx(0.017453292519943295)


def test_a_unit_hilsplc_cannot_convert_names_the_file_line_col_message_and_signal(tmp_path):
    path = dbc_with(tmp_path, '[-300|300] "N" Rig\n SG_ Fy', '[-300|300] "furlong" Rig\n SG_ Fy')
    line = next(k for k, t in enumerate(Path(path).read_text().splitlines(), 1) if t.startswith(" SG_ Fx "))
    col = Path(path).read_text().splitlines()[line - 1].index('"furlong"') + 1
    with pytest.raises(StationError, match=rf"F_hat: DBC file .*odd.dbc:{line}:{col}: message ForceSensor signal Fx "
                                           r"has unit 'furlong', which hilsplc cannot convert: unknown unit "
                                           r"'furlong' \(known units: 1, -, %, .*\); give the port its unit with "
                                           r"units: \{F_hat: UNIT\}") as err:
        build(dbc=path, inputs={"F_hat": "ForceSensor.Fx"})
    assert err.value.key == "devices.dbc.inputs"


def test_a_units_override_of_another_dimension_is_refused():
    with pytest.raises(StationError, match=r"F_hat: DBC file .*example.dbc:11:\d+: message ForceSensor signal Fx: "
                                           r"cannot convert 'N' \(force\) to 'm/s'") as err:
        build(inputs={"F_hat": "ForceSensor.Fx"}, units={"F_hat": "m/s"})
    assert err.value.key == "devices.dbc.units"


@pytest.mark.parametrize("inputs, match", [
    ({"F_hat": "ForceSensor"}, "'ForceSensor' is not MESSAGE.SIGNAL"),
    ({"F_hat": "Torque.Fx"}, "has no message 'Torque' \\(messages: ForceSensor, WheelCommand\\)"),
    ({"F_hat": "ForceSensor.Fq"}, "message ForceSensor has no signal 'Fq'"),
])
def test_bad_references_are_refused(inputs, match):
    with pytest.raises(StationError, match=match):
        build(inputs=inputs)


def test_a_missing_dbc_file_is_named(tmp_path):
    with pytest.raises(StationError, match="DBC file .*nothing.dbc not found"):
        build(dbc=str(tmp_path / "nothing.dbc"), inputs=SENSOR)


def test_a_message_without_cycle_time_needs_max_age(tmp_path):
    path = dbc_with(tmp_path, 'BA_ "GenMsgCycleTime" BO_ 385 10;\n', "")
    with pytest.raises(StationError, match="message ForceSensor \\(0x181\\) has no cycle time .*give max_age"):
        build(dbc=path, inputs=SENSOR)
    assert build(dbc=path, inputs=SENSOR, max_age=0.05).plan.rx[0].max_age == 0.05


def test_outputs_into_a_multiplexed_message_are_refused():
    with pytest.raises(StationError, match="message ForceSensor is multiplexed"):
        build(outputs={"x": "ForceSensor.Fx"})


def test_defaults_must_name_a_signal_of_a_transmitted_message():
    with pytest.raises(StationError, match="defaults: 'ForceSensor.Fx' is not MESSAGE.SIGNAL of a transmitted"):
        build(outputs=COMMAND, defaults={"ForceSensor.Fx": 1})


def test_safe_values_default_to_zero_and_are_clamped_into_the_dbc_range():
    assert build(outputs=COMMAND).plan.tx[0].safe == {"omega_cmd": 0.0}
    assert build(outputs=COMMAND, safe_values={"omega": "100 deg/s"}).plan.tx[0].safe == {"omega_cmd": 30.0}


def test_send_cycle_time_counts_scans():
    assert build(outputs=COMMAND, send="cycle_time").plan.tx[0].every == 2  # 20 ms at 10 ms
    assert build(outputs=COMMAND).plan.tx[0].every == 1


def test_a_port_both_input_and_output_is_refused():
    with pytest.raises(StationError, match="port 'x' is both an input and an output"):
        build(inputs={"x": "ForceSensor.Fx"}, outputs={"x": "WheelCommand.omega_cmd"})


def test_the_bus_must_be_a_can_bus():
    dev, _, _ = standalone(DbcDevice, period=0.01, name="dbc", dbc=str(EXAMPLE_DBC), inputs=SENSOR, bus="testbed",
                           lookup=lambda n: object())
    with pytest.raises(StationError, match="'testbed' is not a can.bus device: it is a object"):
        dev.link()

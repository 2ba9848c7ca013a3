"""``units:`` overrides of a dbc.device: offset units (a DBC degC signal as a K or degF port) read and written with
their offset, on both write paths (the packed one and cantools'); unknown or empty DBC units mapped."""
from __future__ import annotations

from pathlib import Path

import pytest

from hilsplc import StationError, Status
from hilsplc.testing import standalone, wait_until
from hilsplc_can_dbc import DbcDevice
from hilsplc_can_dbc.decoder import RxDecoder
from hilsplc_can_dbc.emulator import EXAMPLE_DBC, DbcEmulator
from hilsplc_can_dbc.packer import layout

from .conftest import SENSOR


def build(**params: object) -> DbcDevice:
    params.setdefault("dbc", str(EXAMPLE_DBC))
    dev, _, _ = standalone(DbcDevice, period=0.01, name="dbc", **params)
    return dev


def dbc_with(tmp_path: Path, *changes: tuple[str, str]) -> Path:
    text = EXAMPLE_DBC.read_text()
    for old, new in changes:
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "odd.dbc"
    path.write_text(text)
    return path


@pytest.mark.parametrize("unit, value", [("degC", 25.0), ("K", 298.15), ("degF", 77.0), ("°C", 25.0)])
def test_a_degc_input_reads_in_an_offset_unit_with_its_offset(unit, value):
    dev = build(inputs=SENSOR, units={"T": unit})
    port = dev.plan.inputs["T"]
    assert port.unit == unit and dict(dev.ports().writes)["T"] == unit
    dec = RxDecoder(dev.plan.rx, tuple(dev.plan.inputs))
    m = dev.plan.rx[0].message
    dec.feed(m.frame_id, False, m.encode({"Channel": 1, "Fz": 60.0, "Temperature": 25.0, "Status": 0}))
    assert dec.values[list(dev.plan.inputs).index("T")] == pytest.approx(value)
    assert port.to_dbc(value) == pytest.approx(25.0)


BIG_ENDIAN = (" SG_ omega_cmd : 0|16@1-", " SG_ omega_cmd : 7|16@0-")
"""omega_cmd as a big-endian signal: WheelCommand is then encoded by cantools, not by the packer."""


@pytest.mark.parametrize("endian", [(), (BIG_ENDIAN,)], ids=["packed", "cantools"])
def test_an_offset_unit_output_is_written_with_its_offset_clamped_and_made_safe(make, bus, channel, tmp_path, endian):
    path = dbc_with(tmp_path, ('"deg/s" Sensor', '"degC" Sensor'), *endian)
    with DbcEmulator(path, channel=channel) as emu:
        dev, image, slots = make(dbc=str(path), outputs={"theta": "WheelCommand.omega_cmd"}, units={"theta": "K"},
                                 safe_values={"theta": "300 K"})
        assert (layout(dev.plan.tx[0].message, ["omega_cmd"], dev.plan.tx[0].defaults) is None) == bool(endian)
        assert dev.plan.tx[0].safe == {"omega_cmd": pytest.approx(26.85)}  # 300 K in degC, the DBC's unit
        dev.configure()
        dev.activate()

        def sent(kelvin: float, degc: float, t: float) -> None:
            image[slots["theta"]] = kelvin
            assert dev.write(t) == Status.OK and bus.end_of_scan(t) == Status.OK
            wait_until(lambda: (emu.received.get("WheelCommand") or {}).get("omega_cmd")
                       == pytest.approx(degc, abs=0.006), 2.0, what=f"{kelvin} K as {degc} degC")

        sent(293.15, 20.0, 0.0)
        sent(263.15, -10.0, 0.01)
        assert dev.warning_count == 0
        sent(400.0, 30.0, 0.02)                # 126.85 degC: clamped into the DBC range -30 ... 30 degC
        assert dev.warning_counts == {"clamped": 1}
        sent(float("nan"), 26.85, 0.03)        # the safe value, 300 K
        assert dev.warning_counts == {"clamped": 1, "non_finite": 1}


def test_an_offset_unit_safe_value_is_converted_with_its_offset(tmp_path):
    path = dbc_with(tmp_path, ('"deg/s" Sensor', '"degC" Sensor'))
    dev = build(dbc=str(path), outputs={"theta": "WheelCommand.omega_cmd"}, units={"theta": "degF"},
                safe_values={"theta": "50 degF"})
    assert dev.plan.tx[0].safe == {"omega_cmd": pytest.approx(10.0)}


def test_a_units_override_with_an_unknown_unit_is_refused_at_the_units_key():
    with pytest.raises(StationError, match=r"F_hat: unknown unit 'furlong' \(known units: 1, -, %, ") as err:
        build(inputs={"F_hat": "ForceSensor.Fx"}, units={"F_hat": "furlong"})
    assert err.value.key == "devices.dbc.units"


def test_a_units_override_names_the_unit_of_an_unknown_or_empty_dbc_unit(tmp_path):
    path = dbc_with(tmp_path, ('[-300|300] "N" Rig\n SG_ Fy', '[-300|300] "Bar" Rig\n SG_ Fy'))
    dev = build(dbc=str(path), inputs={"p": "ForceSensor.Fx", "s": "ForceSensor.Status"},
                units={"p": "bar", "s": "V"})
    assert dict(dev.ports().writes) == {"p": "bar", "s": "V"}
    assert [(p.to_port, p.port_offset) for p in dev.plan.inputs.values()] == [(1.0, 0.0), (1.0, 0.0)]
    # without the override an empty DBC unit is dimensionless, an unknown one refused
    assert dict(build(dbc=str(path), inputs={"s": "ForceSensor.Status"}).ports().writes) == {"s": "1"}
    with pytest.raises(StationError, match=r"odd.dbc:11:42: message ForceSensor signal Fx has unit 'Bar'"):
        build(dbc=str(path), inputs={"p": "ForceSensor.Fx"})

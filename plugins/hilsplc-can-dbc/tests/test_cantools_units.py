"""Every unit string of cantools's own DBC test files (``cantools_dbc_units.txt``) through ``hilsplc.units`` and
through a ``dbc.device``: each is converted to a known dimension or refused with a message naming it (and, for the
DBC, the file:line:col of its string); none crashes; a ``units:`` override maps each refused or empty one."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from hilsplc import StationError, UnitError, units
from hilsplc.testing import standalone
from hilsplc_can_dbc import DbcDevice
from hilsplc_can_dbc.dbc import DBC_ENCODING
from hilsplc_can_dbc.emulator import EXAMPLE_DBC

DATA = Path(__file__).with_name("cantools_dbc_units.txt")


def _rows() -> list[tuple[str, str, str, str, int]]:
    rows = []
    for line in DATA.read_text(encoding="utf-8").splitlines():
        if line.startswith("#") or not line.strip():
            continue
        unit, expected, where, kind, count = line.split("\t")
        rows.append((json.loads(unit), expected, where, kind, int(count)))
    return rows


ROWS = _rows()
UNITS = {unit: expected for unit, expected, _, _, _ in ROWS}
"""Each distinct unit string -> its expected dimension, or "refused"."""
SI = {units.dimension(u): u for u in reversed(units.known())}
"""Each dimension -> its SI unit (the first of the table)."""


def test_the_data_file_lists_the_unit_strings_with_their_files():
    assert len(UNITS) >= 30 and "" in UNITS and "refused" in UNITS.values()
    assert all(where.split(":")[0].endswith(".dbc") and kind in ("SG_", "EV_") and count >= 1
               for _, _, where, kind, count in ROWS)
    assert sum(count for _, _, _, kind, count in ROWS if kind == "SG_") == 1165  # every signal of the files
    # the units, as the files spell them, are converted
    for unit in ("Nm", "N*m", "rpm", "km/h", "kPa", "bar", "%", "degC", "m/s", "°/s"):
        assert UNITS[unit] != "refused", unit


@pytest.mark.parametrize("unit, expected", sorted(UNITS.items()))
def test_each_unit_string_is_converted_or_refused_by_hilsplc_units(unit, expected):
    if expected == "refused" or unit == "":
        with pytest.raises(UnitError) as err:
            units.dimension(unit)
        assert f"unknown unit {unit!r} (known units: 1, -, %, " in str(err.value)
        with pytest.raises(UnitError, match="unknown unit"):
            units.value_in(f"1 {unit}", "1") if unit else units.convert(1.0, unit, "1")
        assert units.check_unit(unit) == str(err.value)
        return
    assert units.dimension(unit) == expected
    assert units.value_in(f"2 {unit}", unit) == 2.0
    scale, offset = units.linear(unit, SI[expected])
    assert scale > 0 and math.isfinite(offset)
    assert units.value_in(f"2 {unit}", SI[expected]) == pytest.approx(2 * scale + offset)


def _dbc_with_fx_unit(tmp_path: Path, unit: str) -> tuple[Path, int, int]:
    """The example DBC with ForceSensor.Fx in ``unit`` (written as cantools reads it), and the line and column of
    the unit's string."""
    old = '[-300|300] "N" Rig\n SG_ Fy'
    text = EXAMPLE_DBC.read_text()
    assert old in text
    text = text.replace(old, f'[-300|300] "{unit}" Rig\n SG_ Fy')
    path = tmp_path / "odd.dbc"
    path.write_bytes(text.encode(DBC_ENCODING))
    line = next(k for k, t in enumerate(text.splitlines(), 1) if t.startswith(" SG_ Fx "))
    return path, line, text.splitlines()[line - 1].index('"') + 1


def _build(path: Path, **params: object) -> DbcDevice:
    dev, _, _ = standalone(DbcDevice, period=0.01, name="dbc", dbc=str(path), inputs={"F_hat": "ForceSensor.Fx"},
                           **params)
    return dev


@pytest.mark.parametrize("unit, expected", sorted(UNITS.items()))
def test_each_unit_string_in_a_dbc_is_a_port_unit_or_refused_at_its_file_line_col(tmp_path, unit, expected):
    path, line, col = _dbc_with_fx_unit(tmp_path, unit)
    if expected == "refused":
        with pytest.raises(StationError) as err:
            _build(path)
        text = str(err.value)
        assert f"DBC file {path}:{line}:{col}: message ForceSensor signal Fx has unit {unit!r}" in text
        assert f"unknown unit {unit!r} (known units: " in text and "units: {F_hat: UNIT}" in text
        assert err.value.key == "devices.dbc.inputs"
        return
    dev = _build(path)
    port = dev.plan.inputs["F_hat"]
    assert dict(dev.ports().writes) == {"F_hat": unit or "1"}
    assert units.dimension(port.unit) == expected and (port.to_port, port.port_offset) == (1.0, 0.0)


@pytest.mark.parametrize("unit", sorted(u for u, e in UNITS.items() if e == "refused" or u == ""))
def test_a_units_override_maps_each_refused_or_empty_unit(tmp_path, unit):
    path, _, _ = _dbc_with_fx_unit(tmp_path, unit)
    dev = _build(path, units={"F_hat": "N"})
    port = dev.plan.inputs["F_hat"]
    assert dict(dev.ports().writes) == {"F_hat": "N"}
    assert (port.to_port, port.port_offset) == (1.0, 0.0)  # the override names the unit of the DBC's values


@pytest.mark.parametrize("unit", sorted(u for u, e in UNITS.items() if e not in ("refused", "1")))
def test_a_units_override_of_another_dimension_names_the_unit_and_its_place(tmp_path, unit):
    path, line, col = _dbc_with_fx_unit(tmp_path, unit)
    other = "V" if units.dimension(unit) != "voltage" else "A"
    with pytest.raises(StationError) as err:
        _build(path, units={"F_hat": other})
    assert f"DBC file {path}:{line}:{col}: message ForceSensor signal Fx: cannot convert {unit!r}" in str(err.value)
    assert err.value.key == "devices.dbc.units"

"""The units of data sheets and DBC files (issue 22): the table, offset units (degC, degF, K), aliases, %, the
refusal of an unknown unit with the known ones and where it came from, and the units documented."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT
from test_dynamics import make

from hilsplc import units
from hilsplc.analysis.figure_kit import in_unit
from hilsplc.analysis.runs import Run
from hilsplc.blocks.guards import Limit
from hilsplc.contract.clock import VirtualClock
from hilsplc.errors import StationError, UnitError
from hilsplc.station.assembly import build


@pytest.mark.parametrize("quantity, unit, value", [
    ("1 V", "mV", 1000.0), ("250 mV", "V", 0.25),
    ("2 A", "mA", 2000.0), ("20 mA", "A", 0.02),
    ("1.5 kW", "W", 1500.0), ("3 W", "kW", 0.003),
    ("2 bar", "kPa", 200.0), ("1 bar", "Pa", 1e5), ("100 kPa", "bar", 1.0), ("3 MPa", "bar", 30.0),
    ("10 mbar", "Pa", 1000.0), ("4.7 kohm", "ohm", 4700.0),
    ("60 rpm", "rad/s", 2 * math.pi), ("3000 rpm", "rev/s", 50.0), ("360 deg/s", "rpm", 60.0),
    ("10 °/s", "deg/s", 10.0), ("180 °", "rad", math.pi),
    ("36 km/h", "m/s", 10.0), ("36 kph", "km/h", 36.0), ("1 mph", "km/h", 1.609344), ("1 km", "m", 1000.0),
    ("2 Nm", "N*m", 2.0), ("2 N m", "Nm", 2.0), ("2 N·m", "N m", 2.0),
    ("50 %", "1", 0.5), ("50 %", "-", 0.5), ("0.25", "%", 0.25), ("0.5 1", "%", 50.0),
    ("25 degC", "K", 298.15), ("0 K", "degC", -273.15), ("77 degF", "degC", 25.0), ("212 °F", "°C", 100.0),
    ("-40 degC", "degF", -40.0), ("300 K", "degF", 80.33), ("20 °C", "degC", 20.0),
])
def test_the_units_of_data_sheets_convert(quantity, unit, value):
    assert units.value_in(quantity, unit) == pytest.approx(value)


def test_the_existing_conversions_are_unchanged_to_the_bit():
    # a value times the old factor over the new one, as before the offsets came in
    assert units.convert(10.0, "deg/s", "rad/s") == 10.0 * (math.pi / 180.0) / 1.0
    assert units.convert(3.0, "mm", "m") == 3.0 * 1e-3 / 1.0
    assert units.convert(7.0, "kN", "mN") == 7.0 * 1e3 / 1e-3
    assert units.value_in("100 ms", "s") == 100.0 * 1e-3
    assert units.convert(42.0, "degC", "degC") == 42.0 and units.dimension("degC") == "temperature"


def test_offset_units_convert_with_their_offset_and_scale_only_callers_are_refused():
    assert units.is_offset("degC") and units.is_offset("degF") and units.is_offset("°C")
    assert not units.is_offset("K") and not units.is_offset("%") and not units.is_offset("rpm")
    assert units.linear("degC", "K") == (1.0, 273.15)
    scale, offset = units.linear("degF", "degC")
    assert (scale, offset) == pytest.approx((5 / 9, -160 / 9))
    for x in (-40.0, 0.0, 37.0, 451.0):
        assert units.convert(units.convert(x, "degF", "K"), "K", "degF") == pytest.approx(x)
        assert units.convert(x, "degF", "degC") == pytest.approx(x * scale + offset)
    with pytest.raises(UnitError, match=r"cannot convert 'degC' to 'K' by a factor alone: an offset unit"):
        units.factor("degC", "K")
    assert units.factor("degC", "°C") == 1.0 and units.factor("K", "K") == 1.0  # no offset between them
    assert units.factor("rpm", "rad/s") == pytest.approx(2 * math.pi / 60)
    with pytest.raises(UnitError, match=r"cannot convert 'degC' \(temperature\) to 'm' \(length\)"):
        units.linear("degC", "m")


def test_an_unknown_unit_is_refused_with_the_known_ones():
    message = units.unknown("furlong")
    assert message.startswith("unknown unit 'furlong' (known units: 1, -, %, s, ms, ")
    assert all(u in message for u in units.known())
    with pytest.raises(UnitError, match=r"^unknown unit 'furlong' \(known units: "):
        units.convert(1.0, "furlong", "m")
    with pytest.raises(UnitError, match=r"^unknown unit 'volts' \(expected a unit of voltage: V, mV\)$"):
        units.value_in("3 volts", "V")
    assert units.check_unit("V") is None and units.check_unit("MV") == units.unknown("MV")  # case-sensitive
    assert units.check_unit(3) == units.unknown(3)
    assert "x" * 41 not in units.unknown("x" * 200) and "'..." in units.unknown("x" * 200)


def test_an_unknown_unit_in_a_station_file_names_its_file_line_col(station_from, tmp_path):
    text = ("station: {name: x}\nscan:\n  period: 100 furlong\nblocks: {c: {type: fake.const}}\n")
    with pytest.raises(StationError) as err:
        build(station_from(text), VirtualClock())
    assert str(err.value).startswith(f"{tmp_path / 'station.yaml'}:3:11: scan.period: unknown unit 'furlong' "
                                     "(expected a unit of time: s, ms, us, min, h)")


def test_a_limit_of_an_offset_unit_takes_bounds_in_another_and_refuses_unknown_units(block_error):
    blk, img, ix = make(Limit, signal="T", unit="degC", max="176 degF", min="250 K")
    assert (blk._hi, blk._lo) == pytest.approx((80.0, -23.15))
    img[ix["T"]] = 95.0
    blk.update(0.1)
    assert img[ix["T_lim"]] == pytest.approx(80.0)
    err = block_error("{type: hils.limit, signal: v, unit: Volt, max: 1}")
    assert err.key == "blocks.b.unit" and "unknown unit 'Volt' (known units: 1, -, %, " in str(err)


def test_a_figure_converts_an_offset_unit_with_its_offset():
    run = Run(Path("."), np.array([0.0, 0.1]), {"T": np.array([20.0, 25.0]), "v": np.array([1.0, 2.0])}, 0.1, "x",
              units={"T": "degC", "v": "m/s"})
    assert in_unit(run, "T", "K") == pytest.approx([293.15, 298.15])
    assert in_unit(run, "T", "degF") == pytest.approx([68.0, 77.0])
    assert in_unit(run, "v", "mm/s") == pytest.approx([1000.0, 2000.0])


def test_every_unit_is_documented():
    doc = units.__doc__ or ""
    stations = (ROOT / "docs/stations.md").read_text()
    table = stations[stations.index("## Units"):]
    for unit in units.known():
        assert f"``{unit}``" in doc, unit
        assert f"`{unit}`" in table, unit

from __future__ import annotations

import math

import pytest

from hilsplc import units
from hilsplc.errors import StationError
from hilsplc.params import Param, Schema


def test_quantities_convert():
    assert units.parse_quantity("100 ms", "s") == pytest.approx(0.1)
    assert units.parse_quantity("10 deg/s", "rad/s") == pytest.approx(math.radians(10))
    assert units.parse_quantity("0.5", "m") == 0.5
    assert units.parse_quantity("1e-3 m", "mm") == pytest.approx(1.0)


@pytest.mark.parametrize("text", ["10 N", "ten s", "1 furlong"])
def test_bad_quantities(text):
    with pytest.raises(units.UnitError):
        units.parse_quantity(text, "s")


def test_schema_rejects_and_hints():
    schema = Schema((Param("period", unit="s", minimum=0, exclusive_minimum=True), Param("n", "int", default=1)))
    assert schema.validate({"period": "20 ms"}, prefix="scan")["period"] == pytest.approx(0.02)
    with pytest.raises(StationError, match=r"did you mean 'period'"):
        schema.validate({"period": 1, "perod": 2}, prefix="scan")
    with pytest.raises(StationError, match="greater than 0"):
        schema.validate({"period": 0}, prefix="scan")
    with pytest.raises(StationError, match="missing required parameter 'period'"):
        schema.validate({}, prefix="scan")
    with pytest.raises(StationError, match="expected an integer"):
        schema.validate({"period": 1, "n": 1.5}, prefix="scan")
    with pytest.raises(StationError, match="cannot convert"):
        schema.validate({"period": "3 N"}, prefix="scan")

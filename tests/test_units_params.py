from __future__ import annotations

import math

import pytest

from hilsplc.contract import units
from hilsplc.contract.params import Param, Schema
from hilsplc.errors import StationError


def test_quantities_convert():
    assert units.value_in("100 ms", "s") == pytest.approx(0.1)
    assert units.value_in("10 deg/s", "rad/s") == pytest.approx(math.radians(10))
    assert units.value_in("0.5", "m") == 0.5
    assert units.value_in("1e-3 m", "mm") == pytest.approx(1.0)
    assert units.value_in(3, "N") == 3.0 and isinstance(units.value_in(3, "N"), float)
    assert units.value_in(0.25, "s") == 0.25
    assert math.isinf(units.value_in(math.inf, "m", finite=False))


@pytest.mark.parametrize("value, message", [
    ("10 N", "cannot convert"), ("ten s", "expected a number with an optional unit"), ("1 furlong", "unknown unit"),
    (True, "expected a number in s"), ([1.0], "expected a number in s"), (None, "expected a number in s"),
    (math.nan, "finite"), (-math.inf, "finite"), ("1e999 s", "finite"), (10 ** 400, "too large"),
])
def test_bad_quantities(value, message):
    with pytest.raises(units.UnitError, match=message):
        units.value_in(value, "s")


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

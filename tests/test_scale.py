"""Stations of thousands of components: they load, check and run; the bound is the documented one."""
from __future__ import annotations

import sys

import pytest
from conftest import ROOT

from hilsplc.contract.clock import VirtualClock
from hilsplc.errors import StationError
from hilsplc.scan.executive import EXIT_OK, Executive
from hilsplc.station.assembly import build
from hilsplc.station.spec import parse_station

sys.path.insert(0, str(ROOT / "bench"))
from scale import station_text  # noqa: E402  (the benchmark's generated station)


@pytest.mark.slow
def test_a_station_of_ten_thousand_components_loads_checks_and_runs(registry):
    st = parse_station(station_text(9_999), registry, source="<generated>")
    assert len(st.blocks) == 10_000
    assembly = build(st, VirtualClock())
    assert len(assembly.image.names) == 10_000
    result = Executive(assembly, duration=0.005).run()
    assert result.exit_code == EXIT_OK and result.scans == 5
    assert assembly.image.values[assembly.image.index["s9999"]] == pytest.approx(0.174533, rel=1e-5)


def test_the_wiring_of_a_long_chain_is_checked_as_a_short_one(registry):
    text = station_text(2_000).replace("signal: s1999,", "signal: s2001,")
    with pytest.raises(StationError, match="signal 's2001' is read by blocks.lim2000 but written by no device"):
        build(parse_station(text, registry, source="<generated>"), VirtualClock())

"""Soil files (hilsplc.sim.soil_file): a soil by name (hilsplc's soils/) or by path relative to the station
file, for sim.testbed's soil and rover.virtual_wheels' soils; every malformed file and every conflict is a
StationError naming the file and the key."""
from __future__ import annotations

import shutil

import pytest
from conftest import ROOT

from hilsplc.contract.clock import VirtualClock
from hilsplc.errors import StationError
from hilsplc.session import Session
from hilsplc.sim.soil import SoilParams
from hilsplc.sim.soil_file import load_soil, soil_mapping, soil_names
from hilsplc.station.assembly import build
from hilsplc.station.registry import load_registry
from hilsplc.station.spec import parse_station

EXP1 = ROOT / "stations" / "sim-exp1-hils.yaml"


def bed_of(path, *sets):
    st = parse_station(path.read_text(), load_registry(), source=str(path), path=path, overrides=list(sets))
    assembly = build(st, VirtualClock())
    return next(d for d in assembly.devices if d.name == "testbed")


def test_hilsplcs_toyoura_is_the_testbeds_default_soil():
    assert "toyoura" in soil_names()
    assert load_soil("toyoura", ROOT) == SoilParams()
    assert bed_of(EXP1, "devices.testbed.soil=toyoura").soil == bed_of(EXP1).soil == SoilParams()


def test_a_run_on_soil_toyoura_records_the_same_bytes(tmp_path):
    a = Session(EXP1).executive(tmp_path / "a", duration=5.0).run()
    b = Session(EXP1, overrides=["devices.testbed.soil=toyoura"]).executive(tmp_path / "b", duration=5.0).run()
    assert a.exit_code == b.exit_code == 0
    assert (tmp_path / "a" / "scan.csv").read_bytes() == (tmp_path / "b" / "scan.csv").read_bytes()


def test_a_path_is_relative_to_the_station_file(tmp_path):
    (tmp_path / "soils").mkdir()
    shutil.copy(EXP1, tmp_path / "st.yaml")
    soft = {**soil_mapping(SoilParams()), "k_phi": 80.0, "K": 0.02}
    (tmp_path / "soils" / "soft.yaml").write_text(f"name: soft\nsoil: {soft}\n")
    bed = bed_of(tmp_path / "st.yaml", "devices.testbed.soil=soils/soft.yaml")
    assert bed.soil == SoilParams(k_phi=80.0, K=0.02)


@pytest.mark.parametrize("text, message", [
    ("soil: [1, 2]\n", "expected a mapping with the key soil"),
    ("name: x\n", "expected a mapping with the key soil"),
    ("soil: {k_phi: 100, phi_deg: 30}\n", "soil.phi_deg: unknown soil key"),
    ("soil: {k_phi: fast}\n", "soil.k_phi: expected a number"),
    ("soil: {k_phi: .nan}\n", "soil.k_phi: not a finite number"),
    ("soil: {phi: 95}\n", "phi_deg must be in [0, 90)"),
    ("soil: {kappa: [1, 2]}\n", "soil.kappa: expected three numbers"),
    ("soil: {k_phi: 1\n", "not valid YAML"),
])
def test_a_malformed_soil_file_names_itself_and_the_key(tmp_path, text, message):
    (tmp_path / "bad.yaml").write_text(text)
    with pytest.raises(StationError) as info:
        load_soil("bad.yaml", tmp_path)
    assert str(tmp_path / "bad.yaml") in str(info.value) and message in str(info.value)


@pytest.mark.parametrize("ref, message", [
    ("clay", "no such soil (hilsplc's soils: "),
    ("no/such.yaml", "No such file or directory"),
    ("bad name", "not a soil name"),
])
def test_an_unknown_soil_is_refused_with_the_choices(ref, message):
    with pytest.raises(StationError) as info:
        bed_of(EXP1, f"devices.testbed.soil={ref}")
    assert message in str(info.value) and info.value.key == "devices.testbed.soil"


def test_a_soil_key_beside_a_soil_file_is_refused_not_ignored():
    with pytest.raises(StationError) as info:
        bed_of(EXP1, "devices.testbed.soil=toyoura", "devices.testbed.phi=35")
    assert "phi set beside soil 'toyoura'" in str(info.value) and info.value.key == "devices.testbed.soil"


def test_virtual_wheels_take_a_soil_file_by_name(tmp_path):
    station = ROOT / "stations" / "sim-rover-4wd-flat-virtual.yaml"
    st = parse_station(station.read_text(), load_registry(), source=str(station), path=station,
                       overrides=["blocks.wheels.soils={sand: toyoura}"])
    wheels = next(b for b in build(st, VirtualClock()).blocks if b.TYPE == "rover.virtual_wheels")
    st0 = parse_station(station.read_text(), load_registry(), source=str(station), path=station)
    wheels0 = next(b for b in build(st0, VirtualClock()).blocks if b.TYPE == "rover.virtual_wheels")
    assert wheels.patches[0].at(0.01, 0.02, 60.0) == wheels0.patches[0].at(0.01, 0.02, 60.0)
    with pytest.raises(StationError) as info:
        build(parse_station(station.read_text(), load_registry(), source=str(station), path=station,
                            overrides=["blocks.wheels.soils={sand: clay}"]), VirtualClock())
    assert "no such soil" in str(info.value) and info.value.key == "blocks.wheels.soils.sand"

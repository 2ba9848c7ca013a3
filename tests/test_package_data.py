"""The station files ship with the package: `hilsplc experiment` works from a wheel installed without -e."""
from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile

import pytest
from conftest import ROOT

from hilsplc.analysis.experiments import EXPERIMENTS, STATIONS, lookup
from hilsplc.session import STATIONS as SESSION_STATIONS


def experiment_stations() -> set[str]:
    return {r.station for exp in [*EXPERIMENTS.values(), lookup("rover")] for r in exp.runs}


def test_the_experiments_read_the_packaged_stations():
    assert STATIONS == SESSION_STATIONS and STATIONS.parent.name == "hilsplc"
    for name in experiment_stations():
        assert (STATIONS / name).is_file(), name


@pytest.mark.slow
def test_the_wheel_holds_every_station_an_experiment_runs(tmp_path):
    src = tmp_path / "src"  # a copy: a build writes build/ and *.egg-info beside the sources
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "build")
    shutil.copytree(ROOT / "hilsplc", src / "hilsplc", symlinks=True, ignore=ignore)
    shutil.copytree(ROOT / "stations", src / "stations")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp_path), str(src)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    (wheel,) = tmp_path.glob("hilsplc-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = {n.rpartition("/")[2] for n in names if n.startswith("hilsplc/stations/")}
    assert experiment_stations() <= shipped
    assert shipped == {p.name for p in (ROOT / "stations").glob("*.yaml")}

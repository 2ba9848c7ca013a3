"""Every shipped station checks, and the paper's experiments behave as the paper reports where the model allows."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT

from hilsplc.analysis.compare import compare
from hilsplc.analysis.runs import load_run
from hilsplc.cli import main
from hilsplc.station.spec import load_station

STATIONS = sorted((ROOT / "stations").glob("*.yaml"))


@pytest.mark.parametrize("path", STATIONS, ids=lambda p: p.name)
def test_hilsplc_check_accepts_every_station(path, capsys):
    assert main(["check", str(path)]) == 0
    assert "is valid" in capsys.readouterr().out


def test_every_experiment_has_its_stations():
    names = {p.stem for p in STATIONS}
    for load in ("3.9", "9.8", "19.6", "28.4", "38.3", "46.1"):
        assert {f"sim-exp2-hils-{load}", f"sim-exp2-actual-{load}"} <= names
    for cond in ("surface", "half-buried"):
        assert {f"sim-exp3-hils-{cond}", f"sim-exp3-actual-{cond}"} <= names
    for w in ("5", "15"):
        assert {f"sim-exp4-hils-w{w}", f"sim-exp4-actual-w{w}"} <= names


def pair(registry, run_station, hils, actual, duration=40.0):
    _, _, h = run_station(load_station(ROOT / "stations" / f"{hils}.yaml", registry), duration=duration)
    _, _, a = run_station(load_station(ROOT / "stations" / f"{actual}.yaml", registry), duration=duration)
    return load_run(h), load_run(a)


@pytest.mark.parametrize("load", ["3.9", "9.8"])
def test_exp2_virtual_spring_matches_the_physical_one(registry, run_station, load):
    h, a = pair(registry, run_station, f"sim-exp2-hils-{load}", f"sim-exp2-actual-{load}")
    c = compare(h, a)
    assert c.relative_error < 0.02
    assert c.v_hils < 1.556e-2  # slower than without a load


def test_exp3_hils_smooths_the_spikes_of_the_obstacle(registry, run_station):
    # the paper: "the velocity of the HILS did not show large spikes" (damping), the actual drive did
    h, a = pair(registry, run_station, "sim-exp3-hils-surface", "sim-exp3-actual-surface", duration=60.0)
    vh, va = h.signal("v")[20:], a.signal("v")[20:]  # after the start
    assert va.min() < vh.min() and va.max() > vh.max()
    assert h.signal("x")[-1] > 0.3 and a.signal("x")[-1] > 0.3  # both climbed the bar at x0 = 0.15 m


@pytest.mark.parametrize("d", ["0.990", "0.998"])
def test_exp4_steady_velocity_does_not_depend_on_d_at_5_deg_s(registry, run_station, d):
    st = load_station(ROOT / "stations/sim-exp4-hils-w5.yaml", registry, [f"blocks.dynamics.d={d}"])
    _, _, out = run_station(st, duration=60.0)
    run = load_run(out)
    t, v = run.t, run.signal("v")
    assert np.mean(v[t > 50]) == pytest.approx(7.78e-3, rel=0.02)

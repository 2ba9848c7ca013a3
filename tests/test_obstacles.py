"""The virtual rigid bar (hils.obstacle) by hand, and the physical bar of sim.testbed (paper Exp. 3)."""
from __future__ import annotations

import math
import timeit

import numpy as np
import pytest
from conftest import ROOT, assert_names_key, param_error
from test_loads import make

from hilsplc.analysis.runs import load_run
from hilsplc.blocks.obstacles import Obstacle
from hilsplc.errors import StationError
from hilsplc.sim.bar import BarProfile
from hilsplc.station.spec import load_station

# r = 0.1 m, bar 30 mm on the surface, sinkage 20 mm: H = 50 mm, r - H = 50 mm,
# contact from d_c = sqrt(0.1^2 - 0.05^2) = 0.0866 m before the edge (x0 = 0.5 m).
BASE = dict(x0=0.5, r=0.1, W=60.0, height="30 mm", width="30 mm", sinkage_from="param", sinkage="20 mm")
DC = math.sqrt(0.1 ** 2 - 0.05 ** 2)


def f_obs(blk, img, ix, x, h=None):
    img[ix["x"]] = x
    if h is not None:
        img[ix["sinkage"]] = h
    blk.update(0.0)
    return img[ix["F_obs"]]


def fresh(**over):
    blk, img, ix = make(Obstacle, **{**BASE, **over})
    return lambda x, h=None: f_obs(blk, img, ix, x, h)


@pytest.mark.parametrize("period", [0.001, 1.0])
def test_profile_by_hand(period):
    blk, img, ix = make(Obstacle, period=period, **BASE)
    at = lambda x: f_obs(blk, img, ix, x)  # noqa: E731  a one-line local shorthand
    assert "sinkage" not in ix
    assert at(0.4) == 0.0  # d = 0.1 > d_c: no contact yet
    assert at(0.5 - DC - 1e-6) == 0.0
    assert 0.0 < at(0.5 - DC + 1e-4) < 1.0  # just touching: the soil still carries the wheel
    # d = 0.08: c = 0.06, lift = 0.06 - 0.05 = 0.01 -> half the load on the edge, tan = 0.08/0.06
    assert at(0.42) == pytest.approx(60 * 0.5 * 0.08 / 0.06)  # 40 N
    # d = 0.06: c = 0.08, lift = 0.03 >= h -> all of W, tan = 0.75
    assert at(0.44) == pytest.approx(45.0)
    assert at(0.5) == 0.0  # centre above the edge
    assert at(0.515) == 0.0  # on top of the bar
    assert at(0.59) == 0.0  # rolling down the rear edge: no push without descent
    assert at(0.7) == 0.0


def test_resistance_rises_then_vanishes():
    at = fresh()
    xs = np.linspace(0.5 - DC, 0.5, 400)
    f = np.array([at(x) for x in xs])
    k = int(np.argmax(f))
    assert 0 < k < len(xs) - 1
    assert np.all(np.diff(f[:k + 1]) >= 0) and np.all(np.diff(f[k:]) <= 1e-12)
    # the peak is where the wheel is out of its rut: cos(alpha_e) = (r - e) / r, F = W tan(alpha_e)
    alpha_e = math.acos(0.07 / 0.1)
    assert f.max() == pytest.approx(60 * math.tan(alpha_e), rel=1e-3)
    assert f[-1] == 0.0


def test_edge_friction_by_hand():
    at = fresh(mu=0.5)
    # d = 0.06: (d - mu c) / (c + mu d) = (0.06 - 0.04) / (0.08 + 0.03) = 0.181818 -> 10.909 N
    assert at(0.44) == pytest.approx(60 * 0.02 / 0.11)
    # d = 0.08: share 0.5, (0.08 - 0.03) / (0.06 + 0.04) = 0.5 -> 15 N
    assert at(0.42) == pytest.approx(15.0)
    # alpha <= phi: the edge friction climbs alone, no resistance: d = 0.04, (0.04 - 0.5*0.0917) < 0
    assert at(0.46) == 0.0


def test_without_load_transfer_all_of_w_meets_the_edge():
    at = fresh(load_transfer=False)
    assert at(0.42) == pytest.approx(80.0)  # 60 * 0.08 / 0.06
    x_touch = 0.5 - DC + 1e-9
    assert at(x_touch) == pytest.approx(60 * DC / 0.05, rel=1e-4)  # W tan(alpha_0) = 103.9 N at contact


def test_half_buried_bar_by_hand():
    at = fresh(buried="15 mm")  # e = 15 mm, H = 35 mm, r - H = 65 mm
    dc = math.sqrt(0.1 ** 2 - 0.065 ** 2)
    assert at(0.5 - dc - 1e-6) == 0.0
    # d = 0.06: c = 0.08, lift = 0.015, share = 0.75, tan = 0.75 -> 33.75 N
    assert at(0.44) == pytest.approx(33.75)


def test_descent_pushes_forward():
    at = fresh(descent=True)
    # rear edge at 0.53; x = 0.59: u = 0.06 past it, mirror of d = 0.06 without friction: -45 N
    assert at(0.59) == pytest.approx(-45.0)
    assert at(0.52) == 0.0  # still on top
    at = fresh(descent=True, mu=0.5)
    assert at(0.59) == pytest.approx(-45.0)  # the descent is frictionless


def test_no_sinkage_is_a_plain_step():
    at = fresh(sinkage=0.0)  # H = e = 30 mm: W tan(alpha) from the first contact
    d = 0.06
    assert at(0.5 - d) == pytest.approx(60 * d / math.sqrt(0.1 ** 2 - d ** 2))


def test_wall_is_capped():
    at = fresh(height="90 mm", sinkage="20 mm", load_transfer=False, sinkage_from="signal", F_max="500 N")
    assert at(0.5 - 0.0999, 0.02) == 500.0  # H clamped to r: a wall


def test_sinkage_signal_is_frozen_during_contact():
    blk, img, ix = make(Obstacle, **{**BASE, "sinkage_from": "signal"})
    assert "sinkage" in ix
    assert f_obs(blk, img, ix, 0.3, 0.02) == 0.0
    assert f_obs(blk, img, ix, 0.42, 0.02) == pytest.approx(40.0)  # contact: h = 20 mm frozen
    # the reading changes while the wheel climbs: h stays 20 mm. d = 0.075: c = 0.066144,
    # lift = c - 0.05, share = lift / 0.02 = 0.8072, tan = 0.075 / c -> 54.92 N (h = 30 mm would give 59.3 N)
    c = math.sqrt(0.1 ** 2 - 0.075 ** 2)
    assert f_obs(blk, img, ix, 0.425, 0.03) == pytest.approx(60 * (c - 0.05) / 0.02 * 0.075 / c)
    assert f_obs(blk, img, ix, 0.44, 0.0) == pytest.approx(45.0)
    assert f_obs(blk, img, ix, 0.7, 0.0) == 0.0  # past the bar: released
    assert f_obs(blk, img, ix, 0.44, 0.0) == pytest.approx(60 * 0.75)  # back on the edge, no sinkage
    blk.reset()
    assert f_obs(blk, img, ix, 0.3, 0.01) == 0.0


def test_bar_profile_contact_start():
    bar = BarProfile(0.0, 0.03, 0.03, 0.1, 60.0)
    assert bar.contact_start(0.02) == pytest.approx(DC)
    with pytest.raises(ValueError, match="below the wheel radius"):
        BarProfile(0.0, 0.1, 0.03, 0.1, 60.0)


@pytest.mark.parametrize("params, key, message", [
    (dict(buried="40 mm"), "buried", "must not exceed height"),
    (dict(height="0.1 m"), "height", "cannot climb"),
    (dict(sinkage="0.08 m"), "sinkage", "cannot climb"),
    (dict(sinkage_from="scale"), "sinkage_from", "expected one of signal, param"),
    (dict(mu=-0.1), "mu", "at least 0"),
    (dict(r=0.0), "r", "greater than 0"),
    (dict(W="60 kg"), "W", "cannot convert"),
    (dict(width=-0.01), "width", "at least 0"),
])
def test_bad_obstacle_parameters(params, key, message):
    assert_names_key(param_error(Obstacle, **{**BASE, **params}), key, message)


def test_missing_geometry_is_reported(station_from, tmp_path):
    text = "station: {name: x}\nscan: {period: 0.1}\nblocks:\n  bar: {type: hils.obstacle, x0: 0.3 m, W: 60 N}\n"
    with pytest.raises(StationError) as info:
        station_from(text)
    assert str(info.value).startswith(f"{tmp_path / 'station.yaml'}:4:8: blocks.bar: missing required parameter 'r'")


@pytest.mark.timing
def test_update_is_cheap():
    blk, img, ix = make(Obstacle, **{**BASE, "sinkage_from": "signal", "mu": 0.8})
    img[ix["x"]], img[ix["sinkage"]] = 0.44, 0.02
    n = 20000
    per_call = min(timeit.repeat(lambda: blk.update(0.0), number=n, repeat=3)) / n
    assert per_call < 20e-6


# ------------------------------------------------------------------------------ Exp. 3 on the simulated station

ACTUAL = ROOT / "stations/sim-exp1-actual.yaml"
HILS = ROOT / "stations/sim-exp1-hils.yaml"
BAR = ["devices.testbed.obstacle_x=0.15"]


def traverse(registry, run_station, path, overrides, duration):
    result, assembly, out = run_station(load_station(path, registry, overrides), duration=duration)
    assert result.exit_code == 0
    run = load_run(out)
    return run.t, run.signal("x"), run.signal("v"), run


def test_free_carriage_slows_at_the_bar_and_passes_it(registry, run_station):
    t, x, v, _ = traverse(registry, run_station, ACTUAL, BAR + ["devices.testbed.obstacle_mu=0.8"], 40.0)
    _, x_flat, v_flat, _ = traverse(registry, run_station, ACTUAL, [], 40.0)
    v_ss = np.mean(v_flat[t > 5])
    climbing = (x > 0.15 - 0.09) & (x < 0.15)
    assert climbing.any() and v[climbing].min() < 0.7 * v_ss  # slows on the edge
    descending = (x > 0.18) & (x < 0.18 + 0.09)
    assert v[descending].max() > 1.3 * v_ss  # surges sliding down
    assert x[-1] > 0.3 and np.mean(v[t > 30]) == pytest.approx(v_ss, rel=0.02)  # over it, back to speed
    # without the push down the rear edge the bar only costs time (with it, the frictionless
    # descent gives back more than the climb cost: the edge friction did part of the climbing)
    _, x_nod, v_nod, _ = traverse(registry, run_station, ACTUAL,
                                  BAR + ["devices.testbed.obstacle_mu=0.8", "devices.testbed.obstacle_descent=false"],
                                  40.0)
    assert x_nod[-1] < x_flat[-1] - 0.005 and v_nod[(x_nod > 0.18) & (x_nod < 0.27)].max() < 1.05 * v_ss


def test_free_carriage_stalls_at_a_bar_it_cannot_climb(registry, run_station):
    t, x, v, _ = traverse(registry, run_station, ACTUAL, BAR + ["devices.testbed.obstacle_mu=0"], 20.0)
    # stops on the edge: between first contact (d_c ~ 88 mm) and the top of the edge
    assert 0.15 - 0.09 < x[-1] < 0.15
    assert np.all(np.abs(v[t > 10]) < 1e-4)


def test_without_bar_the_testbed_is_unchanged(registry, run_station):
    t, x, v, run = traverse(registry, run_station, ACTUAL, ["devices.testbed.obstacle_height=0.05"], 5.0)
    t2, x2, v2, run2 = traverse(registry, run_station, ACTUAL, [], 5.0)
    assert np.array_equal(x, x2) and np.array_equal(run.signal("F_hat"), run2.signal("F_hat"))


def test_hils_with_virtual_bar_passes_like_the_actual(registry, run_station):
    """Paper Exp. 3 in simulation: HILS with hils.obstacle vs the self-propelled run with the same bar."""
    obstacle = "blocks.obstacle={type: hils.obstacle, x0: 0.15 m, r: 0.10 m, W: 60 N, mu: 0.8, descent: true}"
    t, x, v, run = traverse(registry, run_station, HILS, [obstacle, "blocks.dynamics.loads=[F_vir, F_obs]"], 40.0)
    f = run.signal("F_obs")
    assert f.max() > 5.0 and f.min() < -5.0  # met the edge, rolled down the rear one
    assert x[-1] > 0.3  # over the bar
    on_edge = (x > 0.07) & (x < 0.15)
    assert v[on_edge].min() < 0.9 * np.mean(v[(t > 25)])


def test_bad_testbed_obstacle(registry):
    with pytest.raises(StationError) as info:
        from hilsplc.contract.clock import VirtualClock
        from hilsplc.station.assembly import build
        build(load_station(ACTUAL, registry, BAR + ["devices.testbed.obstacle_buried=0.05"]), VirtualClock())
    assert info.value.key == "devices.testbed.obstacle_buried"

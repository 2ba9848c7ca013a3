"""Virtual traction loads (paper Eq. 6): hils.load profiles and hils.spring_load, checked by hand."""
from __future__ import annotations

import math
import timeit

import numpy as np
import pytest
from conftest import ROOT, assert_names_key, param_error

from hilsplc.analysis.runs import load_run
from hilsplc.blocks.loads import Load, SpringLoad
from hilsplc.contract.clock import VirtualClock
from hilsplc.errors import StationError
from hilsplc.sim.soil import SlipCurve, SoilParams, WheelGeometry
from hilsplc.station.assembly import build
from hilsplc.station.spec import load_station
from hilsplc.testing import standalone

EXP2_LOADS = (3.9, 9.8, 19.6, 28.4, 38.3, 46.1)  # N, the constant-force springs of the paper's Exp. 2


def make(cls, period=0.1, name="b", seed=0, **params):
    return standalone(cls, period, name=name, seed=seed, **params)


def run_times(blk, img, ix, times, xs=None, out="F_vir"):
    got = []
    for k, t in enumerate(times):
        if xs is not None:
            img[ix["x"]] = xs[k]
        blk.update(t)
        got.append(img[ix[out]])
    return got


def grid(period, until):
    return [round(k * period, 9) for k in range(int(round(until / period)) + 1)]


# ------------------------------------------------------------------------------ hils.load

def test_constant_needs_no_x():
    blk, img, ix = make(Load, F="9.8 N")
    assert "x" not in ix
    blk.update(0.0)
    assert img[ix["F_vir"]] == 9.8


@pytest.mark.parametrize("period", [0.001, 0.1, 1.0])
def test_step_over_time(period):
    blk, img, ix = make(Load, period=period, profile="step", F0=1.0, F="5 N", at="2 s")
    got = dict(zip(grid(period, 4.0), run_times(blk, img, ix, grid(period, 4.0))))
    assert got[0.0] == 1.0 and got[1.0] == 1.0 and got[2.0] == 5.0 and got[4.0] == 5.0
    if period < 1.0:
        assert got[1.9] == 1.0


@pytest.mark.parametrize("period", [0.001, 1.0])
def test_ramp_over_time_by_hand(period):
    # F0 = 2 N until 1 s, then linear to 10 N at 1 + 4 = 5 s: F(3 s) = 2 + 8 * 2/4 = 6 N
    blk, img, ix = make(Load, period=period, profile="ramp", F0=2, F=10, at=1.0, span="4 s")
    times = grid(period, 7.0)
    got = dict(zip(times, run_times(blk, img, ix, times)))
    assert got[0.0] == 2.0 and got[1.0] == 2.0
    assert got[2.0] == pytest.approx(4.0) and got[3.0] == pytest.approx(6.0) and got[4.0] == pytest.approx(8.0)
    assert got[5.0] == 10.0 and got[7.0] == 10.0
    if period == 0.001:
        assert got[1.5] == pytest.approx(3.0) and got[4.999] == pytest.approx(10.0 - 8 * 0.001 / 4)


def test_ramp_over_position_mm():
    blk, img, ix = make(Load, profile="ramp", over="position", F=20.0, at="100 mm", span="50 mm")
    xs = [0.0, 0.1, 0.125, 0.15, 0.3, 0.12]
    got = run_times(blk, img, ix, [0.1 * k for k in range(len(xs))], xs)
    assert got == pytest.approx([0.0, 0.0, 10.0, 20.0, 20.0, 8.0])  # a position profile: back at 0.12 m -> 8 N


def test_table_over_time():
    pts = [[0, 0], [2, 10], [4, 10], [5, 0]]
    for period in (0.001, 1.0):
        blk, img, ix = make(Load, period=period, profile="table", points=pts)
        times = grid(period, 6.0)
        got = dict(zip(times, run_times(blk, img, ix, times)))
        assert got[0.0] == 0.0 and got[1.0] == pytest.approx(5.0) and got[3.0] == 10.0
        assert got[5.0] == 0.0 and got[6.0] == 0.0  # held at the last point
        if period == 0.001:
            assert got[4.5] == pytest.approx(5.0) and got[0.5] == pytest.approx(2.5)


def test_table_with_units_and_holding_before_first_point():
    blk, img, ix = make(Load, profile="table", over="position",
                        points=[["10 mm", "1 N"], ["30 mm", "0.003 kN"], ["0.05 m", 3]])
    got = run_times(blk, img, ix, [0, 0.1, 0.2, 0.3, 0.4], [0.0, 0.01, 0.02, 0.04, 1.0])
    assert got == pytest.approx([1.0, 1.0, 2.0, 3.0, 3.0])


def test_start_stop_times_are_latched_window():
    blk, img, ix = make(Load, F=5.0, start=1.0, stop=2.0)
    got = run_times(blk, img, ix, [0.0, 0.9, 1.0, 1.9, 2.0, 2.1])
    assert got == [0.0, 0.0, 5.0, 5.0, 0.0, 0.0]


def test_position_start_stop_and_origin_start():
    # a time ramp that begins when the carriage passes 0.1 m: 0 -> 10 N over 2 s from that scan
    blk, img, ix = make(Load, profile="ramp", F=10.0, at=0.0, span=2.0, origin="start", x_start=0.1, x_stop=0.5)
    times = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]
    xs = [0.0, 0.05, 0.1, 0.09, 0.2, 0.5, 0.4, 0.3]
    got = run_times(blk, img, ix, times, xs)
    # starts at t = 2 (x = 0.1): u = t - 2; once started it stays on when x falls back (0.09);
    # ends for good at x >= 0.5 even when the carriage comes back
    assert got == pytest.approx([0.0, 0.0, 0.0, 5.0, 10.0, 0.0, 0.0, 0.0])


def test_position_profile_origin_start():
    blk, img, ix = make(Load, profile="step", over="position", origin="start", F=3.0, at=0.02, start=1.0)
    got = run_times(blk, img, ix, [0.0, 1.0, 2.0, 3.0], [0.5, 0.6, 0.61, 0.621])
    # starts at t = 1 with x_on = 0.6: steps when x - 0.6 >= 0.02
    assert got == [0.0, 0.0, 0.0, 3.0]


def test_reset_restarts_latches():
    blk, img, ix = make(Load, F=1.0, stop=1.0)
    run_times(blk, img, ix, [0.0, 1.0])
    blk.reset()
    blk.update(0.0)
    assert img[ix["F_vir"]] == 1.0


@pytest.mark.parametrize("params, key, message", [
    (dict(profile="step", F=1.0), "at", "profile: step needs 'at'"),
    (dict(profile="ramp", F=1.0, at=0.0), "span", "needs 'span'"),
    (dict(profile="ramp", F=1.0, at=0.0, span=0.0), "span", "greater than 0"),
    (dict(profile="constant"), "F", "needs 'F'"),
    (dict(F=1.0, F0=2.0), "F0", "'F0' is not used by profile: constant"),
    (dict(F=1.0, points=[[0, 1], [1, 2]]), "points", "not used"),
    (dict(profile="table", points=[[0, 1]]), "points", "at least two"),
    (dict(profile="table", points=[[0, 1], [0, 2]]), "points", "point 2: the first values must increase"),
    (dict(profile="table", points=[[0, 1], [1, 2, 3]]), "points", "point 2: expected a pair"),
    (dict(profile="table", points=[[0, 1], [1, "2 m"]]), "points", "point 2"),
    (dict(profile="table", points="fast"), "points", "expected a list"),
    (dict(profile="table", over="position", points=[["0 s", 1], ["1 s", 2]]), "points", "in m"),
    (dict(profile="step", F=1.0, at="2 N"), "at", "expected a time"),
    (dict(profile="step", over="position", F=1.0, at="2 s"), "at", "at is in m"),
    (dict(F=1.0, start=2.0, stop=1.0), "stop", "later than start"),
    (dict(F=1.0, x_start=0.2, x_stop=0.1), "x_stop", "beyond x_start"),
    (dict(F=1.0, over="distance"), "over", "expected one of time, position"),
    (dict(F="3 m"), "F", "cannot convert"),
    (dict(F=1.0, strat=1.0), "strat", "did you mean 'start'"),
])
def test_bad_load_parameters(params, key, message):
    assert_names_key(param_error(Load, **params), key, message)


# ------------------------------------------------------------------------------ hils.spring_load

@pytest.mark.parametrize("period", [0.001, 1.0])
def test_spring_constant_within_travel_then_released(period):
    blk, img, ix = make(SpringLoad, period=period, F="3.9 N", travel="1 m")
    xs = [0.2, 0.5, 1.2, 1.21, 1.0, 0.5]  # attached at x = 0.2 (the first scan): released beyond 1.2 m
    got = run_times(blk, img, ix, [period * k for k in range(len(xs))], xs)
    assert got == [3.9, 3.9, 3.9, 0.0, 0.0, 0.0]


def test_spring_fixed_attach_build_up_and_ramp():
    # hooked at 0.1 m, builds up over 10 mm, and released slowly over 2 s from the start at 1 s
    blk, img, ix = make(SpringLoad, F=10.0, x_attach=0.1, build_up="10 mm", ramp=2.0, start=1.0)
    times = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    xs = [0.2, 0.2, 0.2, 0.105, 0.09, 0.3]
    got = run_times(blk, img, ix, times, xs)
    # t=2: ramp 1/2, full extension -> 5; t=3: ramp done, e = 5 mm -> half -> 5; t=4: slack -> 0
    assert got == pytest.approx([0.0, 0.0, 5.0, 5.0, 0.0, 10.0])


@pytest.mark.parametrize("slack, behind", [(True, 0.0), (False, 46.1)])
def test_spring_is_a_cable_slack_behind_its_attach_point(slack, behind):
    # a cable spring pulls at and ahead of x_attach only; slack: false keeps pulling behind it
    blk, img, ix = make(SpringLoad, F=46.1, x_attach=0.0, slack=slack)
    xs = [0.0, 0.01, -0.001, -0.5, 0.0, 0.2]
    got = run_times(blk, img, ix, [0.1 * k for k in range(len(xs))], xs)
    assert got == [46.1, 46.1, behind, behind, 46.1, 46.1]


def test_spring_stop_time():
    blk, img, ix = make(SpringLoad, F=9.8, stop=0.2)
    assert run_times(blk, img, ix, [0.0, 0.1, 0.2, 0.3], [0, 0, 0, 0]) == [9.8, 9.8, 0.0, 0.0]


@pytest.mark.parametrize("params, key, message", [
    (dict(F=-1.0), "F", "at least 0"),
    (dict(F=1.0, travel=0.0), "travel", "greater than 0"),
    (dict(F=1.0, build_up=-0.1), "build_up", "at least 0"),
    (dict(F=1.0, ramp="1 m"), "ramp", "cannot convert"),
    (dict(F=1.0, start=1.0, stop=1.0), "stop", "later than start"),
    (dict(travel=1.0), None, "missing required parameter 'F'"),
])
def test_bad_spring_parameters(params, key, message):
    assert_names_key(param_error(SpringLoad, **params), key, message)


# ------------------------------------------------------------------------------ station files

@pytest.mark.parametrize("load", EXP2_LOADS)
def test_experiment2_loads_are_one_line_each(station_from, load):
    for line, key, value in [
        (f"{{type: hils.spring_load, F: {load} N, travel: 1 m}}", "F", load),
        (f"{{type: hils.load, F: {load} N}}", "F", load),
        (f"{{type: hils.constant_load, F_vir: {load} N}}", "F_vir", load),
    ]:
        st = station_from(f"""
            station: {{name: exp2}}
            scan: {{period: 0.1 s}}
            blocks:
              load: {line}
            """)
        assert st.blocks[0].params[key] == value


def test_bad_table_names_file_line_column(station_from, tmp_path):
    text = ("station: {name: x}\nscan: {period: 0.1}\nblocks:\n  load:\n    type: hils.load\n"
            "    profile: table\n    points: [[0, 0], [2, 1], [1, 3]]\n")
    with pytest.raises(StationError) as info:
        station_from(text)
    assert str(info.value).startswith(f"{tmp_path / 'station.yaml'}:7:13: blocks.load.points: point 3"), str(info.value)


def test_cross_parameter_error_names_the_instance_line(station_from, tmp_path):
    text = ("station: {name: x}\nscan: {period: 0.1}\nblocks:\n  load:\n    type: hils.load\n"
            "    profile: step\n    F: 1\n")
    with pytest.raises(StationError) as info:
        build(station_from(text), VirtualClock())
    assert str(info.value).startswith(f"{tmp_path / 'station.yaml'}:5:5: blocks.load.at: profile: step needs 'at'"), \
        str(info.value)


# ------------------------------------------------------------------------------ in the loop

@pytest.fixture(scope="module")
def curve():
    return SlipCurve.build(WheelGeometry(0.10, 0.10), SoilParams(), 60.0)


def test_spring_load_hils_matches_actual_with_the_same_spring(registry, run_station, curve):
    """Exp. 2 on the simulated station, 9.8 N: HILS with a virtual spring vs self-propelled with a real one."""
    hils = load_station(ROOT / "stations/sim-exp1-hils.yaml", registry,
                        ["blocks.load={type: hils.spring_load, F: 9.8 N, travel: 1 m}"])
    actual = load_station(ROOT / "stations/sim-exp1-actual.yaml", registry, ["devices.testbed.F_load=9.8"])
    expected = 0.10 * math.radians(10) * (1 - curve.slip_at(4.33 + 9.8))
    for st in (hils, actual):
        result, assembly, out = run_station(st, duration=40.0)
        assert result.exit_code == 0
        run = load_run(out)
        v = run.signal("v")
        assert np.mean(v[run.t > 25]) == pytest.approx(expected, rel=0.03)
    assert expected < 0.9 * 0.10 * math.radians(10) * (1 - curve.slip_at(4.33))  # the load slows the wheel


# ------------------------------------------------------------------------------ cost

@pytest.mark.parametrize("cls, params, needs_x", [
    (Load, dict(profile="table", over="position", points=[[k * 0.01, k] for k in range(50)], x_start=0.0), True),
    (Load, dict(profile="ramp", F=1.0, at=0.0, span=1.0), False),
    (SpringLoad, dict(F=9.8, travel=1.0, build_up=0.01, ramp=1.0), True),
])
@pytest.mark.timing
def test_update_is_cheap(cls, params, needs_x):
    blk, img, ix = make(cls, **params)
    if needs_x:
        img[ix["x"]] = 0.123
    blk.update(0.5)
    n = 20000
    per_call = min(timeit.repeat(lambda: blk.update(0.5), number=n, repeat=3)) / n
    assert per_call < 20e-6  # ~1 us on a desktop; loose against slow CI machines

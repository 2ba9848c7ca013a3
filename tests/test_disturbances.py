"""Disturbance forces F_dist: impulse area, step, sine, band-limited seeded noise, time and position triggers."""
from __future__ import annotations

import math
import timeit

import numpy as np
import pytest
from conftest import assert_names_key, param_error
from test_loads import grid, make, run_times

from hilsplc.blocks.disturbances import Disturbance
from hilsplc.blocks.dynamics import Dynamics
from hilsplc.errors import StationError


def series(period, until, **params):
    blk, img, ix = make(Disturbance, period=period, **params)
    times = grid(period, until)
    return times, run_times(blk, img, ix, times, out="F_dist")


# ------------------------------------------------------------------------------ impulse

@pytest.mark.parametrize("period, width", [(0.1, 0.01), (0.1, 0.1), (0.001, 0.0002), (1.0, 0.1), (1.0, None)])
def test_impulse_no_wider_than_a_period_is_one_scan_of_area_over_period(period, width):
    kw = {} if width is None else {"width": width}
    times, got = series(period, 3.0, shape="impulse", area=2.0, at=1.0, **kw)
    k = times.index(1.0)
    assert got[k] == pytest.approx(2.0 / period)
    assert all(g == 0.0 for i, g in enumerate(got) if i != k)
    assert sum(got) * period == pytest.approx(2.0)  # the impulse [N s] is kept


def test_impulse_wider_than_a_period_by_hand():
    # area 1 N s over 0.25 s at 0.1 s: height 4 N, scans of 4, 4, then half a scan: 2 N
    times, got = series(0.1, 1.0, shape="impulse", area=1.0, width="250 ms", at=0.2)
    assert got[:7] == pytest.approx([0, 0, 4.0, 4.0, 2.0, 0, 0])
    assert sum(got) * 0.1 == pytest.approx(1.0)


def test_impulse_at_1ms_non_multiple_width():
    times, got = series(0.001, 0.1, shape="impulse", area=-0.21, width=0.0105, at=0.05)
    k = times.index(0.05)
    assert got[k:k + 10] == pytest.approx([-20.0] * 10)  # -0.21 / 0.0105
    assert got[k + 10] == pytest.approx(-10.0) and got[k + 11] == 0.0
    assert sum(got) * 0.001 == pytest.approx(-0.21)


def test_time_trigger_starts_at_the_first_scan_at_or_after_at():
    times, got = series(0.1, 1.0, shape="impulse", area=1.0, at=0.25)
    assert got[times.index(0.3)] == pytest.approx(10.0) and sum(got) == pytest.approx(10.0)


def test_impulse_moves_the_dynamics_by_its_area():
    # Delta v = area / m when F_dist enters F_t through the dynamics' forces
    for period in (0.001, 0.1, 1.0):
        dist, dimg, dix = make(Disturbance, period=period, shape="impulse", area=0.5, width=0.003)
        dyn, img, ix = make(Dynamics, period=period, m=2.0, F_D=0.0, d=0.0, form="paper", loads=[],
                            forces=["F_dist"])
        for t in grid(period, 2.0):
            dist.update(t)
            img[ix["F_dist"]] = dimg[dix["F_dist"]]
            img[ix["F_hat"]] = 0.0
            dyn.update(t)
        assert img[ix["v"]] == pytest.approx(0.25)


# ------------------------------------------------------------------------------ step and sine

@pytest.mark.parametrize("period", [0.001, 1.0])
def test_step_with_duration(period):
    times, got = series(period, 5.0, shape="step", F="5 N", at="1 s", duration="2 s")
    f = dict(zip(times, got))
    assert f[0.0] == 0.0 and f[1.0] == 5.0 and f[2.0] == 5.0 and f[3.0] == 0.0 and f[5.0] == 0.0
    if period < 1:
        assert f[0.999] == 0.0 and f[2.999] == 5.0


@pytest.mark.parametrize("period", [0.001, 0.25])
def test_sine_by_hand(period):
    # 2 sin(2 pi 0.5 (t - 1) + 90 deg): 2 at t = 1, 0 at 1.5, -2 at 2, sqrt(2) at 1.25
    times, got = series(period, 3.0, shape="sine", amplitude=2.0, frequency="0.5 Hz", phase="90 deg", at=1.0)
    f = dict(zip(times, got))
    assert f[0.75] == 0.0
    assert f[1.0] == pytest.approx(2.0) and f[1.5] == pytest.approx(0.0, abs=1e-12)
    assert f[2.0] == pytest.approx(-2.0) and f[1.25] == pytest.approx(math.sqrt(2.0))


def test_sine_at_1s_period_samples_the_sine():
    times, got = series(1.0, 4.0, shape="sine", amplitude=3.0, frequency=0.25)
    assert got == pytest.approx([0.0, 3.0, 0.0, -3.0, 0.0], abs=1e-12)


def test_position_trigger_is_latched_and_timed_from_its_scan():
    blk, img, ix = make(Disturbance, shape="step", F=-4.0, trigger="position", at="150 mm", duration=0.2)
    xs = [0.0, 0.1, 0.15, 0.14, 0.2, 0.3]
    got = run_times(blk, img, ix, [0.0, 0.1, 0.2, 0.3, 0.4, 0.5], xs, out="F_dist")
    assert got == [0.0, 0.0, -4.0, -4.0, 0.0, 0.0]  # on at t = 0.2 (x = 0.15), for 0.2 s, not re-armed


def test_time_trigger_reads_no_x():
    blk, img, ix = make(Disturbance, shape="step", F=1.0)
    assert "x" not in ix


# ------------------------------------------------------------------------------ noise

def noise(period, n, name="dist", seed=7, **params):
    blk, img, ix = make(Disturbance, period=period, name=name, seed=seed, shape="noise", **params)
    out = np.empty(n)
    i = ix["F_dist"]
    for k in range(n):
        blk.update(k * period)
        out[k] = img[i]
    return out


def power_below(y, period, f):
    p = np.abs(np.fft.rfft(y - y.mean())) ** 2
    freq = np.fft.rfftfreq(len(y), period)
    return p[(freq > 0) & (freq < f)].sum() / p[freq > 0].sum()


def test_noise_is_deterministic_for_a_seed_and_name():
    a = noise(0.01, 500, std=1.0, cutoff=2.0)
    b = noise(0.01, 500, std=1.0, cutoff=2.0)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, noise(0.01, 500, seed=8, std=1.0, cutoff=2.0))
    assert not np.array_equal(a, noise(0.01, 500, name="other", std=1.0, cutoff=2.0))
    blk, img, ix = make(Disturbance, period=0.01, name="dist", seed=7, shape="noise", std=1.0, cutoff=2.0)
    first = run_times(blk, img, ix, [0.0, 0.01, 0.02], out="F_dist")
    blk.reset()
    assert run_times(blk, img, ix, [0.0, 0.01, 0.02], out="F_dist") == first  # reset restarts the stream


@pytest.mark.slow
def test_first_order_noise_std_and_bandwidth():
    period, fc, a = 0.001, 5.0, math.exp(-2 * math.pi * 5.0 * 0.001)
    y = noise(period, 200_000, std=2.0, cutoff=fc)
    assert y.std() == pytest.approx(2.0, rel=0.08)
    assert abs(y.mean()) < 0.2
    assert np.corrcoef(y[1:], y[:-1])[0, 1] == pytest.approx(a, abs=0.01)
    # a first-order low-pass puts half of its power below its cutoff
    assert 0.42 < power_below(y, period, fc) < 0.58
    assert power_below(y, period, 10 * fc) > 0.9


def test_second_order_noise_std_and_bandwidth():
    period, fc = 0.001, 5.0
    y = noise(period, 200_000, std=0.5, cutoff=fc, order=2)
    assert y.std() == pytest.approx(0.5, rel=0.1)
    # two equal poles with -3 dB at fc: 65 % of the power below fc, and a steeper roll-off
    assert 0.57 < power_below(y, period, fc) < 0.73
    assert power_below(y, period, 5 * fc) > 0.98


def test_noise_std_holds_at_1s_period_and_from_the_first_scan():
    y = noise(1.0, 20_000, std=3.0, cutoff=0.05)
    assert y.std() == pytest.approx(3.0, rel=0.08)
    # stationary from the start: the first samples of many seeds have the requested spread
    firsts = np.array([noise(1.0, 1, seed=s, std=3.0, cutoff=0.05, order=2)[0] for s in range(400)])
    assert firsts.std() == pytest.approx(3.0, rel=0.15)


def test_noise_duration_and_trigger():
    y = noise(0.1, 40, std=1.0, cutoff=1.0, at=1.0, duration=2.0)
    assert np.all(y[:10] == 0.0) and np.all(y[10:30] != 0.0) and np.all(y[30:] == 0.0)


# ------------------------------------------------------------------------------ parameters

@pytest.mark.parametrize("params, key, message", [
    (dict(shape="sine", amplitude=1.0), "frequency", "shape: sine needs 'frequency'"),
    (dict(shape="impulse"), "area", "needs 'area'"),
    (dict(shape="impulse", area=1.0, duration=1.0), "duration", "width"),
    (dict(shape="impulse", area=1.0, width=0.0), "width", "greater than 0"),
    (dict(shape="step", F=1.0, amplitude=2.0), "amplitude", "'amplitude' is not used by shape: step"),
    (dict(shape="noise", std=1.0), "cutoff", "needs 'cutoff'"),
    (dict(shape="noise", std=1.0, cutoff=0.0), "cutoff", "greater than 0"),
    (dict(shape="noise", std=-1.0, cutoff=1.0), "std", "at least 0"),
    (dict(shape="noise", std=1.0, cutoff=1.0, order=3), "order", "at most 2"),
    (dict(shape="sine", amplitude=1.0, frequency="1 s"), "frequency", "cannot convert"),
    (dict(shape="step", F=1.0, at="1 N"), "at", "expected a time"),
    (dict(shape="step", F=1.0, trigger="position", at="1 s"), "at", "at is in m"),
    (dict(shape="bump", F=1.0), "shape", "expected one of impulse"),
    (dict(F=1.0), None, "missing required parameter 'shape'"),
])
def test_bad_disturbance_parameters(params, key, message):
    assert_names_key(param_error(Disturbance, **params), key, message)


def test_bad_disturbance_in_a_station_file(station_from, tmp_path):
    text = ("station: {name: x}\nscan: {period: 0.1}\nblocks:\n  kick:\n    type: hils.disturbance\n"
            "    shape: impulse\n    area: 1\n    width: -5 ms\n")
    with pytest.raises(StationError) as info:
        station_from(text)
    assert str(info.value).startswith(f"{tmp_path / 'station.yaml'}:8:12: blocks.kick.width: must be greater than 0")


# ------------------------------------------------------------------------------ cost

@pytest.mark.parametrize("params", [
    dict(shape="noise", std=1.0, cutoff=1.0, order=2),
    dict(shape="sine", amplitude=1.0, frequency=1.0, trigger="position", at=0.0),
    dict(shape="impulse", area=1.0, width=1e9),
])
@pytest.mark.timing
def test_update_is_cheap(params):
    blk, img, ix = make(Disturbance, **params)
    blk.update(0.0)
    n = 20000
    per_call = min(timeit.repeat(lambda: blk.update(0.5), number=n, repeat=3)) / n
    assert per_call < 20e-6

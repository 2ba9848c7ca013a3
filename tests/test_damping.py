"""The damping forms of hils.dynamics: updates worked by hand, invariants, and the adaptive form on the sim station."""
from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import ROOT
from hypothesis import given, settings
from hypothesis import strategies as st

from hilsplc import FaultError
from hilsplc.analysis.lags import lag_radius
from hilsplc.analysis.linear import critical, loop_gain, spectral_radius
from hilsplc.analysis.loop import station_lags, station_loop
from hilsplc.analysis.operating_point import model_operating_point
from hilsplc.analysis.runs import load_run
from hilsplc.blocks.dynamics import FORMS, Dynamics
from hilsplc.station.spec import load_station
from hilsplc.testing import standalone

HILS = ROOT / "stations/sim-exp1-hils.yaml"
NO_LAGS = ["devices.testbed.tau_servo=0", "devices.testbed.force_lag=0"]


def make(period=0.1, **params):
    return standalone(Dynamics, period, name="dynamics", **params)


def test_all_forms_are_selectable():
    assert FORMS == ("paper", "effective_mass", "viscous", "adaptive")
    for form in FORMS:
        make(form=form)


# --- updates worked by hand ------------------------------------------------------------------


def test_viscous_form_by_hand():
    blk, img, ix = make(m=10, F_D=4.33, b=100, v0=0.01, form="viscous", d=0.994)  # d is not used
    img[ix["F_hat"]] = 10.0
    blk.update(0.0)
    # F_t = 10 - 4.33 - 100 * 0.01 = 4.67; a = 0.467; v = 0.01 + 0.467 * 0.1 = 0.0567
    assert img[ix["F_t"]] == pytest.approx(4.67, abs=1e-12)
    assert img[ix["a"]] == pytest.approx(0.467, abs=1e-12)
    assert img[ix["v"]] == pytest.approx(0.0567, abs=1e-12)
    img[ix["F_hat"]] = 6.0
    blk.update(0.1)
    # F_t = 6 - 4.33 - 100 * 0.0567 = -4.0; v = 0.0567 - 0.04 = 0.0167
    assert img[ix["F_t"]] == pytest.approx(-4.0, abs=1e-12)
    assert img[ix["v"]] == pytest.approx(0.0167, abs=1e-12)


def test_viscous_without_damper_is_newton():
    blk, img, ix = make(m=2, F_D=0, form="viscous", loads=[])
    img[ix["F_hat"]] = 1.0
    for k in range(3):
        blk.update(0.1 * k)
    assert img[ix["v"]] == pytest.approx(3 * 0.05)


def test_damper_combines_with_effective_mass():
    blk, img, ix = make(m=5, F_D=1.0, d=0.5, b=50, v0=0.02, form="effective_mass", loads=[])
    img[ix["F_hat"]] = 20.0
    blk.update(0.0)
    # F_t = 20 - 1 - 50 * 0.02 = 18; a = 3.6; v = 0.02 + 0.5 * 3.6 * 0.1 = 0.2
    assert img[ix["F_t"]] == pytest.approx(18.0)
    assert img[ix["v"]] == pytest.approx(0.2)


def test_damper_combines_with_paper_form():
    blk, img, ix = make(m=1, F_D=0, d=0.9, b=10, v0=0.1, form="paper", loads=[])
    img[ix["F_hat"]] = 5.0
    blk.update(0.0)
    # F_t = 5 - 10 * 0.1 = 4; v = 0.1 + 4 * 0.1 - 0.9 * (0.1 - 0.1) = 0.5
    assert img[ix["v"]] == pytest.approx(0.5)
    blk.update(0.1)
    # F_t = 5 - 10 * 0.5 = 0; v = 0.5 + 0 - 0.9 * (0.5 - 0.1) = 0.14
    assert img[ix["F_t"]] == pytest.approx(0.0, abs=1e-12)
    assert img[ix["v"]] == pytest.approx(0.14)


def test_existing_forms_unchanged_with_default_damper():
    # the same arithmetic as before the damper existed (bit for bit: records must not change)
    for form in ("paper", "effective_mass"):
        blk, img, ix = make(form=form, d=0.994, v0=0.003)
        v1 = v2 = 0.003
        for k, f in enumerate([10.0, 6.0, 2.0, 25.0]):
            img[ix["F_hat"]] = f
            img[ix["F_vir"]] = 0.5
            blk.update(0.1 * k)
            f_t = f - 4.33
            f_t -= 0.5
            a = f_t / 10.0
            v = v1 + a * 0.1 - 0.994 * (v1 - v2) if form == "paper" else v1 + (1.0 - 0.994) * a * 0.1
            v2, v1 = v1, v
            assert img[ix["v"]] == v and img[ix["F_t"]] == f_t and img[ix["a"]] == a


def test_adaptive_form_by_hand():
    # m = 10 kg, dt = 0.1 s (m/dt = 100 kg/s), target 0, no rate limit to speak of, N = 1
    blk, img, ix = make(m=10, F_D=0, loads=[], form="adaptive", d=0.95, c_s0=500, d_min=0, d_max=0.999,
                        d_rate=1000, c_min=1, c_max=1e6, dv_min=1e-6, adapt_after=0, T_forget=1, T_window=0.1)
    assert img[ix["c_s_est"]] == 500 and img[ix["d"]] == 0.95
    # scan 0: no previous force: no update; d -> 1 - 100/500 = 0.8; v0 = (1 - 0.8) * (1.0/10) * 0.1 = 0.002
    img[ix["F_hat"]] = 1.0
    blk.update(0.0)
    assert img[ix["d"]] == pytest.approx(0.8)
    assert img[ix["c_s_est"]] == 500
    assert img[ix["v"]] == pytest.approx(0.002)
    # scan 1: df = 0.5 - 1.0 = -0.5 against dv = 0.002 - 0: the sample says c = 250; the prior
    # (P0 = 1/dv_min^2) weighs one part in 4e6 of it:
    #   k = P phi / (lam + phi^2 P), c = 500 + k (df - phi 500), phi = -dv
    lam, P, phi = math.exp(-0.1), 1e12, -0.002
    k = P * phi / (lam + phi * P * phi)
    c = 500 + k * (-0.5 - phi * 500)
    img[ix["F_hat"]] = 0.5
    blk.update(0.1)
    assert img[ix["c_s_est"]] == pytest.approx(c, rel=1e-12)
    assert c == pytest.approx(250.0, abs=1e-3)
    assert img[ix["d"]] == pytest.approx(1 - 100 / c, rel=1e-12)  # 0.6
    assert img[ix["v"]] == pytest.approx(0.002 + (1 - (1 - 100 / c)) * 0.05 * 0.1, rel=1e-9)  # 0.004
    # scan 2: another sample with the same ratio: the estimate stays at 250
    img[ix["F_hat"]] = 0.0
    blk.update(0.2)
    assert img[ix["c_s_est"]] == pytest.approx(250.0, abs=1e-3)


def test_adaptive_recovers_the_stiffness_of_a_linear_soil():
    # a linear soil F_hat = 30 - c v_{t-1} with c = 800 N s/m: every sample says 800
    blk, img, ix = make(m=10, F_D=4.33, loads=[], form="adaptive", d=0.99, dv_min=1e-7, adapt_after=0, d_min=0.5)
    v_prev = 0.0
    for k in range(400):
        img[ix["F_hat"]] = 30.0 - 800.0 * v_prev
        blk.update(0.1 * k)
        v_prev = img[ix["v"]]
    assert img[ix["c_s_est"]] == pytest.approx(800.0, rel=1e-6)
    g = 800.0 * 0.1 / 10
    assert img[ix["d"]] == pytest.approx(1 - 1 / g, abs=0.003)  # deadbeat: 0.875


# --- adaptive: guards, bounds, rate limit, ports ------------------------------------------------


def test_adaptive_writes_d_and_estimate_other_forms_keep_their_ports():
    for form in ("paper", "effective_mass", "viscous"):
        _, _, ix = make(form=form)
        assert set(ix) == {"F_hat", "F_vir", "F_t", "a", "v"}
        _, img, ix = make(form=form, record_d=True, d=0.97)
        assert "d" in ix and "c_s_est" not in ix and img[ix["d"]] == 0.97
    blk, img, ix = make(form="adaptive")
    assert blk.ports().writes["d"] == "1" and blk.ports().writes["c_s_est"] == "N*s/m"


def test_adaptive_initial_estimate_keeps_d_still_without_data():
    blk, img, ix = make(form="adaptive", d=0.994, m=10)
    # c_s0 default: (1 - target) m / ((1 - d) dt) = 100 / 0.006
    assert blk.initial_estimate() == pytest.approx(100 / 0.006)
    img[ix["F_hat"]] = 4.33
    for k in range(50):
        blk.update(0.1 * k)
        assert img[ix["d"]] == pytest.approx(0.994)


def test_adaptive_needs_excitation_and_waits_for_adapt_after():
    blk, img, ix = make(form="adaptive", d=0.95, c_s0=2000, dv_min=1e-3, adapt_after=1.0, d_min=0.0)
    c0 = img[ix["c_s_est"]]
    v_prev = 0.0
    for k in range(10):  # before adapt_after: big steps, no update
        img[ix["F_hat"]] = 50.0 - 300.0 * v_prev
        blk.update(0.1 * k)
        v_prev = img[ix["v"]]
    assert img[ix["c_s_est"]] == c0
    blk2, img2, ix2 = make(form="adaptive", d=0.95, c_s0=2000, dv_min=1.0, adapt_after=0.0, d_min=0.0)
    v_prev = 0.0
    for k in range(20):  # dv always below dv_min: no update
        img2[ix2["F_hat"]] = 50.0 - 300.0 * v_prev
        blk2.update(0.1 * k)
        v_prev = img2[ix2["v"]]
    assert img2[ix2["c_s_est"]] == 2000


def test_adaptive_rejects_samples_the_soil_cannot_explain():
    blk, img, ix = make(form="adaptive", m=10, F_D=0.0, loads=[], d=0.9, c_s0=1000, d_min=0.0, dv_min=1e-9,
                        adapt_after=0.0, c_min=10, c_max=5000)
    vs = []

    def scan(k, f):
        img[ix["F_hat"]] = f
        blk.update(0.1 * k)
        vs.append(img[ix["v"]])

    scan(0, 10.0)  # no previous force: no sample; v0 = 0.1 * 1 * 0.1 = 0.01
    scan(1, 110.0)  # +100 N against dv = +0.01 m/s: a negative stiffness: rejected
    assert img[ix["c_s_est"]] == 1000
    f2 = 110.0 - 1e5 * (vs[1] - vs[0])  # a ratio of 1e5 N s/m > c_max: rejected
    scan(2, f2)
    assert img[ix["c_s_est"]] == 1000
    scan(3, f2 - 2000.0 * (vs[2] - vs[1]))  # 2000 N s/m: accepted
    assert img[ix["c_s_est"]] == pytest.approx(2000.0, rel=1e-6)


def test_adaptive_bounds_and_rate_limit_on_a_stepping_soil():
    blk, img, ix = make(form="adaptive", d=0.95, d_min=0.93, d_max=0.97, d_rate=0.05, dv_min=1e-7,
                        adapt_after=0.0, c_min=100, c_max=1e5)
    dt = 0.1
    v_prev, d_prev = 0.0, img[ix["d"]]
    for k in range(600):
        c = 500.0 if (k // 100) % 2 == 0 else 20000.0  # soft, then very stiff, ...
        img[ix["F_hat"]] = 10.0 - c * v_prev + 0.01 * math.sin(k)
        blk.update(k * dt)
        d = img[ix["d"]]
        assert 0.93 <= d <= 0.97
        assert abs(d - d_prev) <= 0.05 * dt * (1 + 1e-9)
        assert 100 <= img[ix["c_s_est"]] <= 1e5
        d_prev, v_prev = d, img[ix["v"]]


def test_adaptive_parameters_checked():
    with pytest.raises(ValueError, match="d_min"):
        make(form="adaptive", d_min=0.99, d_max=0.95)
    with pytest.raises(ValueError, match="c_min"):
        make(form="adaptive", c_min=1e5, c_max=10)
    with pytest.raises(Exception, match="below 1"):
        make(form="adaptive", target=1.0)


def test_adaptive_tau_target_and_window_follow_the_period():
    for period in (0.001, 0.01, 0.1, 1.0):
        blk, _, _ = make(period=period, form="adaptive", tau_target=0.5, T_window=0.1, d_rate=0.2)
        assert blk._one_minus_p == pytest.approx(1 - math.exp(-period / 0.5))
        assert blk._n_win == max(1, round(0.1 / period))
        assert blk._step == pytest.approx(0.2 * period)


def test_non_finite_velocity_faults_the_run():
    blk, img, ix = make(form="viscous")
    img[ix["F_hat"]] = math.inf
    with pytest.raises(FaultError, match="not finite"):
        blk.update(0.0)


# --- properties ---------------------------------------------------------------------------------


@settings(max_examples=120, deadline=None)
@given(form=st.sampled_from(FORMS), d=st.floats(0, 1), m=st.floats(0.1, 100), f_d=st.floats(-50, 50),
       period=st.floats(1e-3, 1.0), b=st.floats(-1e4, 1e4), target=st.floats(0, 0.99),
       d_min=st.floats(0, 0.5), d_rate=st.floats(1e-3, 10.0))
def test_rest_stays_at_rest_for_every_form(form, d, m, f_d, period, b, target, d_min, d_rate):
    blk, img, ix = make(period=period, m=m, F_D=f_d, d=d, form=form, b=b, target=target, d_min=d_min,
                        d_rate=d_rate, adapt_after=0.0)
    img[ix["F_hat"]] = f_d  # zero net force, zero initial velocity
    for k in range(50):
        blk.update(k * period)
        assert img[ix["v"]] == 0.0
        assert img[ix["F_t"]] == 0.0


@settings(max_examples=60, deadline=None)
@given(forces=st.lists(st.floats(-30, 30), min_size=5, max_size=60), period=st.floats(1e-3, 1.0),
       d0=st.floats(0, 1), lo=st.floats(0, 0.9), width=st.floats(0, 0.1), rate=st.floats(1e-3, 5))
def test_adaptive_d_respects_bounds_and_rate(forces, period, d0, lo, width, rate):
    hi = min(1.0, lo + width)
    blk, img, ix = make(period=period, form="adaptive", d=d0, d_min=lo, d_max=hi, d_rate=rate, dv_min=1e-9,
                        adapt_after=0.0)
    d_prev = img[ix["d"]]
    assert lo <= d_prev <= hi
    for k, f in enumerate(forces):
        img[ix["F_hat"]] = f
        blk.update(k * period)
        d = img[ix["d"]]
        assert lo <= d <= hi
        assert abs(d - d_prev) <= rate * period * (1 + 1e-9) + 1e-15
        assert blk.params["c_min"] <= img[ix["c_s_est"]] <= blk.params["c_max"]
        d_prev = d


@pytest.mark.timing
def test_per_scan_cost():
    """Per-scan cost, worst path (the adaptive estimator updates every scan): well under the
    targets (5 us; adaptive 20 us) on an idle machine; the bound here is loose for CI noise."""
    import timeit
    for form in FORMS:
        blk, img, ix = make(form=form, d=0.5, d_min=0.0, dv_min=1e-12, adapt_after=0.0, c_min=1e-3, c_max=1e12)
        i_f = ix["F_hat"]
        k = [0]

        def step(img=img, i_f=i_f, blk=blk, k=k):
            img[i_f] = 10.0 - 20.0 * blk._v1 + 1e-3 * (k[0] % 7)
            k[0] += 1
            blk.update(k[0] * 0.1)
        n = 20000
        cost = min(timeit.repeat(step, number=n, repeat=3)) / n
        assert cost < (100e-6 if form == "adaptive" else 25e-6), (form, cost)


# --- the adaptive form on the simulated station -------------------------------------------------


def _run(registry, run_station, overrides, duration):
    st = load_station(HILS, registry, overrides)
    result, assembly, out = run_station(st, duration=duration)
    assert result.exit_code == 0, result.reason
    return st, load_run(out)


@pytest.fixture(scope="module")
def model():
    from hilsplc.station.registry import load_registry
    loop = station_loop(load_station(HILS, load_registry()))
    return loop, model_operating_point(loop)


def test_adaptive_on_the_sim_station_settles_stable_and_records_d(registry, run_station, model):
    loop, op = model
    st, run = _run(registry, run_station, ["blocks.dynamics.form=adaptive"], 40.0)
    t, v, d, c = run.t, run.signal("v"), run.signal("d"), run.signal("c_s_est")
    assert np.all(np.isfinite(d)) and np.all(np.isfinite(c)) and len(d) == len(t)
    p = next(b for b in st.blocks if b.name == "dynamics").params
    assert np.all((d >= p["d_min"]) & (d <= p["d_max"]))
    assert np.all(np.abs(np.diff(d)) <= p["d_rate"] * 0.1 * (1 + 1e-9))
    assert d[0] == pytest.approx(0.994)
    late = t > 20
    assert np.ptp(d[late]) < 0.003  # converged
    d_end = float(d[-1])
    # the estimate is the stiffness of the start-up transient (DP falls from ~25 N at s = 1 to 4.33 N
    # at s = 0.109: a secant ~ 0.6 c_s), above the half of c_s the deadbeat target needs to be stable:
    assert 0.5 * op.c_s < c[-1] < 1.1 * op.c_s
    assert 0.90 < d_end < 0.96
    g = loop_gain(op.c_s, loop.dt, loop.m)
    assert abs(d_end - critical("effective_mass", g).value) < 0.04
    assert spectral_radius("effective_mass", g, d_end) < 1
    lags = station_lags(loop)
    assert lag_radius("effective_mass", g, d_end, 0.0, loop.dt, lags.tau_servo, lags.tau_force,
                                lags.substep) < 0.8
    assert np.mean(v[late]) == pytest.approx(op.v, rel=0.01)
    assert np.ptp(v[late]) < 0.05 * op.v


@pytest.mark.parametrize("lags", [True, False])
def test_adaptive_converges_to_the_predicted_deadbeat_near_the_operating_point(registry, run_station, model, lags):
    # started near the steady velocity (a small transient: the local stiffness), noise-free sensor
    loop, op = model
    over = ["blocks.dynamics.form=adaptive", "blocks.dynamics.v0=0.0155", "blocks.dynamics.dv_min=1e-8",
            "devices.force.noise=0"] + ([] if lags else NO_LAGS)
    _, run = _run(registry, run_station, over, 10.0)
    d = run.signal("d")
    predicted = critical("effective_mass", loop_gain(op.c_s, loop.dt, loop.m)).value
    assert predicted == pytest.approx(0.952, abs=0.001)
    assert abs(float(d[-1]) - predicted) < 0.01
    assert run.signal("c_s_est")[-1] == pytest.approx(op.c_s, rel=0.15)


def test_adaptive_bounds_hold_on_the_sim_station(registry, run_station):
    _, run = _run(registry, run_station, ["blocks.dynamics.form=adaptive", "blocks.dynamics.d_min=0.93",
                                          "blocks.dynamics.d_max=0.97", "blocks.dynamics.d_rate=0.02"], 20.0)
    d = run.signal("d")
    assert np.all((d >= 0.93) & (d <= 0.97))
    assert np.all(np.abs(np.diff(d)) <= 0.02 * 0.1 * (1 + 1e-9))
    assert d[0] == pytest.approx(0.97)  # the initial 0.994, bounded
    assert d[-1] < 0.96


@pytest.mark.parametrize("period", [0.001, 0.01, 0.05, 1.0])
def test_adaptive_is_stable_at_any_period(registry, run_station, model, period):
    loop, op = model
    duration = 40.0 if period == 1.0 else 15.0
    _, run = _run(registry, run_station, ["blocks.dynamics.form=adaptive", f"scan.period={period}"], duration)
    t, v = run.t, run.signal("v")
    late = t > duration - 5
    assert np.mean(v[late]) == pytest.approx(op.v, rel=0.02)
    assert np.ptp(v[late]) < 0.1 * op.v

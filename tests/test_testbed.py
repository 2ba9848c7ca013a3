"""sim.testbed's integration: exact discrete lags, and the whole-scan step against the sub-steps."""
from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import ROOT

from hilsplc.analysis.runs import load_run
from hilsplc.contract.clock import VirtualClock
from hilsplc.sim import testbed as tb
from hilsplc.station.assembly import build
from hilsplc.station.spec import load_station

STATIONS = ROOT / "stations"
HILS = STATIONS / "sim-exp1-hils.yaml"


def active_testbed(registry, overrides=(), station=HILS) -> tb.Testbed:
    """The station's sim.testbed, configured and activated (its carriage attached), at t = 0."""
    assembly = build(load_station(station, registry, list(overrides)), VirtualClock())
    for dev in assembly.devices:
        dev.configure()
    for dev in assembly.devices:
        dev.activate()
    return next(d for d in assembly.devices if isinstance(d, tb.Testbed))


@pytest.mark.parametrize("integration", ["scan", "substep"])
def test_lag_step_responses_are_exact_at_the_scan_instants(registry, integration):
    # a zero-order-hold input: y(t_k) = u (1 - exp(-t_k / tau)) at every scan, whatever the sub-step
    bed = active_testbed(registry, [f"devices.testbed.integration={integration}",
                                    "devices.testbed.tau_servo=0.03 s", "devices.testbed.tau_motor=0.07 s",
                                    "devices.testbed.force_lag=0.04 s", "devices.testbed.tau_sinkage=0.5 s"])
    assert bed.whole_scan == (integration == "scan")
    v_cmd, w_cmd = 0.012, math.radians(10.0)
    bed.v_cmd, bed.omega_cmd = v_cmd, w_cmd
    for k in range(1, 31):
        t = k * 0.1  # the executive's instants: spans differ from 0.1 s by rounding
        bed.advance_to(t)
        assert bed.v == pytest.approx(v_cmd * -math.expm1(-t / 0.03), rel=0, abs=1e-12 * v_cmd)
        assert bed.omega == pytest.approx(w_cmd * -math.expm1(-t / 0.07), rel=0, abs=1e-12 * w_cmd)
    # wheel and carriage now steady: the soil is constant and the force and sinkage lags step
    dp, h_ss = bed._soil_at(bed.v, 0.10 * bed.omega)[1:]
    assert dp == pytest.approx(bed.dp, rel=1e-9)
    bed.f_meas, h0, t0 = 0.0, bed.h, bed.t
    for k in range(31, 61):
        t = k * 0.1
        bed.advance_to(t)
        assert bed.f_meas == pytest.approx(dp * -math.expm1(-(t - t0) / 0.04), rel=0, abs=1e-12 * abs(dp))
        assert bed.h == pytest.approx(h_ss + (h0 - h_ss) * math.exp(-(t - t0) / 0.5), rel=0, abs=1e-12 * h_ss)


@pytest.mark.parametrize("taus", [(0.05, 0.05), (0.03, 0.07), (0.0, 0.05), (0.05, 0.0), (0.0, 0.0)])
def test_whole_scan_is_the_sub_stepped_model_for_a_quadratic_soil(registry, taus):
    # the whole-scan step interpolates the soil quadratically in y = 1 - exp(-t / sigma) between
    # three of the sub-step instants: with a soil quadratic in the one velocity that moves, it is
    # the sub-stepped recursion summed, to rounding (20 sub-steps a scan here)
    tau_s, tau_m = taus
    over = [f"devices.testbed.tau_servo={tau_s}", f"devices.testbed.tau_motor={tau_m}",
            "devices.testbed.force_lag=0.05", "devices.testbed.tau_sinkage=0.3"]
    beds = [active_testbed(registry, over + [f"devices.testbed.integration={i}"]) for i in ("scan", "substep")]
    assert [b.whole_scan for b in beds] == [True, False]
    moving_wheel = tau_s == 0.0  # the carriage jumps to its command, the wheel's lag moves
    rng = np.random.default_rng(5)
    w0 = math.radians(10.0)
    for bed in beds:
        if moving_wheel:
            bed._soil_at = lambda v, rw: (0.0, 3.0 + 800.0 * rw - 9e3 * rw * rw, 0.02 + 0.3 * rw + 2.0 * rw * rw)
        else:
            bed._soil_at = lambda v, rw: (0.0, 25.0 - 1500.0 * v + 2e4 * v * v, 0.02 + 0.1 * v - 3.0 * v * v)
        bed.omega = bed.omega_cmd = w0
    for k in range(1, 80):
        v_cmd, w_cmd = rng.uniform(0.0, 0.03), (w0 * rng.uniform(0.5, 1.5) if moving_wheel else w0)
        for bed in beds:
            bed.v_cmd, bed.omega_cmd = v_cmd, w_cmd
            bed.advance_to(k * 0.1)
        a, b = beds
        for name in ("v", "omega", "x", "f_meas", "h", "dp"):
            assert getattr(a, name) == pytest.approx(getattr(b, name), rel=1e-11, abs=1e-14), (k, name)


def test_whole_scan_stays_close_to_the_sub_steps_on_exp1(registry, run_station):
    # the real (piecewise-linear, curved) soil: the interpolation error is largest in the start-up
    # transient and vanishes at steady state
    runs = {}
    for integration in ("scan", "substep"):
        st = load_station(HILS, registry, [f"devices.testbed.integration={integration}"])
        _, assembly, out = run_station(st, duration=30.0)
        bed = next(d for d in assembly.devices if isinstance(d, tb.Testbed))
        assert bed.whole_scan == (integration == "scan")
        runs[integration] = load_run(out)
    a, b = runs["scan"], runs["substep"]
    t = a.t
    assert np.array_equal(t, b.t)
    df = np.abs(a.signal("F_hat") - b.signal("F_hat"))
    assert df.max() < 0.02 and df[t > 10].max() < 1e-6
    v = b.signal("v")
    assert np.max(np.abs(a.signal("v") - v)) < 1e-4 * np.max(np.abs(v))
    assert np.max(np.abs(a.signal("sinkage") - b.signal("sinkage"))) <= 2e-6  # the scale's resolution is 1 um


@pytest.mark.parametrize("station,overrides,expected", [
    ("sim-exp1-actual.yaml", [], False),  # the free carriage: the implicit step against the soil
    ("sim-exp3-actual-surface.yaml", [], False),  # a physical bar on the free carriage
    ("sim-exp1-hils.yaml", ["devices.testbed.obstacle_x=0.15"], False),  # a physical bar under the HILS
    ("sim-exp3-hils-surface.yaml", [], True),  # the HILS's bar is virtual: none on the testbed
    ("sim-exp1-hils.yaml", [], True),
])
def test_only_the_servo_carriage_without_a_bar_skips_the_sub_steps(registry, station, overrides, expected):
    bed = active_testbed(registry, overrides, station=STATIONS / station)
    assert bed.whole_scan is expected


@pytest.mark.parametrize("load, slack, x_end", [
    (46.1, True, 0.0),       # cannot pull it: the spring pulls the carriage back to its attach point, no further
    (38.3, True, 0.0),
    (46.1, False, -0.1),     # the former load kept pulling behind the start: at most this far after 20 s
    (3.9, True, 0.25),       # pulls it: the carriage travels on, as without slack
])
def test_free_carriage_cable_spring_is_slack_behind_its_attach_point(registry, run_station, load, slack, x_end):
    st = load_station(ROOT / f"stations/sim-exp2-actual-{load}.yaml", registry,
                      [f"devices.testbed.F_load_slack={str(slack).lower()}"])
    result, assembly, out = run_station(st, duration=20.0)
    assert result.exit_code == 0
    run = load_run(out)
    x, v = run.signal("x"), run.signal("v")
    if slack and x_end == 0.0:
        assert np.all(x >= 0.0) and x[-1] == 0.0 and np.all(v[run.t > 1.0] == 0.0)
    elif slack:
        assert x[-1] > x_end
        st2 = load_station(ROOT / f"stations/sim-exp2-actual-{load}.yaml", registry,
                           ["devices.testbed.F_load_slack=false"])
        _, _, out2 = run_station(st2, duration=20.0)
        assert np.array_equal(load_run(out2).signal("x"), x)  # never behind its attach point: slack changes nothing
    else:
        assert x[-1] < x_end

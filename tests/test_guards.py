"""Limits and the divergence guard: clamps, rate limits, faults, and runs of the sim station."""
from __future__ import annotations

import math
import random

import fakes
import pytest
from conftest import FAKE_STATION, ROOT
from test_dynamics import make

from hilsplc.blocks.guards import DivergenceGuard, Limit
from hilsplc.contract.clock import VirtualClock
from hilsplc.errors import FaultError, StationError
from hilsplc.scan.executive import EXIT_FAULT, EXIT_OK
from hilsplc.station.assembly import build
from hilsplc.station.spec import load_station

HILS = ROOT / "stations/sim-exp1-hils.yaml"


def feed(blk, img, port, values, period, out=None):
    """Run the block on ``values`` at the executive's scan times; return the outputs (or None)."""
    got = []
    for k, x in enumerate(values):
        img[port] = x
        blk.update(round(k * period, 9))
        if out is not None:
            got.append(img[out])
    return got


# ---- hils.limit -------------------------------------------------------------------------------

def test_clamp_to_bounds():
    blk, img, ix = make(Limit, signal="v", unit="m/s", min=-0.05, max="50 mm/s")
    assert set(ix) == {"v", "v_lim"}
    got = feed(blk, img, ix["v"], [0.01, 0.06, -0.07, 0.05, -0.05], 0.1, ix["v_lim"])
    assert got == [0.01, 0.05, -0.05, 0.05, -0.05]


def test_rate_limit_at_1_s():
    # 0.02 m/s per s at a 1 s period: a step of 0.02 per scan from the initial 0
    blk, img, ix = make(Limit, period=1.0, signal="v", unit="m/s", rate=0.02, initial=0.0, output="v_cmd")
    got = feed(blk, img, ix["v"], [0.1] * 7, 1.0, ix["v_cmd"])
    assert got == pytest.approx([0.02, 0.04, 0.06, 0.08, 0.1, 0.1, 0.1], abs=1e-15)
    # and down again
    got = feed(blk, img, ix["v"], [-0.01] * 3, 1.0, ix["v_cmd"])
    assert got == pytest.approx([0.08, 0.06, 0.04], abs=1e-15)


def test_rate_limit_at_1_ms_reaches_the_same_value_per_second():
    blk, img, ix = make(Limit, period=0.001, signal="v", unit="m/s", rate=0.02, initial=0.0)
    got = feed(blk, img, ix["v"], [0.1] * 2000, 0.001, ix["v_lim"])
    assert got[0] == pytest.approx(2e-5, abs=1e-15)
    assert got[999] == pytest.approx(0.02, abs=1e-12)  # after 1 s: 0.02, as at a 1 s period
    assert got[1999] == pytest.approx(0.04, abs=1e-12)


def test_rate_and_bounds_together_and_no_initial():
    # without initial the first scan is not rate-limited (only bounded)
    blk, img, ix = make(Limit, period=0.1, signal="F", unit="N", max=10, rate=20)
    got = feed(blk, img, ix["F"], [30.0, -30.0, 5.0, 7.0], 0.1, ix["F_lim"])
    assert got == pytest.approx([10.0, 8.0, 6.0, 7.0])  # 2 N per scan


def test_fault_above_max_names_signal_value_bound_and_time():
    blk, img, ix = make(Limit, period=0.001, signal="v", unit="m/s", max=0.05, action="fault")
    assert set(ix) == {"v"}  # a fault-action limit writes nothing
    with pytest.raises(FaultError) as info:
        feed(blk, img, ix["v"], [0.0, 0.04, 0.0501], 0.001)
    err = info.value
    assert err.component == "blocks.b"
    assert err.reason == "v = 0.0501 m/s above max 0.05 m/s at t = 0.002 s"


def test_fault_below_min():
    blk, img, ix = make(Limit, signal="x", unit="m", min="-10 mm", action="fault")
    with pytest.raises(FaultError, match=r"x = -0.011 m below min -0.01 m at t = 0.1 s"):
        feed(blk, img, ix["x"], [0.0, -0.011], 0.1)


def test_fault_on_rate():
    # 1 m/s per s at 0.1 s: 0.1 per scan allowed; 0.1 exactly passes, 0.25 faults
    blk, img, ix = make(Limit, signal="v", unit="m/s", rate=1.0, action="fault")
    feed(blk, img, ix["v"], [0.0, 0.1, 0.2, 0.3], 0.1)
    with pytest.raises(FaultError) as info:
        img[ix["v"]] = 0.55
        blk.update(0.4)
    assert "v changed by +0.25 m/s in one scan (+2.5 m/s/s), beyond rate 1 m/s/s, at t = 0.4 s" in info.value.reason
    # exactly at the limit, up to rounding (0.8 - 0.7 = 0.10000000000000009 > 1 * 0.1): no fault
    blk, img, ix = make(Limit, signal="v", unit="m/s", rate=1.0, action="fault")
    feed(blk, img, ix["v"], [0.7, 0.8, 0.9], 0.1)


def test_not_finite_faults_in_both_actions():
    for action in ("clamp", "fault"):
        blk, img, ix = make(Limit, signal="v", unit="m/s", max=1.0, action=action)
        img[ix["v"]] = math.nan
        with pytest.raises(FaultError, match="v is not finite"):
            blk.update(0.3)


@pytest.mark.parametrize("block, key, message", [
    ("{type: hils.limit, signal: v, unit: m/s}", "blocks.b", "needs min, max or rate"),
    ("{type: hils.limit, signal: v, unit: m/s, min: 2, max: 1}", "blocks.b.min", "above max"),
    ("{type: hils.limit, signal: v, unit: m/s, max: 3 N}", "blocks.b.max", "cannot convert"),
    ("{type: hils.limit, signal: v, unit: m/s, max: [1]}", "blocks.b.max", "expected a number"),
    ("{type: hils.limit, signal: v, unit: furlong, max: 1}", "blocks.b.unit", "unknown unit"),
    ("{type: hils.limit, signal: v, unit: m/s, max: 1, rate: -1}", "blocks.b.rate", "greater than 0"),
    ("{type: hils.limit, signal: v, unit: m/s, max: 1, output: v}", "blocks.b.output", "another signal"),
    ("{type: hils.limit, signal: v, unit: m/s, max: 1, action: fault, output: w}", "blocks.b.output",
     "writes no output"),
    ("{type: hils.limit, signal: v, unit: m/s, max: 1, action: stop}", "blocks.b.action", "expected one of"),
    ("{type: hils.limit, unit: m/s, max: 1}", "blocks.b", "missing required parameter 'signal'"),
    ("{type: hils.divergence_guard, max_abs: null, reversals: 0}", "blocks.b.reversals", "checks nothing"),
    ("{type: hils.divergence_guard, reversals: 4, window: 0.25 s}", "blocks.b.window", "can never see them"),
    ("{type: hils.divergence_guard, growth: 0.5}", "blocks.b.growth", "at least 1.0"),
    ("{type: hils.divergence_guard, amplitude: 0}", "blocks.b.amplitude", "greater than 0"),
])
def test_bad_parameters_name_the_key(block_error, block, key, message):
    err = block_error(block)
    assert err.key == key and message in str(err), str(err)


def test_limit_unit_must_match_the_signal(station_from):
    text = FAKE_STATION + "  lim: {type: hils.limit, signal: y, unit: m/s, max: 1, action: fault}\n"
    with pytest.raises(StationError, match=r"signal 'y' is written by devices.sensor in \[m\] but read by "
                                           r"blocks.lim in \[m/s\]"):
        build(station_from(text), VirtualClock())


# ---- a fault from a guard ends a station run with exit 3 and safe outputs ----------------------

def test_limit_fault_ends_the_run_with_exit_3_and_safe_outputs(station_from, run_station):
    # fake.sensor writes y = t [m]; the limit faults at t = 0.4 s > 0.35 m
    text = FAKE_STATION + "  lim: {type: hils.limit, signal: y, unit: m, max: 0.35, action: fault}\n"
    result, assembly, out = run_station(station_from(text), duration=2.0)
    assert result.exit_code == EXIT_FAULT == 3 and result.ended == "fault"
    assert result.fault["component"] == "blocks.lim"
    assert result.fault["reason"] == "y = 0.4 m above max 0.35 m at t = 0.4 s"
    assert result.scans == 4
    actuator = assembly.devices[1]
    assert actuator.output == -1.0  # the safe value, not the last command
    for name in ("sensor", "actuator"):
        assert fakes.EVENTS.index((name, "safe")) < fakes.EVENTS.index((name, "close"))
    assert len((out / "scan.csv").read_text().splitlines()) == 1 + 4


def test_clamped_copy_drives_the_actuator(station_from, run_station):
    # the gain reads the clamped y_lim instead of y: u = 3 min(t, 0.35)
    text = FAKE_STATION.replace("gain: {type: fake.gain, k: 3}",
                                "lim: {type: hils.limit, signal: y, unit: m, max: 0.35}\n"
                                "  gain: {type: fake.gain, k: 3, signals: {y: y_lim}}")
    result, assembly, _ = run_station(station_from(text), duration=1.0)
    assert result.exit_code == EXIT_OK
    assert assembly.devices[1].commands == pytest.approx([3 * min(0.1 * k, 0.35) for k in range(10)])


# ---- hils.divergence_guard on hand-made signals ------------------------------------------------

def test_max_abs():
    blk, img, ix = make(DivergenceGuard, max_abs="100 mm/s")
    assert set(ix) == {"v"}
    feed(blk, img, ix["v"], [0.0, 0.05, -0.1], 0.1)
    with pytest.raises(FaultError) as info:
        feed(blk, img, ix["v"], [0.0, -0.1001], 0.1)
    assert info.value.reason == "|v| = 0.1001 m/s exceeds max_abs 0.1 m/s at t = 0.1 s (diverging)"
    assert info.value.component == "blocks.b"


def test_oscillation_by_hand_at_0_1_s():
    # 0, +-0.01 alternating: the direction is known at 0.1 s (up), reversals at 0.2, 0.3, 0.4, 0.5
    blk, img, ix = make(DivergenceGuard, amplitude=0.005, reversals=4, window=2.0)
    seq = [0.0, 0.01, -0.01, 0.01, -0.01, 0.01]
    feed(blk, img, ix["v"], seq[:5], 0.1)
    assert blk.reversal_count == 3
    with pytest.raises(FaultError) as info:
        img[ix["v"]] = seq[5]
        blk.update(0.5)
    assert info.value.reason == ("v oscillates: 4 reversals of at least 0.005 m/s within 0.3 s (window 2 s), "
                                 "last swing 0.02 m/s, at t = 0.5 s (v = 0.01 m/s)")


def test_oscillation_by_hand_at_1_s():
    # 1 s period: the direction is known at t = 1 (down), reversals at 2, 3, 4: 3 within 2 s
    blk, img, ix = make(DivergenceGuard, period=1.0, signal="v_c", reversals=3, window=2.0)
    feed(blk, img, ix["v_c"], [0.01, -0.01, 0.01, -0.01], 1.0)
    assert blk.reversal_count == 2
    img[ix["v_c"]] = 0.01
    with pytest.raises(FaultError, match=r"v_c oscillates: 3 reversals .* within 2 s .* at t = 4 s"):
        blk.update(4.0)


def test_reversals_too_far_apart_do_not_fault():
    # a reversal every 1 s: 4 of them span 3 s > window 2 s
    blk, img, ix = make(DivergenceGuard, period=0.5, reversals=4, window=2.0)
    seq = [0.0, 0.0, 0.01, 0.01] * 10
    feed(blk, img, ix["v"], seq, 0.5)
    assert blk.reversal_count == 18  # the first rise only sets the direction


def test_sine_is_seen_at_the_same_time_at_1_ms_and_0_1_s():
    # 1 Hz, 0.01 m/s: with a hysteresis of 0.005 m/s the reversals are where sin(2 pi t) = +-0.5 after a
    # peak: t = 5/12, 11/12, 17/12, 23/12 s; the fourth is 1.5 s after the first, within 2 s -> fault
    times = {}
    for period in (0.001, 0.1):
        blk, img, ix = make(DivergenceGuard, period=period, amplitude=0.005, reversals=4, window=2.0)
        with pytest.raises(FaultError, match="oscillates"):
            for k in range(int(5 / period)):
                t = round(k * period, 9)
                img[ix["v"]] = 0.01 * math.sin(2 * math.pi * t)
                blk.update(t)
        times[period] = t
    assert times[0.001] == pytest.approx(23 / 12, abs=0.001)
    assert 23 / 12 <= times[0.1] <= 23 / 12 + 0.1


def test_noise_below_the_amplitude_never_counts():
    rnd = random.Random(3)
    for period in (0.001, 1.0):
        blk, img, ix = make(DivergenceGuard, period=period, amplitude=0.005, reversals=2, window=2.0)
        feed(blk, img, ix["v"], [0.0156 + rnd.uniform(-0.002, 0.002) for _ in range(5000)], period)
        assert blk.reversal_count == 0


def test_growth_tolerates_a_decaying_oscillation_and_catches_a_growing_one():
    decaying = [0.02 * (0.8 ** k) * (-1) ** k for k in range(12)]
    growing = [0.006 * (1.3 ** k) * (-1) ** k for k in range(12)]
    blk, img, ix = make(DivergenceGuard, reversals=4, growth=1.5, max_abs=None)
    feed(blk, img, ix["v"], decaying, 0.1)
    assert blk.reversal_count >= 4
    blk.reset()
    with pytest.raises(FaultError, match="swings grew from"):
        feed(blk, img, ix["v"], growing, 0.1)
    # without growth the decaying one faults as well
    blk, img, ix = make(DivergenceGuard, reversals=4)
    with pytest.raises(FaultError, match="oscillates"):
        feed(blk, img, ix["v"], decaying, 0.1)


def test_start_arms_the_guard():
    blk, img, ix = make(DivergenceGuard, start=1.0)
    feed(blk, img, ix["v"], [5.0] * 10, 0.1)  # t = 0 .. 0.9: not watched
    img[ix["v"]] = 5.0
    with pytest.raises(FaultError, match="exceeds max_abs"):
        blk.update(1.0)


def test_guard_faults_on_nan():
    blk, img, ix = make(DivergenceGuard)
    img[ix["v"]] = math.inf
    with pytest.raises(FaultError, match="v is not finite"):
        blk.update(0.0)


# ---- on the simulated HILS station ------------------------------------------------------------

def sim_run(registry, run_station, overrides, duration, guard="{type: hils.divergence_guard}"):
    st = load_station(HILS, registry, overrides=[f"blocks.guard={guard}", *overrides])
    return run_station(st, duration=duration)


def assert_sim_safe(assembly):
    bed = assembly.devices[0]
    assert bed.v_cmd == 0.0 and bed.omega_cmd == 0.0
    for dev in assembly.devices:
        if dev.TYPE in ("sim.carriage", "sim.wheel_motor"):
            assert dev.safe_applied


@pytest.mark.parametrize("period, reason", [
    ("0.1 s", "|v| = 0.44"),  # v jumps to 0.442 m/s at the second scan (t = 0.1 s)
    ("1 ms", "v oscillates: 4 reversals"),  # slower growth: the oscillation test sees it first
])
def test_guard_trips_on_the_paper_form(registry, run_station, period, reason):
    result, assembly, out = sim_run(registry, run_station, ["blocks.dynamics.form=paper", f"scan.period={period}"],
                                 duration=30.0)
    assert result.exit_code == EXIT_FAULT and result.fault["component"] == "blocks.guard"
    assert reason in result.fault["reason"]
    assert result.summary["duration"] < 1.0
    assert_sim_safe(assembly)


def test_oscillation_test_alone_trips_on_the_paper_form(registry, run_station):
    result, assembly, _ = sim_run(registry, run_station, ["blocks.dynamics.form=paper"], duration=30.0,
                               guard="{type: hils.divergence_guard, max_abs: null}")
    assert result.exit_code == EXIT_FAULT
    assert "v oscillates: 4 reversals" in result.fault["reason"]
    assert result.scans < 10  # it alternates every scan from the start
    assert_sim_safe(assembly)


@pytest.mark.parametrize("period, duration", [("0.1 s", 60.0), ("1 ms", 10.0)])
def test_guard_does_not_trip_on_the_stock_station(registry, run_station, period, duration):
    result, assembly, _ = sim_run(registry, run_station, [f"scan.period={period}"], duration=duration,
                               guard="{type: hils.divergence_guard, amplitude: 1 mm/s, reversals: 2}")
    assert result.exit_code == EXIT_OK, result.reason
    guard = assembly.blocks[-1]
    assert guard.name == "guard" and guard.reversal_count == 0


def test_per_scan_cost():
    from test_profiles import assert_cheap
    blk, img, ix = make(Limit, signal="v", unit="m/s", min=-1, max=1, rate=1.0)
    i = ix["v"]
    upd = blk.update

    def limit_step(k):
        img[i] = 0.5 if k & 1 else -0.5
        upd(k * 0.1)
    assert_cheap(limit_step)
    # the guard at its most expensive: a reversal every scan, spread too thin to fault
    blk, img, ix = make(DivergenceGuard, period=0.1, window=0.1, reversals=2, max_abs=None)
    i = ix["v"]
    upd = blk.update

    clock = [0.0]

    def guard_step(k):
        clock[0] += 1.0  # scan times only go forward
        img[i] = 0.01 if k & 1 else -0.01
        upd(clock[0])
    assert_cheap(guard_step)
    assert blk.reversal_count > 20000


def test_station_lines_of_the_doc_run_on_the_sim_station(registry, run_station):
    # every ```yaml line of docs/blocks-signals.md, added to sim-exp1-hils (its `command` replaced)
    import re

    text = (ROOT / "docs/blocks-signals.md").read_text()
    lines = [ln.strip() for block in re.findall(r"```yaml\n(.*?)```", text, re.S) for ln in block.splitlines()
             if ln.strip() and not ln.strip().startswith("#")]
    assert len(lines) == 8
    overrides = ["devices.z_scale.signals={x: z}"]
    for ln in lines:
        name, _, value = ln.partition(":")
        overrides.append(f"blocks.{name.strip()}={value.strip()}")
    st = load_station(HILS, registry, overrides=overrides)
    types = {b.type.name for b in st.blocks}
    assert {"hils.wheel_profile", "hils.carriage_profile", "hils.slip", "hils.sinkage", "hils.drawbar_pull",
            "hils.limit", "hils.divergence_guard"} <= types
    result, _, _ = run_station(st, duration=5.0, record=False)
    assert result.exit_code == EXIT_OK, result.reason

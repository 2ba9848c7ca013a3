"""Wheel and carriage command profiles, against values computed by hand, at 1 ms, 0.1 s and 1 s periods."""
from __future__ import annotations

import math

import pytest
from test_dynamics import make

from hilsplc.blocks.profiles import CarriageProfile, WheelProfile

DEG = math.pi / 180.0


def sample(blk, img, ix, port, period, t_end):
    """Run the block at the scan times the executive uses; return {t: value}."""
    out = {}
    n = int(round(t_end / period)) + 1
    for k in range(n):
        t = round(k * period, 9)
        blk.update(t)
        out[t] = img[ix[port]]
    return out


def test_wheel_profile_by_hand_at_1_s():
    # delay 0.5 s, ramp 2 s to 10 deg/s (5 deg/s per s), hold, brake at 4.5 s over 1 s (10 deg/s per s)
    blk, img, ix = make(WheelProfile, period=1.0, omega="10 deg/s", delay=0.5, ramp=2.0, brake=4.5, brake_ramp=1.0)
    got = sample(blk, img, ix, "omega_cmd", 1.0, 7.0)
    expected_deg = {0.0: 0.0, 1.0: 2.5, 2.0: 7.5, 3.0: 10.0, 4.0: 10.0, 5.0: 5.0, 6.0: 0.0, 7.0: 0.0}
    for t, w in expected_deg.items():
        assert got[t] == pytest.approx(w * DEG, abs=1e-12), t


def test_wheel_profile_by_hand_at_1_ms():
    blk, img, ix = make(WheelProfile, period=0.001, omega="10 deg/s", delay=0.5, ramp=2.0, brake=4.5, brake_ramp=1.0)
    got = sample(blk, img, ix, "omega_cmd", 0.001, 6.0)
    assert len(got) == 6001
    expected_deg = {0.0: 0.0, 0.499: 0.0, 0.5: 0.0, 0.501: 0.005, 1.5: 5.0, 2.499: 9.995, 2.5: 10.0,
                    4.499: 10.0, 4.5: 10.0, 4.501: 9.99, 5.0: 5.0, 5.499: 0.01, 5.5: 0.0, 6.0: 0.0}
    for t, w in expected_deg.items():
        assert got[t] == pytest.approx(w * DEG, abs=1e-9), t
    # the profile is the same function of time whatever the period: compare with the 1 s run
    coarse, img2, ix2 = make(WheelProfile, period=1.0, omega="10 deg/s", delay=0.5, ramp=2.0, brake=4.5,
                             brake_ramp=1.0)
    for t, w in sample(coarse, img2, ix2, "omega_cmd", 1.0, 6.0).items():
        assert got[t] == pytest.approx(w, abs=1e-12)


def test_rate_instead_of_ramp_time():
    # 4 deg/s per s to 10 deg/s: 2.5 s ramp; brake_rate 20 deg/s per s: 0.5 s down
    blk, img, ix = make(WheelProfile, omega=10, rate=4, brake=5.0, brake_rate=20)
    for t, w in [(0.0, 0.0), (1.0, 4.0), (2.5, 10.0), (4.9, 10.0), (5.0, 10.0), (5.25, 5.0), (5.5, 0.0)]:
        blk.update(t)
        assert img[ix["omega_cmd"]] == pytest.approx(w * DEG, abs=1e-12), t


def test_step_profile_matches_wheel_command():
    blk, img, ix = make(WheelProfile, omega=10, delay=1.0, brake=3.0)
    for t, w in [(0.0, 0.0), (0.9, 0.0), (1.0, 10.0), (2.9, 10.0), (3.0, 0.0), (9.0, 0.0)]:
        blk.update(t)
        assert img[ix["omega_cmd"]] == pytest.approx(w * DEG), t


def test_braking_during_the_start_ramp_goes_down_from_where_it_was():
    # ramp 0 -> 10 over 4 s, brake at 2 s (at 5 deg/s); brake_ramp 1 s is from full omega: 0.5 s from 5
    blk, img, ix = make(WheelProfile, omega=10, ramp=4.0, brake=2.0, brake_ramp=1.0)
    for t, w in [(1.0, 2.5), (1.999, 4.9975), (2.0, 5.0), (2.25, 2.5), (2.5, 0.0), (3.0, 0.0), (4.0, 0.0)]:
        blk.update(t)
        assert img[ix["omega_cmd"]] == pytest.approx(w * DEG, abs=1e-12), t


def test_negative_omega_reverses():
    blk, img, ix = make(WheelProfile, omega=-10, ramp=2.0, brake=3.0, brake_rate=10)
    for t, w in [(1.0, -5.0), (2.0, -10.0), (3.5, -5.0), (4.0, 0.0)]:
        blk.update(t)
        assert img[ix["omega_cmd"]] == pytest.approx(w * DEG, abs=1e-12), t


def test_carriage_profile_by_hand():
    # 10 mm/s after a 1 s delay, ramp at 5 mm/s^2 (2 s), brake at 10 s over 4 s
    blk, img, ix = make(CarriageProfile, period=0.1, v="10 mm/s", delay=1, rate="5 mm/s^2", brake=10,
                        brake_ramp=4)
    assert set(ix) == {"v_cmd"}
    for t, v in [(0.5, 0.0), (1.0, 0.0), (2.0, 0.005), (3.0, 0.01), (9.9, 0.01), (11.0, 0.0075), (14.0, 0.0)]:
        blk.update(t)
        assert img[ix["v_cmd"]] == pytest.approx(v, abs=1e-12), t


def test_reset_writes_zero():
    blk, img, ix = make(CarriageProfile, v=0.01)
    img[ix["v_cmd"]] = 3.0
    blk.reset()
    assert img[ix["v_cmd"]] == 0.0


@pytest.mark.parametrize("extra, key, message", [
    ("ramp: 2, rate: 3", "blocks.b.rate", "ramp or rate"),
    ("brake: 5, brake_ramp: 1, brake_rate: 3", "blocks.b.brake_rate", "brake_ramp or brake_rate"),
    ("delay: 5, brake: 2", "blocks.b.brake", "before delay"),
    ("ramp: -1", "blocks.b.ramp", "at least 0"),
    ("rate: 0", "blocks.b.rate", "greater than 0"),
    ("delay: 3 N", "blocks.b.delay", "cannot convert"),
])
def test_bad_parameters_name_the_key(block_error, extra, key, message):
    err = block_error(f"{{type: hils.wheel_profile, omega: 10, {extra}}}")
    assert err.key == key and message in str(err), str(err)


def test_open_loop_sim_station(station_from, run_station):
    # the carriage's command port is v_cmd: the carriage profile wires to it without a signals: entry
    st = station_from("""
        station: {name: open-loop}
        scan: {period: 0.05}
        devices:
          testbed: {type: sim.testbed}
          wheel: {type: sim.wheel_motor}
          carriage: {type: sim.carriage, mode: servo}
        blocks:
          wheel_cmd: {type: hils.wheel_profile, omega: 10 deg/s, ramp: 1 s, brake: 4 s, brake_ramp: 0.5 s}
          carriage_cmd: {type: hils.carriage_profile, v: 15 mm/s, ramp: 1 s, brake: 4 s, brake_ramp: 0.5 s}
    """)
    result, assembly, out = run_station(st, duration=6.0)
    assert result.exit_code == 0
    rows = (out / "scan.csv").read_text().splitlines()
    head = rows[0].split(",")
    data = {round(float(r.split(",")[0]), 6): [float(x) for x in r.split(",")] for r in rows[1:]}
    assert data[2.0][head.index("v_cmd[m/s]")] == pytest.approx(0.015)
    assert data[2.0][head.index("omega_cmd[rad/s]")] == pytest.approx(10 * DEG)
    assert data[4.25][head.index("v_cmd[m/s]")] == pytest.approx(0.0075)
    # the simulated carriage follows (servo lag 0.05 s): moving during the hold, stopped at the end
    assert data[3.0][head.index("v_c[m/s]")] == pytest.approx(0.015, rel=0.05)
    assert abs(data[5.95][head.index("v_c[m/s]")]) < 1e-4


# ---- per-scan cost: no allocation that survives a scan ------------------------------------------
# (the time per scan, against the 5 us budget, is measured by bench/blocks.py for every block)

def assert_cheap(step, n=20000):
    """``step(k)`` runs one scan. Memory must not grow over n scans."""
    import tracemalloc

    for k in range(100):
        step(k)
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for k in range(100, 100 + n):
            step(k)
        grown = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert grown < 2000, f"memory grew by {grown} bytes over {n} scans"


@pytest.mark.parametrize("cls, params", [
    (WheelProfile, dict(omega=10, ramp=100.0, brake=200.0, brake_ramp=50.0)),
    (CarriageProfile, dict(v=0.01, delay=1.0, rate=0.0001, brake=150.0, brake_rate=0.001)),
])
def test_per_scan_cost(cls, params):
    blk, img, ix = make(cls, period=0.01, **params)
    upd = blk.update
    assert_cheap(lambda k: upd(k * 0.01))

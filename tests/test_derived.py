"""Derived signals: slip definitions and their edge cases, tared sinkage and drawbar pull."""
from __future__ import annotations

import math

import pytest
from conftest import ROOT
from test_dynamics import make

from hilsplc.blocks.derived import DrawbarPull, Sinkage, Slip
from hilsplc.station.spec import load_station

W10 = math.radians(10.0)  # 10 deg/s in rad/s; r omega = 0.017453292519943295 m/s with r = 0.1 m


def slip_of(definition, v, omega, r=0.1, period=0.1, **extra):
    blk, img, ix = make(Slip, period=period, r=r, definition=definition, **extra)
    img[ix[extra.get("velocity", "v")]] = v
    img[ix[extra.get("omega", "omega")]] = omega
    blk.update(0.0)
    return img[ix["slip"]]


@pytest.mark.parametrize("period", [0.001, 0.1, 1.0])
def test_paper_steady_state_by_hand(period):
    # r omega = 0.0174533 m/s, v = 0.0156 m/s: driving (0.0174533 - 0.0156) / 0.0174533 = 0.1061858
    assert slip_of("driving", 0.0156, W10, period=period) == pytest.approx(0.10618583959591582, abs=1e-12)
    assert slip_of("unified", 0.0156, W10, period=period) == pytest.approx(0.10618583959591582, abs=1e-12)
    # braking formula on the same numbers: 0.0018533 / 0.0156 = 0.1188008
    assert slip_of("braking", 0.0156, W10, period=period) == pytest.approx(0.11880080256046771, abs=1e-12)


@pytest.mark.parametrize("definition, v, omega, expected", [
    ("unified", 0.02, 0.1, -0.5),    # r omega = 0.01 < v: braking (0.01 - 0.02) / 0.02
    ("braking", 0.02, 0.1, -0.5),
    ("unified", 0.01, 0.2, 0.5),     # r omega = 0.02 >= v: driving (0.02 - 0.01) / 0.02
    ("driving", 0.01, 0.2, 0.5),
    ("unified", 0.01, 0.1, 0.0),     # r omega = v: no slip, both formulas agree
    ("driving", -0.01, -0.2, 0.5),   # reversing: the same formula
    ("unified", -0.02, -0.1, -0.5),  # reversing and skidding: |r omega| < |v| -> braking
])
def test_definitions_by_hand(definition, v, omega, expected):
    assert slip_of(definition, v, omega) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("definition", ["driving", "braking", "unified"])
def test_at_rest_slip_is_zero(definition):
    assert slip_of(definition, 0.0, 0.0) == 0.0


@pytest.mark.parametrize("definition, v, omega, expected", [
    ("driving", 0.01, 0.0, -1.0),    # wheel locked, carriage moving: -100 clamped to -1
    ("unified", 0.01, 0.0, -1.0),    # -> braking, (0 - 0.01) / 0.01
    ("braking", 0.01, 0.0, -1.0),
    ("driving", 0.0, W10, 1.0),      # spinning in place: full slip
    ("unified", 0.0, W10, 1.0),
    ("braking", 0.0, W10, 1.0),      # 0.01745 / 1e-4 = 174.5 clamped to 1
    ("unified", 0.01, -0.1, 1.0),    # wheel and carriage opposite: (-0.01 - 0.01) / -0.01 = 2, clamped
    ("unified", 5e-5, 0.0, -0.5),    # below v_eps = 1e-4: (0 - 5e-5) / 1e-4, continuous near rest
    ("driving", -5e-5, 0.0, 0.5),    # denominator 0 -> +v_eps: (0 + 5e-5) / 1e-4
    ("braking", -5e-5, 0.0, -0.5),   # denominator -5e-5 -> -v_eps: (0 + 5e-5) / -1e-4
])
def test_small_denominators_and_clamp(definition, v, omega, expected):
    assert slip_of(definition, v, omega) == pytest.approx(expected, abs=1e-12)


def test_noise_at_rest_gives_a_small_slip():
    # sensor noise of 1e-7 m/s on a stopped carriage must not read as full slip
    assert abs(slip_of("unified", 1e-7, 0.0)) <= 1e-3
    assert slip_of("unified", 1e-7, 0.0, v_eps=1e-6) == pytest.approx(-0.1)


def test_velocity_signal_is_a_param():
    blk, img, ix = make(Slip, velocity="v_c")
    assert set(ix) == {"v_c", "omega", "slip"}
    assert slip_of("driving", 0.01, 0.2, velocity="v_c") == pytest.approx(0.5)


@pytest.mark.parametrize("period", [0.001, 1.0])
def test_sinkage_tare_is_the_mean_of_the_first_scans(period):
    blk, img, ix = make(Sinkage, period=period, tare_scans=3)
    raw = [0.020, 0.021, 0.022, 0.030, 0.025]
    out = []
    for k, z in enumerate(raw):
        img[ix["z"]] = z
        blk.update(round(k * period, 9))
        out.append(img[ix["sinkage"]])
    # tare = (0.020 + 0.021 + 0.022) / 3 = 0.021; output 0 while taring, scan 3 already tared
    assert out == pytest.approx([0.0, 0.0, 0.001, 0.009, 0.004], abs=1e-15)
    assert blk.tare_value == pytest.approx(0.021)


def test_sinkage_sign_and_given_tare():
    # a vertical scale that counts up: sinkage = -(z - z_surface)
    blk, img, ix = make(Sinkage, input="z_raw", tare="100 mm", sign=-1)
    assert set(ix) == {"z_raw", "sinkage"}
    for z, expected in [(0.100, 0.0), (0.090, 0.010), (0.0765, 0.0235)]:
        img[ix["z_raw"]] = z
        blk.update(0.0)
        assert img[ix["sinkage"]] == pytest.approx(expected, abs=1e-15)


def test_tare_restarts_on_reset():
    blk, img, ix = make(DrawbarPull, tare_scans=2)
    for f in (1.0, 3.0, 5.0):
        img[ix["F_hat"]] = f
        blk.update(0.0)
    assert img[ix["DP"]] == pytest.approx(3.0)  # tare 2
    blk.reset()
    assert img[ix["DP"]] == 0.0 and math.isnan(blk.tare_value)
    for f in (10.0, 10.0, 12.5):
        img[ix["F_hat"]] = f
        blk.update(0.0)
    assert img[ix["DP"]] == pytest.approx(2.5)  # tare 10


def test_drawbar_pull_by_hand():
    # an untared force sensor with an offset of -0.4 N and a given tare
    blk, img, ix = make(DrawbarPull, input="F_raw", tare=-0.4)
    img[ix["F_raw"]] = 3.93
    blk.update(0.0)
    assert img[ix["DP"]] == pytest.approx(4.33)
    blk, img, ix = make(DrawbarPull, input="F_raw", tare_scans=1, sign=-1)
    for f, expected in [(-0.4, 0.0), (3.93, -4.33)]:
        img[ix["F_raw"]] = f
        blk.update(0.0)
        assert img[ix["DP"]] == pytest.approx(expected)


@pytest.mark.parametrize("block, key, message", [
    ("{type: hils.slip, definition: drive}", "blocks.b.definition", "did you mean 'driving'"),
    ("{type: hils.slip, r: 0}", "blocks.b.r", "greater than 0"),
    ("{type: hils.slip, velocity: omega}", "blocks.b.omega", "different signals"),
    ("{type: hils.slip, velocity: 'v c'}", "blocks.b.velocity", "signal name"),
    ("{type: hils.sinkage, tare_scans: 0}", "blocks.b.tare_scans", "at least 1"),
    ("{type: hils.sinkage, sign: 2}", "blocks.b.sign", "expected one of"),
    ("{type: hils.sinkage, input: sinkage}", "blocks.b.input", "the output"),
    ("{type: hils.drawbar_pull, tare: 3 m}", "blocks.b.tare", "cannot convert"),
])
def test_bad_parameters_name_the_key(block_error, block, key, message):
    err = block_error(block)
    assert err.key == key and message in str(err), str(err)


def test_on_the_sim_station(registry, run_station):
    # HILS station: slip from the measured carriage velocity v_c; sinkage from a raw scale signal z
    st = load_station(ROOT / "stations/sim-exp1-hils.yaml", registry, overrides=[
        "devices.z_scale.signals={x: z}",
        "blocks.slip={type: hils.slip, velocity: v_c, definition: driving}",
        "blocks.sink={type: hils.sinkage, tare: 0}",
        "blocks.dp={type: hils.drawbar_pull, tare_scans: 1}",
    ])
    result, assembly, out = run_station(st, duration=20.0)
    assert result.exit_code == 0
    rows = (out / "scan.csv").read_text().splitlines()
    head = rows[0].split(",")
    last = [float(x) for x in rows[-1].split(",")]
    col = {h.split("[")[0]: i for i, h in enumerate(head)}
    # steady state: v ~ 1.556e-2 m/s against r omega = 1.745e-2 m/s -> s ~ 0.11 (physics.md section 3)
    assert last[col["slip"]] == pytest.approx(1 - last[col["v_c"]] / (0.1 * last[col["omega"]]), abs=1e-12)
    assert 0.09 < last[col["slip"]] < 0.13
    assert last[col["sinkage"]] == last[col["z"]] > 0.02
    first = [float(x) for x in rows[1].split(",")]
    assert first[col["DP"]] == 0.0
    assert last[col["DP"]] == pytest.approx(last[col["F_hat"]] - first[col["F_hat"]])


@pytest.mark.parametrize("cls, params, inputs", [
    (Slip, dict(), {"v": 0.0156, "omega": W10}),
    (Sinkage, dict(tare_scans=5000), {"z": 0.02}),
    (DrawbarPull, dict(tare=1.0), {"F_hat": 4.0}),
])
def test_per_scan_cost(cls, params, inputs):
    from test_profiles import assert_cheap
    blk, img, ix = make(cls, **params)
    for name, value in inputs.items():
        img[ix[name]] = value
    upd = blk.update
    assert_cheap(lambda k: upd(k * 0.1))

"""The emulated rig's physics in-process, deterministic: the soil force and sinkage for given v and omega,
their lags, and what the coupling puts on the sensor and the scales."""
from __future__ import annotations

import math
import sys
from types import SimpleNamespace

import pytest
import serial

from hilsplc.sim import testbed
from hilsplc.sim.soil import slip_ratio
from hilsplc_leptrino.emulator import LeptrinoEmulator
from hilsplc_rig_emulator import Coupling, DriveScaling, RigParams, SoilPhysics
from hilsplc_rig_emulator.physics import PHYSICS_PARAMS
from hilsplc_rig_emulator.rig import from_master
from hilsplc_serial_scale.emulator import ScaleEmulator

OMEGA = math.radians(10.0)
PARAMS = RigParams.from_mapping({})


def settle(ph: SoilPhysics, v: float, omega: float, seconds: float, dt: float = 0.001) -> None:
    for _ in range(int(round(seconds / dt))):
        ph.step(dt, v, omega)


def test_the_defaults_are_the_simulated_testbeds():
    declared = {p.name: p.default for p in testbed.Testbed.PARAMS}
    assert {name: getattr(PARAMS, name) for name in PHYSICS_PARAMS} == {
        name: tuple(declared[name]) if name == "kappa" else declared[name] for name in PHYSICS_PARAMS}
    with pytest.raises(ValueError, match=r"unknown physics parameter\(s\) \['F_load'\]"):
        RigParams.from_mapping({"F_load": 1.0})


@pytest.mark.parametrize("v, omega", [(0.0156, OMEGA), (0.005, OMEGA), (0.0, OMEGA), (0.02, OMEGA),
                                      (0.03, OMEGA), (-0.0156, -OMEGA), (0.01, 0.0)])
def test_the_force_and_the_sinkage_settle_on_the_soil_model(v, omega):
    ph = SoilPhysics(PARAMS)
    settle(ph, v, omega, 20 * PARAMS.tau_sinkage)
    s = slip_ratio(v, PARAMS.r * omega)
    sign = -1.0 if v + PARAMS.r * omega < 0 else 1.0
    assert ph.s == pytest.approx(s, abs=1e-12)
    assert ph.dp == pytest.approx(sign * ph.curve.drawbar_pull(s), abs=1e-12)
    assert ph.f_meas == pytest.approx(ph.dp, abs=1e-6)
    assert ph.h == pytest.approx(ph.curve.sinkage(s), abs=1e-9)


def test_the_steady_hils_slip_gives_the_papers_drawbar_pull():
    # Experiment 1: in steady HILS the drawbar pull balances F_D = 4.33 N, near s = 0.11 (sim-exp1-hils.yaml)
    ph = SoilPhysics(PARAMS)
    s = ph.curve.slip_at(4.33)
    v = PARAMS.r * OMEGA * (1.0 - s)
    settle(ph, v, OMEGA, 1.0)
    assert 0.10 < s < 0.12 and ph.f_meas == pytest.approx(4.33, abs=1e-3)


def test_the_measured_force_and_the_sinkage_lag_the_soil():
    ph = SoilPhysics(PARAMS)
    h0 = ph.h
    assert h0 == ph.curve.sinkage(0.0)
    v = 0.0156
    ph.step(PARAMS.force_lag, v, OMEGA)                  # one step of one force lag from rest
    assert ph.f_meas == pytest.approx(ph.dp * (1.0 - math.exp(-1.0)), rel=1e-12)
    h_ss = ph.curve.sinkage(ph.s)
    assert ph.h == pytest.approx(h0 + (h_ss - h0) * (1.0 - math.exp(-PARAMS.force_lag / PARAMS.tau_sinkage)))
    no_lag = SoilPhysics(RigParams.from_mapping({"force_lag": 0.0}))
    no_lag.step(0.001, v, OMEGA)
    assert no_lag.f_meas == no_lag.dp


def test_at_rest_there_is_no_force_and_the_sinkage_holds():
    ph = SoilPhysics(PARAMS)
    settle(ph, 0.01, OMEGA, 3.0)
    h = ph.h
    settle(ph, 0.0, 0.0, 1.0)
    assert ph.dp == 0.0 and ph.s == 0.0 and abs(ph.f_meas) < 1e-6 and ph.h == h


def test_a_heavier_load_is_another_soil():
    heavy = SoilPhysics(RigParams.from_mapping({"W": 80.0}))
    light = SoilPhysics(PARAMS)
    assert heavy.curve.sinkage(0.1) > light.curve.sinkage(0.1)
    assert heavy.curve.slip_at(4.33) < light.curve.slip_at(4.33)


def test_the_frames_are_told_apart_by_who_sends_them():
    master = [0x000, 0x080, 0x202, 0x203, 0x302, 0x402, 0x502, 0x602, 0x603, 0x77F]
    drives = [0x082, 0x182, 0x183, 0x282, 0x283, 0x382, 0x482, 0x582, 0x583, 0x702, 0x703]
    assert all(from_master(i) for i in master) and not any(from_master(i) for i in drives)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a pty")
def test_the_coupling_feeds_the_sensor_and_the_scales_from_the_drives():
    scaling = DriveScaling()
    v, omega = 0.0156, OMEGA
    wheel = SimpleNamespace(velocity=omega / scaling.radians_per_count, position=0.0)
    carriage = SimpleNamespace(velocity=v / scaling.metres_per_count, position=0.0)
    ph = SoilPhysics(PARAMS)
    with LeptrinoEmulator() as sensor, ScaleEmulator() as x_scale, ScaleEmulator() as z_scale:
        coupling = Coupling(ph, scaling, wheel, carriage, sensor, x_scale, z_scale)
        for _ in range(500):
            carriage.position += carriage.velocity * 0.001
            coupling.step(0.001)
        assert ph.v == pytest.approx(v) and ph.omega == pytest.approx(omega)
        assert coupling.x == pytest.approx(v * 0.5)
        fx, fy, fz = sensor.forces[:3]
        rated = sensor.rated
        assert fx == pytest.approx(ph.f_meas, abs=rated[0] / 1e4) and fx > 4.0
        assert fy == 0.0 and fz == pytest.approx(PARAMS.W, abs=rated[2] / 1e4)

        def reading(scale: ScaleEmulator) -> float:
            with serial.Serial(scale.port, timeout=2.0) as port:
                port.write(b"?\r")
                return float(port.read_until(b"\r").decode())
        assert reading(x_scale) == pytest.approx(coupling.x * 1000.0, abs=1e-3)   # mm, the scale's resolution
        assert reading(z_scale) == pytest.approx(ph.h * 1000.0, abs=1e-3)

"""rover.body's implicit form: the rover's transient follows its own mass. Against an independent integration
of the rover's equations on sim-rover-4wd-slope's ramp (2 ms RK4 steps, the statics and the terrain written
out here), the HILS station's velocity is within 2 %; it hardly depends on c_v, the form's one parameter; and
the paper's effective-mass form, a rover of M / (1 - d), is what made it depend on d."""
from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import ROOT

from hilsplc.analysis.runs import load_run
from hilsplc.blocks.rover_wheels import DEFAULT_W_GRID
from hilsplc.session import Session
from hilsplc.sim.loaded_soil import LoadedSoil, velocity_stiffness
from hilsplc.sim.soil import SoilParams, WheelGeometry

SLOPE = ROOT / "stations" / "sim-rover-4wd-slope.yaml"
G = 9.80665
M, H_CG, HALF = 24.4732, 0.1, 0.2   # the station's mass [kg], CG height [m], half wheelbase [m]
R, OMEGA, TAU_MOTOR = 0.10, math.radians(60.0), 0.05


def ground_slope(x: float) -> float:
    """The ramp [rad]: 0 up to 0.5 m, rising linearly to 20 deg at 2.5 m, 20 deg beyond."""
    return math.radians(20.0) * min(1.0, max(0.0, (x - 0.5) / 2.0))


K_RAMP = math.radians(20.0) / 2.0  # [rad/m]: the slope's rise along the ramp


def elevation(x: float) -> float:
    """The ground's height [m]: the integral of tan(slope), in closed form (-ln cos(k u) / k on the ramp)."""
    if x <= 0.5:
        return 0.0
    u = min(x, 2.5) - 0.5
    z = -math.log(math.cos(K_RAMP * u)) / K_RAMP
    return z + (math.tan(math.radians(20.0)) * (x - 2.5) if x > 2.5 else 0.0)


def reference(duration: float, dt: float = 2e-3) -> tuple[np.ndarray, np.ndarray]:
    """v(t) of the rover: M dv/dt = sum_i (DP_i cos d_i - W_i sin d_i) - M g sin(theta), the loads from the
    pitch-plane balance of two axles, each wheel's omega lagging its command, integrated by RK4."""
    soil = LoadedSoil(WheelGeometry(R, 0.10), SoilParams(), DEFAULT_W_GRID)

    def pitch(x: float) -> float:
        th = 0.0
        for _ in range(4):
            xf, xr = x + HALF * math.cos(th), x - HALF * math.cos(th)
            th = math.atan2(elevation(xf) - elevation(xr), xf - xr)
        return th

    def rates(t: float, x: float, v: float) -> tuple[float, float]:
        th = pitch(x)
        rw = R * OMEGA * (1.0 - math.exp(-t / TAU_MOTOR))
        xf, xr = x + HALF * math.cos(th), x - HALF * math.cos(th)
        d_f, d_r = ground_slope(xf) - th, ground_slope(xr) - th
        fn = M * G * math.cos(th)
        traction = 0.0
        w_f = w_r = fn / 4
        for _ in range(3):  # the loads depend on the traction through the CG height (load transfer)
            f_f = soil.at(v, rw, w_f)[1] * math.cos(d_f) - w_f * math.sin(d_f)
            f_r = soil.at(v, rw, w_r)[1] * math.cos(d_r) - w_r * math.sin(d_r)
            traction = 2 * (f_f + f_r)
            moment = -H_CG * traction  # sum W_i x_i = -h sum F_i: the rear carries more uphill
            w_f, w_r = fn / 4 + moment / (4 * HALF), fn / 4 - moment / (4 * HALF)
        return v * math.cos(th), (traction - M * G * math.sin(th)) / M

    n = int(round(duration / dt))
    ts, vs = np.empty(n + 1), np.empty(n + 1)
    x, v = 0.0, 1e-9
    ts[0], vs[0] = 0.0, v
    for k in range(n):
        t = k * dt
        k1 = rates(t, x, v)
        k2 = rates(t + dt / 2, x + dt / 2 * k1[0], v + dt / 2 * k1[1])
        k3 = rates(t + dt / 2, x + dt / 2 * k2[0], v + dt / 2 * k2[1])
        k4 = rates(t + dt, x + dt * k3[0], v + dt * k3[1])
        x += dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v += dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        ts[k + 1], vs[k + 1] = t + dt, v
    return ts, vs


@pytest.fixture(scope="module")
def ref():
    return reference(30.0)


def run(tmp_path, *sets):
    res = Session(SLOPE, overrides=list(sets)).executive(tmp_path, duration=30.0).run()
    assert res.exit_code == 0, res.summary
    return load_run(tmp_path)


def test_the_ramp_climb_follows_an_independent_integration_within_2_percent(ref, tmp_path):
    r = run(tmp_path / "hils")
    ts, vs = ref
    v_ref = np.interp(r.t, ts, vs)
    window = r.t >= 2.0  # after the start (the rig's servo and force lags, 0.05 s each)
    err = np.abs(r.signal("v") - v_ref)[window] / v_ref[window]
    assert err.max() < 0.02, f"largest relative difference {err.max():.3%} at t = {r.t[window][err.argmax()]:.1f} s"


def test_the_transient_hardly_depends_on_c_v(tmp_path):
    """c_v from 800 to 2000 N s/m (the station's 1000) moves v by at most 2.5 % of itself (the lag of the
    linearised step, dt c_v / c, against the ramp's rate of change), where the effective-mass form's d moves it
    by 30 % and more. Below c_max / 2 - M / dt (765 N s/m: the flat's 2020 N s/m) the step is unstable."""
    vs = {cv: run(tmp_path / f"c{cv}", f"blocks.body.c_v={cv}") for cv in (500, 800, 1000, 2000)}
    base = vs[1000].signal("v")
    for cv in (800, 2000):
        rel = np.abs(vs[cv].signal("v") - base)[vs[cv].t >= 2.0] / base[vs[cv].t >= 2.0]
        assert rel.max() < 0.025, (cv, rel.max())
    flat = (vs[500].t >= 1.0) & (vs[500].t < 5.0)  # on the flat, after the start: 500 N s/m oscillates
    assert np.abs(np.diff(vs[500].signal("v")[flat])).max() > 100 * np.abs(np.diff(base[flat])).max()
    em = {d: run(tmp_path / f"d{d}", "blocks.body.form=effective_mass", f"blocks.body.d={d}") for d in (0.95, 0.994)}
    at20 = {d: float(np.interp(20.0, r.t, r.signal("v"))) for d, r in em.items()}
    assert at20[0.994] > 1.3 * at20[0.95]  # 4,079 kg of virtual mass carry the rover up the ramp faster


def test_the_stations_c_v_is_the_soils_stiffness():
    geom, soil = WheelGeometry(0.1, 0.1), SoilParams()
    assert 4 * velocity_stiffness(geom, soil, 60.0, R * math.radians(10.0), 4.33)[1] == pytest.approx(8315, rel=1e-3)
    flat = 4 * velocity_stiffness(geom, soil, 60.0, R * OMEGA, 0.0)[1]
    steep = 4 * velocity_stiffness(geom, soil, 60.0, R * OMEGA, 60.0 * math.sin(math.radians(20.0)))[1]
    assert flat == pytest.approx(2020, rel=2e-3) and steep == pytest.approx(956, rel=2e-3)
    assert flat < 2 * (M / 0.1 + 1000)  # the slope station's c_v = 1000 N s/m is stable on the whole ramp
    assert 6 * velocity_stiffness(geom, soil, 60.0, R * math.radians(30.0), 0.0)[1] == pytest.approx(6060, rel=2e-3)

"""Rover-level HILS (docs/rover.md): rover.body and rover.virtual_wheels against the single-wheel testbed,
the soil model and statics."""
from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import ROOT, assert_names_key, param_error

from hilsplc.analysis.runs import load_run
from hilsplc.blocks.rover_body import G, RoverBody
from hilsplc.blocks.rover_wheels import VirtualWheels
from hilsplc.sim.loaded_soil import LoadedSoil, gradeability, soil_params
from hilsplc.sim.soil import SoilParams, WheelGeometry, make_soil_at, slip_curve
from hilsplc.station.spec import load_station
from hilsplc.testing import standalone

GEOM = WheelGeometry(0.10, 0.10)
M4 = 24.4732  # 4 x 60 N / g

TRANSIENT_BOUND = 0.04
"""docs/rover.md: one wheel on the testbed against all four virtual, |v - v_virtual| <= 4 % of the steady v in the
first second (the rig's servo and force lags of 0.05 s each, in a start that the rover's own mass makes 0.3 s
long), 0.1 % after."""


def virtual_rover(n_wheels: int = 4, *, slope_deg: float = 0.0, h_cg: float = 0.0, omega: str = "10 deg/s",
                  f_vir: float = 17.32, extra_wheels: str = "", extra_body: str = "", duration: float = 30.0) -> str:
    if n_wheels == 4:
        wheel_x, mass, susp = "[0.2, 0.2, -0.2, -0.2]", M4, ""
    else:
        wheel_x, mass = "[0.3, 0.0, -0.3, 0.3, 0.0, -0.3]", 6 * 60.0 / G
        susp = "suspension: rocker_bogie, bogie_x: [-0.15, -0.15],"
    wheels = ", ".join(str(i) for i in range(1, n_wheels + 1))
    return f"""
station: {{name: rover-virtual, seed: 1}}
scan: {{period: 0.1 s, duration: {duration} s}}
blocks:
  command: {{type: hils.wheel_command, omega: {omega}}}
  load: {{type: hils.constant_load, F_vir: {f_vir} N}}
  wheels: {{type: rover.virtual_wheels, wheels: [{wheels}] {extra_wheels}}}
  body: {{type: rover.body, M: {mass} kg, I_pitch: 1.0, h_cg: {h_cg} m, wheel_x: {wheel_x}, {susp}
          terrain_x: [0.0], terrain_slope: [{slope_deg}], loads: [F_vir], form: effective_mass, d: 0.994
          {extra_body}}}
"""


@pytest.fixture
def run_text(station_from, run_station):
    def run(text: str, duration: float | None = None):
        st = station_from(text)
        _, _, out = run_station(st, duration=duration if duration is not None else st.scan.duration)
        return load_run(out)
    return run


def steady(run, signal: str = "v", window: float = 5.0) -> float:
    t = run.t
    return float(np.mean(run.signal(signal)[t > t[-1] - window]))


# --- consistency --------------------------------------------------------------------------------------------


def test_one_wheel_on_the_testbed_agrees_with_every_wheel_virtual(registry, run_station):
    st = load_station(ROOT / "stations/sim-rover-4wd-flat.yaml", registry, ["blocks.body.h_cg=0"])
    _, _, out = run_station(st, duration=30.0)
    _, _, ref = run_station(load_station(ROOT / "stations/sim-rover-4wd-flat-virtual.yaml", registry), duration=30.0)
    hils, virtual = load_run(out), load_run(ref)
    v_h, v_v = hils.signal("v"), virtual.signal("v")
    v_ss = steady(virtual)
    assert v_ss == pytest.approx(1.556e-2, rel=0.01)  # Exp. 1's slip: 4.33 N per wheel
    assert abs(steady(hils) - v_ss) < 0.01 * v_ss
    assert np.max(np.abs(v_h - v_v)) <= TRANSIENT_BOUND * v_ss
    assert np.max(np.abs(v_h - v_v)[hils.t >= 1.0]) <= 0.001 * v_ss
    assert np.max(np.abs(v_h - v_v)) > 0.0  # the testbed's servo and force lags: not the same run


def test_a_one_wheel_rover_reproduces_sim_exp1_hils(registry, run_station):
    st = load_station(ROOT / "stations/sim-exp1-hils.yaml", registry)
    _, _, ref = run_station(st, duration=20.0)
    text = (ROOT / "stations/sim-exp1-hils.yaml").read_text().split("blocks:")[0] + """
blocks:
  command: {type: hils.wheel_command, omega: 10 deg/s}
  load: {type: hils.constant_load, F_vir: 0 N}
  body: {type: rover.body, M: 10 kg, F_D: 4.33 N, d: 0.994, form: effective_mass, wheel_x: [0.0],
         loads: [F_vir], hardware_wheel: 1, W_fixed: 60 N}
"""
    path = ROOT / "stations/sim-exp1-hils.yaml"
    from hilsplc.station.spec import parse_station
    rover = parse_station(text, registry, source=str(path), path=path)
    _, _, out = run_station(rover, duration=20.0)
    v_ref, v = load_run(ref).signal("v"), load_run(out).signal("v")
    assert len(v) == len(v_ref) == 200
    assert np.array_equal(v, v_ref)


# --- physics ------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_gradeability_matches_the_soil_model(run_text):
    direct = gradeability(GEOM, SoilParams(), M4, 4)

    def climbs(deg: float) -> bool:
        run = run_text(virtual_rover(slope_deg=deg, f_vir=0.0, duration=40.0))
        return steady(run) > 0.0

    assert climbs(direct - 0.5) and not climbs(direct + 0.5)
    lo, hi = direct - 0.5, direct + 0.5
    for _ in range(5):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if climbs(mid) else (lo, mid)
    assert 0.5 * (lo + hi) == pytest.approx(direct, abs=0.1)


def test_load_transfer_signs_on_an_incline(run_text):
    for deg in (10.0, -10.0):
        run = run_text(virtual_rover(slope_deg=deg, h_cg=0.1, f_vir=0.0, omega="30 deg/s", duration=20.0))
        w_front, w_rear = steady(run, "W_1"), steady(run, "W_3")
        static = M4 * G * math.cos(math.radians(deg)) / 4
        total = sum(steady(run, f"W_{i}") for i in range(1, 5))
        assert total == pytest.approx(4 * static, rel=1e-9)
        if deg > 0:  # climbing: the traction below the CG unloads the front
            assert w_front < static < w_rear
        else:  # descending: braking unloads the rear
            assert w_rear < static < w_front
    flat = run_text(virtual_rover(h_cg=0.1, f_vir=0.0, duration=2.0))
    a = flat.signal("a")
    k = int(np.argmax(a > 0.0))
    assert flat.signal("W_3")[k] > flat.signal("W_1")[k]  # accelerating: the rear takes load


def test_the_rear_wheel_meets_the_bar_later_by_the_wheelbase_over_v(run_text):
    bar = ", bar_x0: 1.0 m, bar_height: 10 mm, bar_mu: 0.8"
    run = run_text(virtual_rover(6, omega="30 deg/s", f_vir=0.0, extra_wheels=bar, duration=45.0))
    t = run.t

    def contact(i: int) -> float:
        return float(t[np.argmax(run.signal(f"F_obs_{i}") > 0.0)])

    t_front, t_mid, t_rear = contact(1), contact(2), contact(3)
    assert 0.0 < t_front < t_mid < t_rear
    assert contact(4) == t_front  # the right side with the left
    v_ss = float(np.mean(run.signal("v")[(t > t_front - 5.0) & (t < t_front)]))
    expected = 0.6 / v_ss
    assert t_rear - t_front == pytest.approx(expected, rel=0.03, abs=0.2)


# --- statics and the soil on a load grid ---------------------------------------------------------------------


def body(**params):
    base = dict(M=30.0, wheel_x=[0.3, 0.3, -0.2, -0.2], form="effective_mass", h_cg=0.1)
    base.update(params)
    return standalone(RoverBody, **base)


@pytest.mark.parametrize("deg", [0.0, 8.0])
def test_rigid_rover_at_rest_balances_force_and_moment(deg):
    b, img, slot = body(terrain_x=[0.0], terrain_slope=[deg])
    w = np.array([img[slot[f"W_{i}"]] for i in range(1, 5)])
    x = np.array([0.3, 0.3, -0.2, -0.2])
    th = math.radians(deg)
    assert w.sum() == pytest.approx(30.0 * G * math.cos(th))
    assert float(w @ x) == pytest.approx(-0.1 * 30.0 * G * math.sin(th), abs=1e-9)
    # two axles: the exact two-axle statics
    front = (30.0 * G * math.cos(th) * 0.2 - 0.1 * 30.0 * G * math.sin(th)) / 0.5 / 2
    assert w[0] == pytest.approx(front)


def test_rocker_bogie_shares_by_the_lever_rule():
    b, img, slot = standalone(RoverBody, M=36.0, form="effective_mass", wheel_x=[0.3, 0.0, -0.4, 0.3, 0.0, -0.4],
                              suspension="rocker_bogie", bogie_x=[-0.1, -0.1])
    w = [img[slot[f"W_{i}"]] for i in range(1, 7)]
    half = 36.0 * G / 2
    assert w[0] == pytest.approx(half * 0.1 / 0.4)  # front: the rocker's lever about the bogie pivot
    bogie = half - w[0]
    assert w[1] == pytest.approx(bogie * 0.3 / 0.4) and w[2] == pytest.approx(bogie * 0.1 / 0.4)
    assert w[:3] == pytest.approx(w[3:])


def test_the_load_grid_is_the_testbeds_model_at_its_nodes_and_between_them():
    soil = LoadedSoil(GEOM, SoilParams(), (30.0, 60.0, 90.0))
    at60 = make_soil_at(slip_curve(GEOM, SoilParams(), 60.0))
    for v, rw in ((0.015, 0.0175), (0.01, 0.005), (-0.01, 0.02)):
        assert soil.at(v, rw, 60.0) == at60(v, rw)
        lo, hi = soil.at(v, rw, 30.0)[1], soil.at(v, rw, 60.0)[1]
        assert min(lo, hi) <= soil.at(v, rw, 45.0)[1] <= max(lo, hi)
    assert soil.at(0.01, 0.02, 0.0)[1:] == (0.0, 0.0)  # a lifted wheel pulls nothing
    assert soil.at(0.01, 0.02, 15.0)[1] == pytest.approx(0.5 * soil.at(0.01, 0.02, 30.0)[1])


def test_each_wheel_sees_the_soil_patch_at_its_position():
    firm = {"c": 800.0, "k_phi": 500.0, "K": 0.01}
    w, img, slot = standalone(VirtualWheels, wheels=[1, 2], soils={"sand": {}, "firm": firm},
                              patch_soil=["sand", "firm"], patch_x=[1.0], tau_motor=0.0)
    img[slot["v"]], img[slot["omega_cmd"]] = 0.015, 0.175
    img[slot["W_1"]] = img[slot["W_2"]] = 60.0
    img[slot["x_1"]], img[slot["x_2"]] = 0.5, 1.5
    w.update(0.0)
    w.update(0.1)  # the command acts from the scan after it was written
    sand = LoadedSoil(GEOM, SoilParams(), w.params["W_grid"]).at(0.015, 0.0175, 60.0)
    hard = LoadedSoil(GEOM, soil_params(firm), w.params["W_grid"]).at(0.015, 0.0175, 60.0)
    assert img[slot["DP_1"]] == pytest.approx(sand[1]) and img[slot["DP_2"]] == pytest.approx(hard[1])
    assert hard[1] != pytest.approx(sand[1], rel=0.05)


def test_station_errors_name_the_key():
    assert_names_key(param_error(RoverBody, M=10.0, form="paper", wheel_x=[0.1, -0.1], hardware_wheel=3,
                                 W_fixed=60.0), "hardware_wheel", "wheel 3 does not exist")
    assert_names_key(param_error(RoverBody, M=10.0, form="paper", wheel_x=[0.1, -0.1], suspension="rocker_bogie"),
                     "suspension", "rocker_bogie needs 6 wheels")
    assert_names_key(param_error(RoverBody, M=10.0, form="paper", wheel_x=[0.1], hardware_wheel=1),
                     "W_fixed", "needs W_fixed")
    assert_names_key(param_error(VirtualWheels, wheels=[1], soils={"sand": {"phy": 3}}), "soils.sand",
                     "phy: unknown soil key")
    assert_names_key(param_error(VirtualWheels, wheels=[1], patch_soil=["sand", "sand"]), "patch_x",
                     "patch_x must hold 1")


def test_each_wheel_follows_its_own_command_with_the_motor_lag():
    w, img, slot = standalone(VirtualWheels, wheels=[1, 2], omega=["omega_a", "omega_b"], tau_motor=0.05)
    img[slot["v"]] = 0.01
    img[slot["W_1"]] = img[slot["W_2"]] = 60.0
    img[slot["omega_a"]], img[slot["omega_b"]] = 0.1, 0.3
    w.update(0.0)
    assert img[slot["DP_1"]] < 0.0 and img[slot["DP_2"]] < 0.0  # the commands act from the next scan: dragged
    w.update(0.1)
    closed = -math.expm1(-0.1 / 0.05)
    soil = LoadedSoil(GEOM, SoilParams(), w.params["W_grid"])
    for i, cmd in ((1, 0.1), (2, 0.3)):
        assert img[slot[f"DP_{i}"]] == pytest.approx(soil.at(0.01, 0.1 * cmd * closed, 60.0)[1])


def test_a_wheel_that_would_need_a_negative_load_is_lifted():
    b, img, slot = body(h_cg=0.5)  # a tall rover: a hard pull unloads the front entirely
    for i in range(1, 5):
        img[slot[f"DP_{i}"]] = 150.0
    b.update(0.0)
    w = [img[slot[f"W_{i}"]] for i in range(1, 5)]
    assert w[0] == w[1] == 0.0 and w[2] > 0.5 * 30.0 * G

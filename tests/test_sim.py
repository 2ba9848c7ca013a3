"""The simulated station: physics that agrees with the soil model, and the paper's two damping forms."""
from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import ROOT

from hilsplc.analysis.runs import load_run
from hilsplc.sim.soil import SlipCurve, SoilParams, WheelGeometry
from hilsplc.station.spec import load_station

STATIONS = ROOT / "stations"


@pytest.fixture(scope="module")
def curve():
    return SlipCurve.build(WheelGeometry(0.10, 0.10), SoilParams(), 60.0)


def velocity(out):
    run = load_run(out)
    return run.t, run.signal("v"), run


def test_self_propelled_settles_where_drawbar_pull_equals_friction(registry, run_station, curve):
    st = load_station(STATIONS / "sim-exp1-actual.yaml", registry)
    result, assembly, out = run_station(st, duration=20.0)
    assert result.exit_code == 0
    t, v, run = velocity(out)
    s_ss = curve.slip_at(4.33)
    expected = 0.10 * math.radians(10) * (1 - s_ss)
    assert np.mean(v[t > 10]) == pytest.approx(expected, rel=0.01)
    # a stiff soil: the free carriage reaches its steady speed within a scan or two
    assert v[2] == pytest.approx(expected, rel=0.05)


@pytest.mark.parametrize("omega", [5.0, 10.0, 15.0])
@pytest.mark.parametrize("substep", ["0.5 ms", "5 ms", "20 ms"])
def test_self_propelled_steady_velocity_at_every_speed_and_step(registry, run_station, curve, omega, substep):
    # the free carriage is stiff (c_s / m_c up to ~400 1/s at 5 deg/s): the integration must be
    # stable and exact at steady state whatever the sub-step
    st = load_station(STATIONS / "sim-exp1-actual.yaml", registry,
                      [f"blocks.command.omega={omega}", f"devices.testbed.substep={substep}"])
    _, _, out = run_station(st, duration=10.0)
    t, v, run = velocity(out)
    expected = 0.10 * math.radians(omega) * (1 - curve.slip_at(4.33))
    assert np.mean(v[t > 5]) == pytest.approx(expected, rel=0.005)
    assert np.std(v[t > 5]) < 1e-3 * expected
    # the measured force is the soil's, at steady state DP = F_D
    assert np.mean(run.signal("F_hat")[t > 5]) == pytest.approx(4.33, abs=0.05)


def test_effective_mass_form_converges_to_the_same_velocity(registry, run_station, curve):
    st = load_station(STATIONS / "sim-exp1-hils.yaml", registry)
    result, assembly, out = run_station(st, duration=40.0)
    t, v, run = velocity(out)
    expected = 0.10 * math.radians(10) * (1 - curve.slip_at(4.33))
    assert np.mean(v[t > 20]) == pytest.approx(expected, rel=0.02)
    # the commanded velocity is followed by the carriage (servo lag only)
    assert np.mean(run.signal("v_c")[t > 20]) == pytest.approx(expected, rel=0.02)


def test_paper_form_verbatim_diverges_against_stiff_soil(registry, run_station):
    st = load_station(STATIONS / "sim-exp1-hils.yaml", registry, ["blocks.dynamics.form=paper"])
    result, assembly, out = run_station(st, duration=10.0)
    t, v, _ = velocity(out)
    # predicted: a pole at about -20.8 (examples/loop_numbers.py); the computed velocity runs away
    assert np.max(np.abs(v)) > 100 * 1.56e-2


def test_paper_form_is_stable_on_a_soft_enough_loop(registry, run_station):
    # g = c_s dt / m < 2 (1 - d): with m = 1e5 kg and d = 0.5, g ~ 0.002, the paper's Eq. 3 is stable
    st = load_station(STATIONS / "sim-exp1-hils.yaml", registry,
                      ["blocks.dynamics.form=paper", "blocks.dynamics.m=1e5", "blocks.dynamics.d=0.5"])
    result, assembly, out = run_station(st, duration=30.0)
    t, v, _ = velocity(out)
    assert np.all(np.abs(v) < 0.05)


def test_sim_devices_apply_safe_outputs(registry, run_station):
    st = load_station(STATIONS / "sim-exp1-hils.yaml", registry)
    result, assembly, out = run_station(st, duration=2.0)
    devs = {d.name: d for d in assembly.devices}
    assert devs["carriage"].safe_applied and devs["wheel"].safe_applied
    bed = devs["testbed"]
    assert bed.v_cmd == 0.0 and bed.omega_cmd == 0.0


def test_sinkage_scale_reads_static_sinkage(registry, run_station):
    st = load_station(STATIONS / "sim-exp1-actual.yaml", registry)
    _, _, out = run_station(st, duration=1.0)
    run = load_run(out)
    assert run.signal("sinkage")[0] == pytest.approx(0.0228, abs=0.0005)  # 60 N on Toyoura: ~23 mm


def test_testbed_rejects_a_load_the_soil_cannot_carry(registry, run_station):
    st = load_station(STATIONS / "sim-exp1-hils.yaml", registry, ["devices.testbed.W=1e6"])
    result, _, _ = run_station(st, duration=1.0)
    assert result.exit_code == 3 and "soil model" in result.reason


def _overshoot(run_station, registry, sets, d):
    st = load_station(ROOT / "stations/sim-exp4-hils-w5.yaml", registry,
                      ["devices.force.noise=0", f"blocks.dynamics.d={d}"] + sets)
    _, _, out = run_station(st, duration=40.0)
    t, v, _ = velocity(out)
    v_ss = np.mean(v[t > 30.0])
    return (v.max() - v_ss) / v_ss


def test_exp4_overshoot_falls_as_d_rises_with_a_slow_servo_and_not_with_the_shipped_lags(registry, run_station):
    # the paper's Figure 12 at 5 deg/s; docs/experiments-physics.md (examples/exp4_transients.py)
    slow = [_overshoot(run_station, registry, ["devices.testbed.tau_servo=0.5"], d) for d in (0.990, 0.994, 0.998)]
    assert slow[0] > 0.3 and slow[0] > slow[1] > slow[2]
    shipped = [_overshoot(run_station, registry, [], d) for d in (0.990, 0.998)]
    assert max(shipped) < 0.005  # overdamped: no overshoot


@pytest.mark.parametrize("type_name", ["WheelMotor", "Carriage", "LoadActuator"])
def test_a_sim_output_without_its_testbed_says_its_safe_output_was_not_applied(type_name):
    """Never "safe_applied" when nothing was set: an output device whose testbed was never linked raises
    NotConfirmedError (the shutdown reports it NOT confirmed), an input device has nothing to apply."""
    from hilsplc import NotConfirmedError
    from hilsplc.sim import devices
    from hilsplc.testing import standalone

    dev, _, _ = standalone(getattr(devices, type_name), name="out")
    dev.state = "configured"  # as after a configure that failed before link() gave it the testbed
    with pytest.raises(NotConfirmedError, match="device 'out': .*no testbed linked"):
        dev.safe()
    assert not getattr(dev, "safe_applied", False)
    sensor, _, _ = standalone(devices.ForceSensor, name="in")
    sensor.state = "configured"
    sensor.safe()
    assert sensor.safe_applied
    dev.state = sensor.state = "closed"

"""The hardware wheel of a rover: the rig's load actuated (W_cmd, sim.load_actuator) or fixed (W_err, the mismatch)."""
from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import ROOT

from hilsplc.analysis.runs import load_run
from hilsplc.sim import testbed
from hilsplc.sim.devices import LoadActuator
from hilsplc.station.spec import load_station
from hilsplc.testing import standalone


def run(registry, run_station, name, overrides=(), duration=40.0):
    st = load_station(ROOT / "stations" / f"{name}.yaml", registry, list(overrides))
    _, assembly, out = run_station(st, duration=duration)
    return assembly, load_run(out)


def test_the_load_actuator_makes_the_rig_wheel_carry_the_bodys_load(registry, run_station):
    _, rover = run(registry, run_station, "sim-rover-4wd-slope")
    t = rover.t
    late = t > 10.0  # climbing, the front unloaded: W_1 well below the 60 N at rest
    assert np.all(rover.signal("W_cmd")[late] < 59.0)
    # the testbed's force is the model's at the commanded load (up to its servo and force lags)
    err = np.abs(rover.signal("F_hat")[late] - rover.signal("DP_model")[late])
    assert np.max(err) < 0.5


def test_a_fixed_rig_load_is_reported_as_the_mismatch(registry, run_station):
    assembly, fixed = run(registry, run_station, "sim-rover-4wd-slope",
                          ["devices.load.W_min=60", "devices.load.W_max=60"])
    # the same slope with the actuator held at 60 N: the rig wheel pulls more than the model at W_1
    late = fixed.t > 10.0
    assert np.median(fixed.signal("F_hat")[late] - fixed.signal("DP_model")[late]) > 0.5
    body = next(b for b in assembly.blocks if b.name == "body")
    assert body.load_mismatch() is None  # actuated: no mismatch to report

    assembly, flat = run(registry, run_station, "sim-rover-4wd-flat", duration=20.0)
    body = next(b for b in assembly.blocks if b.name == "body")
    mean, largest = body.load_mismatch()
    w_err = flat.signal("W_err")
    assert mean == pytest.approx(float(np.mean(w_err)), abs=1e-9)
    assert largest == pytest.approx(float(np.max(np.abs(w_err[1:]))), abs=1e-9) and largest > 1.0
    assert body.info()["W_mismatch_max"] == largest
    summary = json.loads((flat.path / "summary.json").read_text())  # the run's summary reports it
    assert summary["blocks"]["body"]["W_mismatch_max"] == pytest.approx(largest)
    assert summary["blocks"]["body"]["W_mismatch_mean"] == pytest.approx(mean)


def test_the_load_actuator_is_clamped_and_made_safe_at_the_nominal_load():
    bed, _, _ = standalone(testbed.Testbed, name="testbed", W=60.0)
    act, img, slot = standalone(LoadActuator, name="load", lookup=lambda n: bed, W_min=10.0, W_max=100.0)
    act.link()
    bed.configure()
    act.configure()
    bed.activate()
    for cmd, applied in ((40.0, 40.0), (5.0, 10.0), (300.0, 100.0)):
        img[slot["W_cmd"]] = cmd
        act.write(0.0)
        assert bed.w_cmd == applied
    act.safe()
    assert bed.w_cmd == 60.0
    for d in (act, bed):
        d.close()

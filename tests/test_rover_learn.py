"""rover.virtual_wheels' learn: the virtual wheels learn the soil from the hardware wheel. On
sim-rover-4wd-learn the testbed's K and k_phi are 30 % larger than the virtual wheels' starting soil; within
60 s of driving over a range of slips the virtual wheels' force at the hardware wheel's operating point is
within 2 % of the testbed's, and the rover's velocity within 1 % of an all-virtual rover on the true soil."""
from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import ROOT

from hilsplc.analysis.runs import load_run
from hilsplc.errors import StationError
from hilsplc.session import Session

LEARN = ROOT / "stations" / "sim-rover-4wd-learn.yaml"
TRUE = {"K": 0.03679, "k_phi": 159.51}
ALL_VIRTUAL = ["blocks.body.hardware_wheel=null", "blocks.wheels.wheels=[1, 2, 3, 4]", "blocks.wheels.model_wheel=null",
               "blocks.wheels.learn=[]", f"blocks.wheels.soils={{sand: {{K: {TRUE['K']}, k_phi: {TRUE['k_phi']}}}}}"]


def run(out, *sets, duration=70.0):
    res = Session(LEARN, overrides=list(sets)).executive(out, duration=duration).run()
    assert res.exit_code == 0, res.summary
    return load_run(out), json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    return run(tmp_path_factory.mktemp("learn") / "run")


def window(r, a, b):
    return (r.t >= a) & (r.t < b)


def test_the_virtual_wheels_learn_the_testbeds_soil_within_60_s(learned):
    r, summary = learned
    info = summary["blocks"]["wheels"]["soil_learning"]
    by60 = [u for u in info["updates"] if u["t"] <= 60.0]
    assert by60, info
    for k, v in TRUE.items():
        assert by60[-1]["values"][k] == pytest.approx(v, rel=0.02), k
        assert by60[-1]["stderr"][k] > 0
    w = window(r, 55.0, 60.0)  # at the hardware wheel's operating point, on the learned soil
    f_hat, dp_model = r.signal("F_hat")[w].mean(), r.signal("DP_model")[w].mean()
    assert dp_model == pytest.approx(f_hat, rel=0.02)
    # the estimate, its uncertainty and its updates are in the record
    assert r.signal("soil_K")[-1] == pytest.approx(info["estimate"]["K"]) and r.signal("soil_updates")[-1] == len(
        info["updates"])
    assert r.signal("soil_K_se")[0] == -1.0 and r.signal("soil_K_se")[-1] > 0  # none before the first refit


def test_without_learning_the_model_is_off_by_far_more(tmp_path):
    r, _ = run(tmp_path / "fixed", "blocks.wheels.learn=[]")
    w = window(r, 55.0, 60.0)
    f_hat, dp_model = r.signal("F_hat")[w].mean(), r.signal("DP_model")[w].mean()
    assert abs(dp_model - f_hat) > 0.2 * abs(f_hat)  # the starting soil's force: the test above can fail


def test_the_rover_then_moves_as_an_all_virtual_rover_on_the_true_soil(learned, tmp_path):
    r, _ = learned
    ref, _ = run(tmp_path / "virtual", *ALL_VIRTUAL)
    late = r.t >= 60.0
    rel = np.abs(r.signal("v")[late] - ref.signal("v")[late]) / ref.signal("v")[late]
    assert rel.max() < 0.01, rel.max()


@pytest.mark.parametrize("sets, key, message", [
    (["blocks.wheels.model_wheel=null"], "blocks.wheels.learn", "learn needs model_wheel"),
    (["blocks.wheels.learn=[K, spin]"], "blocks.wheels.learn", "cannot learn spin"),
    (["blocks.wheels.patch_soil=[sand, sand]", "blocks.wheels.patch_x=[1.0]"], "blocks.wheels.learn",
     "learn needs one soil"),
])
def test_learning_is_checked_at_load(sets, key, message):
    with pytest.raises(StationError) as info:
        Session(LEARN, overrides=sets).executive(None, duration=1.0)
    assert info.value.key == key and message in str(info.value)


def test_off_the_virtual_clock_the_refit_runs_in_a_worker_thread():
    """The real-time clock's way: start() only wakes the worker; poll() picks the new soil up when it is done;
    a reset drops a refit in flight; too few samples give no update."""
    from hilsplc.blocks.rover_learn import SoilLearner
    from hilsplc.sim.soil import SoilParams, WheelGeometry
    from hilsplc.sim.terramechanics import steady_state
    from hilsplc.testing import wait_until
    geom, true = WheelGeometry(0.1, 0.1), SoilParams(K=TRUE["K"], k_phi=TRUE["k_phi"])
    learner = SoilLearner(geom, SoilParams(), ("K", "k_phi"), (20.0, 60.0, 100.0), every=1.0, settle=0.0)
    assert not learner.inline
    learner.start(1.0)  # no samples yet: nothing to fit
    wait_until(lambda: learner._result is not None, 10)
    assert learner.poll() is None and not learner.updates
    t = 2.0
    for s in (0.05, 0.1, 0.2, 0.3, 0.45):
        h, dp, _ = steady_state(geom, true, s, 60.0)
        for _ in range(5):
            learner.add(t, s + 0.001, 60.0, dp, h)
            t += 0.1
    learner.add(t, 1.5, 60.0, 1.0, 0.01)  # not driving forwards: left out
    assert learner.due(t)
    learner.start(t)
    assert not learner.due(t + 10)  # one refit at a time
    soil = wait_until(learner.poll, 30, interval=0.01)
    assert soil.at(0.01, 0.0175, 60.0)[1] != 0.0
    assert learner.value("K") == pytest.approx(TRUE["K"], rel=0.01) and learner.info()["updates"][0]["samples"] == 5
    learner.start(t + 2.0)
    learner.reset()  # the run restarts: a refit in flight (or done and not picked up) is dropped
    wait_until(lambda: learner._request is None and not learner.running, 30)
    assert learner.poll() is None and learner.updates == []

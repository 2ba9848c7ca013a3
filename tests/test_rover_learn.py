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

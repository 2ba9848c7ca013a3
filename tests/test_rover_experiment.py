"""``hilsplc experiment rover``: the rover stations run as an experiment, with its table and figures."""
from __future__ import annotations

import pytest

from hilsplc.analysis.experiments import rover_figures as rf
from hilsplc.analysis.experiments.catalog import EXPERIMENTS, select
from hilsplc.analysis.experiments.runner import run_experiments
from hilsplc.analysis.runs import load_run
from hilsplc.errors import CompareError, UsageError


@pytest.mark.slow
def test_the_rover_experiment_runs_its_stations_into_a_table_and_figures(tmp_path):
    out = tmp_path / "rover"
    outcome = run_experiments("rover", out, overrides=("scan.duration=20",), workers=1)
    rows = {r["label"]: r for r in outcome.tables["rover"].rows}
    flat = rows["4 wheels, flat, wheel 1 on the testbed"]
    assert flat["ended"] == "duration" and abs(flat["v_ss_difference"]) < 0.01
    assert flat["W_mismatch_max"] == pytest.approx(0.0, abs=1e-3)  # h_cg = 0: every wheel carries 60 N
    assert rows["4 wheels, 0-20 deg ramp"]["model_error_max"] < 0.5  # the load actuator: the rig at W_1
    assert rows["6 wheels, 30 mm bar"]["W_mismatch_max"] > 1.0  # a fixed rig load
    names = [p.name for p in outcome.figures["rover"]]
    assert names == ["velocity.png", "rover_wheels.png", "rover_loads.png", "rover_force.png"]
    assert all(p.stat().st_size > 10_000 for p in outcome.figures["rover"])
    assert not outcome.figure_errors
    assert (out / "rover.csv").exists()
    # the same figures from recorded runs into paths (examples/rover.py)
    bar, flat = load_run(out / "hils-bar"), load_run(out / "virtual-flat")
    drawn = [rf.plot_wheels(bar, tmp_path / "w.png"), rf.plot_loads(bar, tmp_path / "l.png"),
             rf.plot_hardware_force(bar, tmp_path / "f.png"), rf.plot_velocity({"bar": bar}, tmp_path / "v.png")]
    assert all(p.stat().st_size > 10_000 for p in drawn)
    assert rf.hardware_wheel(bar) == 1 and rf.hardware_wheel(flat) is None and rf.load_mismatch(flat) is None
    with pytest.raises(CompareError, match="DP_model"):
        rf.plot_hardware_force(flat, tmp_path / "none.png")  # every wheel virtual: no model of a rig wheel


def test_rover_is_not_one_of_the_papers_experiments():
    assert "rover" not in EXPERIMENTS and all(e.name != "rover" for e in select("all"))
    assert [e.name for e in select("rover")] == ["rover"]
    with pytest.raises(UsageError, match="experiments: exp1, exp2, exp3, exp4, rover, all"):
        select("rover2")

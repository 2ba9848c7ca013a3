"""hilsplc calibrate: the soil fitted to recorded runs. From fixed-slip runs of the simulated testbed on a soil
with known parameters (three loads, seven slips, the force sensor's noise), the fit recovers every fitted
parameter within 2 % (here within 0.1 %); runs that do not excite a parameter are said to; the soil file it
writes is one that sim.testbed takes."""
from __future__ import annotations

import json
import math

import pytest
from conftest import ROOT

from hilsplc.analysis import calibrate as cal
from hilsplc.analysis.runs import load_run
from hilsplc.cli import calibrate_command, main
from hilsplc.errors import CompareError
from hilsplc.scan.stop import StopRequest
from hilsplc.session import Session
from hilsplc.sim.soil import SoilParams, WheelGeometry
from hilsplc.sim.soil_file import load_soil

STATION = ROOT / "stations" / "sim-calibration.yaml"
TRUE = {"phi": 35.0, "n": 1.6, "k_phi": 122.7 * 1.3, "K": 0.0283 * 0.7}
R_OMEGA = 0.1 * math.radians(10.0)
SLIPS = (0.05, 0.1, 0.2, 0.3, 0.45, 0.6, 0.8)
LOADS = (40, 60, 90)


def make_run(out, W, s, soil=TRUE, duration=20.0):
    sets = [f"devices.testbed.W={W}", f"blocks.carriage_command.v={R_OMEGA * (1 - s)}",
            *(f"devices.testbed.{k}={v}" for k, v in soil.items())]
    res = Session(STATION, overrides=sets).executive(out, duration=duration).run()
    assert res.exit_code == 0, res.summary
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("cal")
    return [make_run(base / f"W{W}-s{s}", W, s) for W in LOADS for s in SLIPS]


def test_the_fit_recovers_the_soil_the_runs_were_made_on(runs):
    samples = cal.join([cal.run_samples(load_run(d), r=0.1, W=float(d.name.split("-")[0][1:])) for d in runs])
    assert len(samples) == len(runs)  # one slip bin a run
    fit = cal.fit_soil(samples, WheelGeometry(0.1, 0.1), SoilParams())
    for k, v in TRUE.items():
        assert fit.value(k) == pytest.approx(v, rel=1e-3), k  # the issue asks 2 %
        lo, hi = fit.ci95[k]
        assert lo <= fit.value(k) <= hi and (hi - lo) < 0.01 * v
    assert fit.force_rms < 0.01 and fit.sinkage_rms < 1e-5
    assert not [w for w in fit.warnings if "not determined" in w or "slip" in w or "one load" in w]


def test_runs_that_do_not_excite_a_parameter_say_so(runs):
    low = [d for d in runs if d.name.startswith("W60") and float(d.name.split("-s")[1]) <= 0.2]
    samples = cal.join([cal.run_samples(load_run(d), r=0.1, W=60.0) for d in low])
    fit = cal.fit_soil(samples, WheelGeometry(0.1, 0.1), SoilParams())
    text = "\n".join(fit.warnings)
    assert "phi: no run above 30% slip (the highest is 20.0%)" in text
    assert "n and k_phi: every run has the load 60 N; under one load" in text


def test_the_command_writes_a_soil_file_the_testbed_takes(runs, tmp_path, capsys):
    out = tmp_path / "fitted.yaml"
    figure = tmp_path / "fit.png"
    args = ["calibrate", *map(str, runs), "-o", str(out), "--json"]
    if cal.__name__ and not __import__("hilsplc.analysis.figure_kit", fromlist=["x"]).matplotlib_missing():
        args += ["--plot", str(figure)]
    assert main(args, stop=StopRequest()) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["samples"] == len(runs) and report["loads"] == [40.0, 60.0, 90.0]
    assert report["fitted"]["k_phi"]["value"] == pytest.approx(TRUE["k_phi"], rel=1e-3)
    soil = load_soil(str(out), tmp_path)
    assert soil.k_phi == pytest.approx(TRUE["k_phi"], rel=1e-3) and soil.K == pytest.approx(TRUE["K"], rel=1e-3)
    if "--plot" in args:
        assert figure.stat().st_size > 10_000
    # the fitted soil in the testbed: the same steady force as the true soil's run
    a = load_run(make_run(tmp_path / "true", 60, 0.3, duration=10.0))
    b = load_run(make_run(tmp_path / "fitted", 60, 0.3, soil={"soil": str(out)}, duration=10.0))
    assert b.signal("F_hat")[-20:].mean() == pytest.approx(a.signal("F_hat")[-20:].mean(), rel=2e-3)


def test_a_run_with_nothing_to_fit_is_refused_with_its_name(tmp_path, capsys):
    run = make_run(tmp_path / "short", 60, 0.3, duration=3.0)
    with pytest.raises(CompareError, match="short: no 3 scans of one slip bin"):
        cal.run_samples(load_run(run), r=0.1, W=60.0)
    assert main(["calibrate", str(run)], stop=StopRequest()) == 2
    assert "no 3 scans of one slip bin" in capsys.readouterr().err


def test_bad_arguments_are_refused(runs, capsys):
    assert main(["calibrate", str(runs[0]), "--fit", "k_phi,bogus"], stop=StopRequest()) == 2
    assert "cannot fit bogus" in capsys.readouterr().err
    assert main(["calibrate", str(runs[0]), "--signals", "speed=v"], stop=StopRequest()) == 2
    assert "expected NAME=SIGNAL" in capsys.readouterr().err


def test_a_rig_run_needs_its_wheel_and_load(tmp_path, capsys, runs):
    import shutil
    rig = tmp_path / "rig"
    shutil.copytree(runs[0], rig)
    summary = json.loads((rig / "summary.json").read_text())
    del summary["resolved_station"]["devices"]["testbed"]
    (rig / "summary.json").write_text(json.dumps(summary))
    assert main(["calibrate", str(rig)], stop=StopRequest()) == 2
    assert "give the wheel's --radius and --width" in capsys.readouterr().err
    assert main(["calibrate", str(rig), "--radius", "0.1", "--width", "0.1"], stop=StopRequest()) == 2
    assert "give the vertical --load" in capsys.readouterr().err


def test_the_commands_lists_are_the_analysis(capsys):
    assert calibrate_command.FITTABLE == ",".join(cal.FITTABLE)
    assert calibrate_command.DEFAULT_FIT == ",".join(cal.DEFAULT_FIT)


def test_the_paper_fit_is_what_the_command_makes_from_its_targets(tmp_path, capsys):
    import yaml
    out = tmp_path / "paper-fit.yaml"
    assert main(["calibrate", "--targets", str(ROOT / "soils" / "paper-fit.targets.csv"), "--radius", "0.1",
                 "--width", "0.1", "--fit", "phi,K", "--testbed-W", "150", "-o", str(out), "--name", "paper-fit"],
                stop=StopRequest()) == 0
    made, committed = yaml.safe_load(out.read_text()), yaml.safe_load((ROOT / "soils" / "paper-fit.yaml").read_text())
    assert made["testbed_W"] == committed["testbed_W"] == 150.0
    for k, v in committed["soil"].items():
        assert made["soil"][k] == pytest.approx(v, rel=1e-9), k
    assert "the fit is exact" in capsys.readouterr().err  # two targets, two parameters: said


def test_the_paper_fit_meets_what_the_paper_reports(tmp_path):
    """Exp. 1 within 5 % of 1.56e-2 m/s and, under every Exp. 2 load, a wheel that travels (no guard fault),
    slower under a larger load; the default soil's Table 2 is untouched (docs/experiments.md's test)."""
    from hilsplc.analysis.experiments import run_experiments
    from hilsplc.cli.analysis_commands import soil_overrides
    e1 = run_experiments("exp1", tmp_path / "e1", overrides=soil_overrides("exp1", "paper-fit"), figures=False)
    v = e1.tables["exp1"].rows[0]
    assert abs(v["hils"] - 1.56e-2) / 1.56e-2 < 0.05 and abs(v["actual"] - 1.56e-2) / 1.56e-2 < 0.05
    e2 = run_experiments("exp2", tmp_path / "e2", overrides=soil_overrides("exp2", "paper-fit"), figures=False)
    rows = e2.tables["exp2"].rows
    assert len(rows) == 6 and all(r["hils_ended"] == "duration" for r in rows)
    assert all(r["v_ss_hils"] > 0 and r["v_ss_actual"] > 0 for r in rows)
    assert all(a["v_ss_hils"] > b["v_ss_hils"] for a, b in zip(rows, rows[1:]))


def test_experiment_soil_is_for_the_testbed_experiments(capsys):
    for exp in ("exp3", "rover"):
        assert main(["experiment", exp, "--soil", "paper-fit", "--no-figures"], stop=StopRequest()) == 2
        assert "--soil applies to exp1, exp2, exp4" in capsys.readouterr().err
    assert main(["experiment", "exp1", "--soil", "clay", "--no-figures"], stop=StopRequest()) == 2
    assert "no such soil" in capsys.readouterr().err


def test_the_numbers_docs_physics_gives_for_the_paper_fit():
    """docs/physics.md: the default soil's 24.9 N at full slip under 60 N, the 125.5 N it needs for 46.1 + 4.33 N,
    Exp. 1's 1.745e-2 m/s at that load, and the friction angle the paper fit needs at 150, 125 and 100 N."""
    import numpy as np

    from hilsplc.sim.terramechanics import steady_state
    geom, soil = WheelGeometry(0.1, 0.1), SoilParams()
    assert steady_state(geom, soil, 1.0, 60.0)[1] == pytest.approx(24.9, abs=0.05)
    lo, hi = 60.0, 200.0
    for _ in range(40):  # the load at which full slip pulls 50.43 N
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if steady_state(geom, soil, 1.0, mid)[1] < 50.43 else (lo, mid)
    assert lo == pytest.approx(125.5, abs=0.05)
    slips = np.linspace(0.0, 0.2, 20001)
    dp = steady_state(geom, soil, slips, np.full(slips.shape, lo))[1]
    s = slips[np.argmin(abs(dp - 4.33))]
    assert R_OMEGA * (1 - s) == pytest.approx(1.745e-2, abs=0.0005e-2)
    targets = {}
    for W in (150.0, 125.0, 100.0):
        smp = cal.Samples(np.array([0.1062, 0.95]), np.array([W, W]), np.array([4.33, 50.43]), np.full(2, np.nan),
                          np.array([0.05, 0.05]), np.full(2, np.nan), np.ones(2, dtype=int))
        targets[W] = cal.fit_soil(smp, geom, soil, ("phi", "K")).value("phi")
    assert [round(targets[W], 2) for W in (150.0, 125.0, 100.0)] == [41.72, pytest.approx(47.33, abs=0.01),
                                                                   pytest.approx(55.95, abs=0.01)]
    smp60 = cal.Samples(np.array([0.1062, 0.95]), np.array([60.0, 60.0]), np.array([4.33, 50.43]), np.full(2, np.nan),
                        np.array([0.05, 0.05]), np.full(2, np.nan), np.ones(2, dtype=int))
    fit60 = cal.fit_soil(smp60, geom, soil, ("phi", "K"))
    assert fit60.value("phi") == pytest.approx(60.0) and fit60.force_rms > 1.0  # at its bound, and still short

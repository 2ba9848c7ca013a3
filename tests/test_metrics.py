"""hilsplc.analysis.metrics: steady state, transient and bar metrics over fixed, documented windows."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hilsplc.analysis.metrics import (
    STEADY_WINDOW,
    bar_metrics,
    metrics_table,
    station_bar,
    steady_state,
    transient_metrics,
)
from hilsplc.analysis.runs import Run
from hilsplc.cli import main
from hilsplc.errors import CompareError

DT = 0.1


def make_run(path: Path, v: np.ndarray, **columns: np.ndarray) -> Run:
    t = np.arange(len(v)) * DT
    return Run(path, t, {"t": t, "v": np.asarray(v, dtype=float), **columns}, DT, path.name)


def step_response(n: int = 600, v_ss: float = 0.02, zeta: float = 0.3, wn: float = 1.0) -> np.ndarray:
    """An underdamped second-order step response: known overshoot and settling."""
    t = np.arange(n) * DT
    wd = wn * np.sqrt(1 - zeta ** 2)
    return v_ss * (1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / np.sqrt(1 - zeta ** 2) * np.sin(wd * t)))


def test_steady_state_is_reached_only_over_enough_samples():
    t = np.arange(100) * DT
    v = np.full(100, 2.0)
    v[-5:] = 1.0  # the reference is the last five scans' mean; only they are within the band
    ss = steady_state(t, v, ref_fraction=0.05, min_samples=10)
    assert ss is not None and not ss.reached and ss.mean is None and ss.samples == 5
    five = steady_state(t, v, ref_fraction=0.05, min_samples=5)
    assert five is not None and five.reached and five.mean == 1.0 and five.start == pytest.approx(9.5)
    ok = steady_state(t, np.full(100, 1.0))
    assert ok is not None and ok.reached and ok.start == 0.0 and ok.mean == 1.0 and ok.samples == 100
    assert steady_state(t[:0], v[:0]) is None


def test_steady_velocity_does_not_move_with_the_steady_start(tmp_path):
    # two runs with the same last 10 s and very different transients: same steady velocity,
    # while the detector's window (and so its mean) starts at different times
    slow = step_response(600, zeta=0.05)
    fast = step_response(600, zeta=0.7)
    t = np.arange(600) * DT
    tail = t >= t[-1] - STEADY_WINDOW
    fast[tail] = slow[tail]
    ms, mf = transient_metrics(make_run(tmp_path / "a", slow)), transient_metrics(make_run(tmp_path / "b", fast))
    assert ms["steady_velocity"] == mf["steady_velocity"] == pytest.approx(float(np.mean(slow[tail])), rel=1e-12)
    s_slow, s_fast = steady_state(t, slow), steady_state(t, fast)
    assert s_slow is not None and s_fast is not None and s_slow.start > s_fast.start + 10


def test_overshoot_peak_and_settling_of_a_known_response(tmp_path):
    zeta, wn, v_ss = 0.3, 1.0, 0.02
    m = transient_metrics(make_run(tmp_path / "r", step_response(600, v_ss, zeta, wn)))
    assert m["steady_reached"] is True
    assert m["overshoot"] == pytest.approx(np.exp(-zeta * np.pi / np.sqrt(1 - zeta ** 2)), abs=0.005)
    assert m["peak_time"] == pytest.approx(np.pi / (wn * np.sqrt(1 - zeta ** 2)), abs=DT)
    # 2 % settling of the envelope: about 4 / (zeta wn); the response itself settles a little earlier
    assert m["settling_time"] is not None and 9.0 < m["settling_time"] <= 4 / (zeta * wn) + 0.5
    assert m["final_sinkage"] is None


def test_negative_and_zero_steady_velocity(tmp_path):
    m = transient_metrics(make_run(tmp_path / "r", -step_response()))
    assert m["overshoot"] is not None and m["overshoot"] > 0.3 and m["steady_velocity"] < 0
    z = transient_metrics(make_run(tmp_path / "z", np.zeros(300)))
    assert z["steady_velocity"] == 0.0 and z["overshoot"] is None and z["settling_time"] is None


def test_a_run_that_never_settles_has_no_settling_time(tmp_path):
    t = np.arange(600) * DT
    v = 0.02 * (1 + 0.5 * np.sin(2 * np.pi * t / 3))  # a sustained oscillation
    m = transient_metrics(make_run(tmp_path / "r", v))
    assert m["settling_time"] is None and m["steady_reached"] is False


def test_a_run_shorter_than_the_window_has_no_steady_figures(tmp_path):
    m = transient_metrics(make_run(tmp_path / "r", step_response(50)))  # 4.9 s < 10 s
    assert m["steady_velocity"] is None and m["overshoot"] is None and m["settling_time"] is None


def test_final_sinkage_is_the_mean_over_the_last_window(tmp_path):
    h = np.linspace(0.0, 0.03, 600)
    m = transient_metrics(make_run(tmp_path / "r", step_response(), sinkage=h))
    assert m["final_sinkage"] == pytest.approx(float(np.mean(h[-101:])), rel=1e-12)


def test_bar_dip_and_surge(tmp_path):
    n = 400
    v = np.full(n, 0.015)
    x = np.cumsum(v) * DT
    i_in = int(np.argmax(x >= 0.15 - 0.1))
    v[i_in + 10] = 0.010    # the dip on contact
    v[i_in + 30] = 0.025    # the surge sliding off
    v[i_in + 5] = 0.020     # a peak before the dip is no surge
    run = make_run(tmp_path / "r", v, x=x)
    m = bar_metrics(run, bar_x=0.15, width=0.03, reach=0.1)
    assert m["v_before"] == pytest.approx(0.015)
    assert m["dip"] == pytest.approx(0.005) and m["dip_time"] == pytest.approx((i_in + 10) * DT)
    assert m["surge"] == pytest.approx(0.010) and m["surge_time"] == pytest.approx((i_in + 30) * DT)
    assert m["dip_relative"] == pytest.approx(1 / 3) and m["surge_relative"] == pytest.approx(2 / 3)
    with pytest.raises(CompareError, match="no bar"):
        bar_metrics(run)


def test_the_bar_comes_from_the_resolved_station(tmp_path):
    run = make_run(tmp_path, np.full(10, 0.01), x=np.zeros(10))
    (tmp_path / "summary.json").write_text(json.dumps({"resolved_station": {"devices": {"testbed": {
        "type": "sim.testbed", "r": 0.12, "obstacle_x": 0.2, "obstacle_width": 0.04}}}}))
    bar = station_bar(run)
    assert bar is not None and (bar.x, bar.width, bar.reach) == (0.2, 0.04, 0.12)
    assert bar_metrics(run)["t_in"] is None  # never reached


def test_metrics_table():
    text = metrics_table([{"run": "runs/a", "steady_velocity": 0.0155, "overshoot": 0.011, "peak_time": 2.0,
                           "settling_time": None, "final_sinkage": 0.0237, "steady_reached": True}])
    head, row = text.splitlines()
    assert "v_ss [m/s]" in head and "dip" not in head
    assert "1.5500e-02" in row and "1.10%" in row and "23.70" in row and " - " in row + " " and "yes" in row


def test_the_metrics_command(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    t = np.arange(600) * DT
    v = step_response(600)
    x = np.cumsum(v) * DT
    rows = "".join(f"{float(a)!r},{float(b)!r},{float(c)!r}\n" for a, b, c in zip(t, v, x))
    (run / "scan.csv").write_text("t[s],v[m/s],x[m]\n" + rows)
    (run / "summary.json").write_text(json.dumps({"resolved_station": {"blocks": {"bar": {
        "type": "hils.obstacle", "x0": 0.15, "width": 0.03, "r": 0.1}}}}))
    assert main(["metrics", str(run), "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert row["run"] == str(run) and row["steady_reached"] is True and row["diverged"] is False
    assert row["overshoot"] == pytest.approx(0.372, abs=0.005) and row["t_in"] is not None
    assert main(["metrics", str(run), "--window", "20"]) == 0
    text = capsys.readouterr().out
    assert "v_ss [m/s]" in text and "t_dip [s]" in text and str(run) in text
    assert main(["metrics", str(tmp_path / "nothing")]) == 2
    assert "scan.csv" in capsys.readouterr().err


def test_exp4_steady_velocity_does_not_fall_with_d_only_the_detected_window_mean(registry, run_station):
    # the README's Exp. 4 row (numbers from examples/exp4_trend.py): the last-10 s mean is the same
    # for d = 0.990 and 0.998 at 15 deg/s; the larger d settles later, and the mean over the detected
    # steady window (which then starts later and takes in more of the rise) is what falls
    from conftest import ROOT

    from hilsplc.analysis.runs import load_run
    from hilsplc.station.spec import load_station

    m, detected = {}, {}
    for d in ("0.990", "0.998"):
        st = load_station(ROOT / "stations/sim-exp4-hils-w15.yaml", registry, [f"blocks.dynamics.d={d}"])
        _, _, out = run_station(st, duration=60.0)
        run = load_run(out)
        m[d] = transient_metrics(run)
        detected[d] = steady_state(run.t, run.signal("v"))
    assert m["0.990"]["steady_velocity"] == pytest.approx(m["0.998"]["steady_velocity"], rel=1e-4)
    assert m["0.998"]["settling_time"] > 3 * m["0.990"]["settling_time"]
    assert detected["0.998"].start > detected["0.990"].start + 5
    assert detected["0.998"].mean < detected["0.990"].mean * (1 - 5e-3)


def test_exp3_dip_and_surge_from_the_stations(registry, run_station):
    # the bar comes from each run's resolved station: a virtual bar (hils.obstacle) and a physical one
    # (sim.testbed obstacle_x); the HILS shows the smaller spikes, as in the paper
    from conftest import ROOT

    from hilsplc.analysis.runs import load_run
    from hilsplc.station.spec import load_station

    m = {}
    for name in ("sim-exp3-hils-surface", "sim-exp3-actual-surface"):
        _, _, out = run_station(load_station(ROOT / "stations" / f"{name}.yaml", registry), duration=60.0)
        run = load_run(out)
        m[name] = bar_metrics(run)
        i_in = int(np.argmax(run.signal("x") >= 0.15 - 0.10))
        assert m[name]["bar_x"] == 0.15 and m[name]["t_in"] == run.t[i_in]
        assert m[name]["dip"] > 0 and m[name]["surge"] > 0 and m[name]["t_in"] < m[name]["dip_time"]
        assert m[name]["dip_time"] < m[name]["surge_time"] <= m[name]["t_out"]
    hils, actual = m["sim-exp3-hils-surface"], m["sim-exp3-actual-surface"]
    assert hils["dip"] < actual["dip"] and hils["surge"] < actual["surge"]

"""hilsplc compare: never-steady runs and zero velocity are said, not errors; no figure from a few samples."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hilsplc.analysis.compare import compare
from hilsplc.analysis.runs import load_run
from hilsplc.cli import main

DT = 0.1


def write_run(path: Path, v: np.ndarray, F: float = 5.0) -> Path:
    path.mkdir(parents=True)
    t = np.arange(len(v)) * DT
    rows = "".join(f"{float(ti)!r},{float(F)!r},{float(vi)!r}\n" for ti, vi in zip(t, np.asarray(v, dtype=float)))
    (path / "scan.csv").write_text("t[s],F_hat[N],v[m/s]\n" + rows)
    return path


def growing(n: int = 600) -> np.ndarray:
    """An oscillation that grows to the end: never steady (within 10 % of its final mean) at the end."""
    k = np.arange(n)
    return 0.0156 + 0.001 * (-1.0) ** k * np.exp(k / 60)


def test_a_run_that_never_reaches_steady_state_is_said_and_exits_0(tmp_path, capsys):
    h, a = write_run(tmp_path / "h", growing()), write_run(tmp_path / "a", np.full(600, 0.0156))
    assert main(["compare", str(h), str(a), "--json"]) == 0
    cap = capsys.readouterr()
    data = json.loads(cap.out)
    assert data["steady_reached"] is False and data["hils"]["steady_reached"] is False
    assert data["actual"]["steady_reached"] is True
    assert data["hils"]["average_velocity"] is None and data["average_relative_error"] is None
    assert data["average_absolute_error"] is None and data["error_window"] is None
    assert data["hils"]["max_force_at_dt"] == 5.0  # the row that needs no steady state is kept
    assert "never reaches steady state" in data["warnings"][0] and str(h) in data["warnings"][0]
    assert "WARNING" in cap.err and "never reaches steady state" in cap.err
    assert main(["compare", str(h), str(a)]) == 0
    text = capsys.readouterr().out
    assert "NOT STEADY" in text and "not steady" in text and "HILS never" in text
    error_row = next(line for line in text.splitlines() if line.startswith("Average of relative error"))
    assert error_row.split()[-1] == "-"


def test_no_figure_from_a_one_sample_window(tmp_path):
    # steady (within 10 % of the reference) only over its last 3 scans: before, compare reported the
    # error of those scans as the run's
    v = np.full(600, 0.03)
    v[-3:] = 0.0156 * 1.74
    h, a = load_run(write_run(tmp_path / "h", v)), load_run(write_run(tmp_path / "a", np.full(600, 0.0156)))
    c = compare(h, a, ref_fraction=0.005)
    assert c.steady_hils is not None and c.steady_hils.samples == 3 and not c.steady_hils.reached
    assert not c.steady_reached and c.relative_error is None and c.absolute_error is None and c.v_hils is None
    assert compare(h, a, ref_fraction=0.005, min_samples=3).relative_error == pytest.approx(0.74)


def test_runs_steady_together_too_briefly_give_no_error_figure(tmp_path):
    n = 600
    h = np.full(n, 0.0156)
    a = np.full(n, 0.0156)
    a[:n - 15] = np.linspace(0.0, 0.013, n - 15)  # steady only over its last 15 scans
    late = np.full(n, 0.0156)
    late[n - 5:] = 0.02  # and this one leaves the band 5 scans before the end: never steady
    c = compare(load_run(write_run(tmp_path / "h", h)), load_run(write_run(tmp_path / "a", a)), min_samples=20)
    assert c.relative_error is None and c.overlap is None and "never reaches steady state" in c.warnings[0]
    c = compare(load_run(write_run(tmp_path / "h2", late)), load_run(write_run(tmp_path / "a2", h)))
    assert c.v_hils is None and c.relative_error is None


def test_zero_actual_velocity_reports_the_absolute_error(tmp_path, capsys):
    h, a = write_run(tmp_path / "h", np.full(300, -0.0169)), write_run(tmp_path / "a", np.zeros(300))
    assert main(["compare", str(h), str(a), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["average_relative_error"] is None
    assert data["average_absolute_error"] == pytest.approx(0.0169)
    assert "relative error is undefined" in data["warnings"][0]
    assert main(["compare", str(h), str(a)]) == 0
    text = capsys.readouterr().out
    assert "Average of absolute error" in text and "1.690e-02 m/s" in text


def test_the_relative_error_where_it_is_defined(tmp_path):
    c = compare(load_run(write_run(tmp_path / "h", np.full(300, 0.011))),
                load_run(write_run(tmp_path / "a", np.full(300, 0.010))))
    assert c.steady_reached and c.relative_error == pytest.approx(0.1) and c.absolute_error == pytest.approx(0.001)
    assert c.warnings == ()


def test_a_window_with_too_few_scans_is_a_command_line_error(tmp_path, capsys):
    h, a = write_run(tmp_path / "h", np.full(300, 0.01)), write_run(tmp_path / "a", np.full(300, 0.01))
    assert main(["compare", str(h), str(a), "--window", "5:5.05"]) == 2
    err = capsys.readouterr().err
    assert "holds 1 scans" in err and "--window" in err and str(h) in err
    assert main(["compare", str(h), str(a), "--window", "5:15"]) == 0


def test_the_paper_form_run_is_never_steady(registry, run_station, capsys):
    # Eq. 3 as printed runs away on this soil (docs/physics.md): compare says so rather than
    # quoting an error from the last scan
    from conftest import ROOT

    from hilsplc.station.spec import load_station

    hils = ROOT / "stations/sim-exp1-hils.yaml"
    _, _, h = run_station(load_station(hils, registry, ["blocks.dynamics.form=paper"]), duration=30.0)
    _, _, a = run_station(load_station(ROOT / "stations/sim-exp1-actual.yaml", registry), duration=30.0)
    assert main(["compare", str(h), str(a), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["steady_reached"] is False and data["hils"]["average_velocity"] is None
    assert data["average_relative_error"] is None
    assert data["actual"]["average_velocity"] == pytest.approx(1.556e-2, rel=0.01)

"""Parameter sweeps: every combination runs, each as if with --set, into one table."""
from __future__ import annotations

import csv

import pytest
from conftest import ROOT

from hilsplc.analysis.sweep import Axis, combinations, parse_vary, sweep
from hilsplc.errors import StationError


def test_parse_and_combine():
    a = parse_vary("blocks.dynamics.d=0.990, 0.992,0.994")
    assert a == Axis("blocks.dynamics.d", ("0.990", "0.992", "0.994"))
    b = parse_vary("blocks.command.omega=5,15")
    assert combinations([a, b])[:3] == [("blocks.dynamics.d=0.990", "blocks.command.omega=5"),
                                        ("blocks.dynamics.d=0.990", "blocks.command.omega=15"),
                                        ("blocks.dynamics.d=0.992", "blocks.command.omega=5")]
    with pytest.raises(StationError):
        parse_vary("blocks.dynamics.d")


def test_sweep_runs_every_combination(tmp_path):
    actual = tmp_path / "actual"
    rows_actual = sweep(str(ROOT / "stations/sim-exp1-actual.yaml"), [Axis("station.seed", ("1",))],
                        duration=30.0, out=actual)
    assert rows_actual[0]["ended"] == "duration"
    axes = [Axis("blocks.dynamics.d", ("0.7", "0.99")), Axis("blocks.dynamics.form", ("effective_mass",))]
    rows = sweep(str(ROOT / "stations/sim-exp1-hils.yaml"), axes, duration=30.0, out=tmp_path / "sweep",
                 against=rows_actual[0]["run"], jobs=2)
    table = list(csv.DictReader(open(tmp_path / "sweep" / "sweep.csv")))
    assert [r["run"] for r in table] == [r["run"] for r in rows]
    assert [r["blocks.dynamics.d"] for r in table] == ["0.7", "0.99"]
    assert all(r["ended"] == "duration" and r["scans"] == "300" for r in table)
    # d = 0.99 settles and tracks the actual run; d = 0.7 oscillates far beyond it
    stable, unstable = float(table[1]["relative_error"]), float(table[0]["max_abs_v"])
    assert stable < 0.05
    assert unstable > 5 * 1.56e-2
    # the table flags the run that diverged: max |v| beyond 3 x the rim speed (hilsplc.analysis.divergence)
    assert [r["diverged"] for r in table] == ["True", "False"]
    assert float(table[1]["steady_velocity"]) == pytest.approx(1.556e-2, rel=0.01)


@pytest.mark.slow
def test_sweep_command_line(tmp_path):
    import subprocess
    import sys
    out = tmp_path / "sw"
    r = subprocess.run([sys.executable, "-m", "hilsplc", "sweep", str(ROOT / "stations/sim-exp4-hils-w5.yaml"),
                        "--vary", "blocks.dynamics.d=0.990,0.994", "--duration", "5", "--out", str(out), "--jobs", "1"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "0.990" in r.stdout and (out / "sweep.csv").exists()
    assert len(list(out.glob("00?-d=*"))) == 2
    bad = subprocess.run([sys.executable, "-m", "hilsplc", "sweep", str(ROOT / "stations/sim-exp4-hils-w5.yaml"),
                          "--vary", "blocks.dynamics.d=0.990,1.5", "--out", str(tmp_path / "bad")],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "--set blocks.dynamics.d=1.5: blocks.dynamics.d: must be at most 1.0" in bad.stderr
    assert not (tmp_path / "bad").exists()  # nothing ran


def test_a_stop_request_cancels_the_runs_not_started_and_writes_the_table(tmp_path):
    axes = [Axis("station.seed", tuple(str(k) for k in range(12)))]
    asked = []

    def should_stop() -> bool:
        asked.append(1)
        return True  # as if Ctrl-C came at once

    rows = sweep(str(ROOT / "stations/sim-exp1-hils.yaml"), axes, duration=20.0, out=tmp_path / "s", jobs=1,
                 should_stop=should_stop)
    assert asked and len(rows) == 12
    ended = [r["ended"] for r in rows]
    assert "not run" in ended and ended.count("duration") < 12  # the queue was cancelled
    table = list(csv.DictReader((tmp_path / "s" / "sweep.csv").open()))
    assert [r["ended"] for r in table] == ended and table[-1]["station.seed"] == "11"


# ---- grids -----------------------------------------------------------------------------------
def test_a_grid_gives_exact_decimal_labels_and_keeps_its_unit():
    assert parse_vary("blocks.dynamics.d=0.990:0.998:0.002").values == ("0.990", "0.992", "0.994", "0.996", "0.998")
    assert parse_vary("blocks.command.omega=5:15:5 deg/s").values == ("5 deg/s", "10 deg/s", "15 deg/s")
    assert parse_vary("x.y.z=0.1:0.3:0.1").values == ("0.1", "0.2", "0.3")  # no 0.30000000000000004
    assert parse_vary("x.y.z=1e-3:3e-3:1e-3").values == ("0.001", "0.002", "0.003")
    assert parse_vary("x.y.z=2:2:1").values == ("2",)
    assert parse_vary("x.y.z=1:2,3").values == ("1:2", "3")  # a list is a list


@pytest.mark.parametrize("text, why", [
    ("x.y.z=0:1:0", "the step must be positive, got 0"),
    ("x.y.z=0:1:-0.5", "the step must be positive"),
    ("x.y.z=1:0:0.5", "the stop 0 is below the start 1"),
    ("x.y.z=0.990:0.999:0.002", "the step 0.002 does not divide 0.999 - 0.990 (the last value would be 0.998"),
    ("x.y.z=0:1:0.00001", "100001 values: at most 10000 in one grid"),
])
def test_a_bad_grid_says_what_is_wrong_with_it(text, why):
    from hilsplc.errors import UsageError
    with pytest.raises(UsageError) as exc:
        parse_vary(text)
    assert str(exc.value).startswith(f"--vary {text}: ") and why in str(exc.value)


def test_too_many_combinations_are_refused_before_anything_runs():
    from hilsplc.errors import UsageError
    axes = [parse_vary("a.b.c=1:1000:1"), parse_vary("a.b.d=1:101:1")]
    with pytest.raises(UsageError, match="101000 combinations: at most 100000 runs"):
        combinations(axes)


# ---- resume ----------------------------------------------------------------------------------
def table_of(path):
    """The rows of a sweep.csv, with each run directory by its name (two sweeps' tables compare equal)."""
    rows = list(csv.DictReader(open(path)))
    for r in rows:
        r["run"] = r["run"].rsplit("/", 1)[-1]
    return rows


def test_a_sweep_stopped_halfway_resumes_without_rerunning_what_finished(tmp_path):
    station = str(ROOT / "stations/sim-exp4-hils-w5.yaml")
    axes = [parse_vary("blocks.dynamics.d=0.990:0.998:0.002")]
    whole = sweep(station, axes, duration=15.0, out=tmp_path / "whole", jobs=1)
    assert all(r["ended"] == "duration" for r in whole)
    done = []
    part = sweep(station, axes, duration=15.0, out=tmp_path / "part", jobs=1, should_stop=lambda: len(done) >= 2,
                 on_done=lambda i, row: done.append(i))
    assert [r["ended"] for r in part] == ["duration"] * 2 + ["not run"] * 3
    finished = sorted((tmp_path / "part").glob("00[01]-*"))
    stamps = {p: [(f.name, f.stat().st_mtime_ns) for f in sorted(p.iterdir())] for p in finished}
    # a run cut off with no final summary (as if killed): set aside, and run again
    broken = tmp_path / "part" / "002-d=0.994"
    broken.mkdir()
    (broken / "summary.json").write_text('{"ended": null}')
    ran = []
    resumed = sweep(station, axes, duration=15.0, out=tmp_path / "part", jobs=1, resume=True,
                    on_done=lambda i, row: ran.append(i))
    assert sorted(ran) == [0, 1, 2, 3, 4] and [r["ended"] for r in resumed] == ["duration"] * 5
    assert table_of(tmp_path / "part" / "sweep.csv") == table_of(tmp_path / "whole" / "sweep.csv")  # values exactly
    assert {p: [(f.name, f.stat().st_mtime_ns) for f in sorted(p.iterdir())] for p in finished} == stamps
    assert (tmp_path / "part" / "002-d=0.994.partial" / "summary.json").read_text() == '{"ended": null}'


def test_resuming_another_sweep_is_refused(tmp_path):
    from hilsplc.errors import UsageError
    station = str(ROOT / "stations/sim-exp4-hils-w5.yaml")
    sweep(station, [parse_vary("blocks.dynamics.d=0.990")], duration=2.0, out=tmp_path / "s", jobs=1)
    with pytest.raises(UsageError, match=r"--resume: .* holds another sweep: its axes, duration differ"):
        sweep(station, [parse_vary("blocks.dynamics.d=0.992")], duration=3.0, out=tmp_path / "s", jobs=1,
              resume=True)


def test_complete_record_needs_a_final_summary_of_the_same_point(tmp_path):
    from hilsplc.analysis.sweep import complete_record
    run = tmp_path / "r"
    run.mkdir()
    (run / "scan.csv").write_text("t[s],v[m/s]\n0.0,0.0\n")
    for summary, ok in ((None, False), ('{"ended": null, "overrides": ["a=1"]}', False),
                        ('{"ended": "stopped", "overrides": ["a=1"]}', False),
                        ('{"ended": "duration", "overrides": ["a=2"]}', False),
                        ('{"ended": "fault", "fault": {"component": "record"}, "overrides": ["a=1"]}', False),
                        ('{"ended": "fault", "fault": {"component": "blocks.guard"}, "overrides": ["a=1"]}', True),
                        ('{"ended": "duration", "overrides": ["a=1"]}', True)):
        if summary is not None:
            (run / "summary.json").write_text(summary)
        assert (complete_record(run, ["a=1"]) is not None) is ok, summary


# ---- plots and the command line -----------------------------------------------------------------
def test_plots_go_beside_the_table_and_mark_diverged_runs(tmp_path):
    from hilsplc.analysis.sweep_plot import plot_sweep
    axes = [parse_vary("blocks.dynamics.d=0.7,0.99"), parse_vary("blocks.dynamics.form=effective_mass,paper"),
            parse_vary("station.seed=1")]
    rows = [{"blocks.dynamics.d": d, "blocks.dynamics.form": f, "station.seed": "1", "steady_velocity": 0.0155 + k,
             "max_abs_v": 0.02 * (k + 1), "diverged": f == "paper", "relative_error": None}
            for k, (d, f) in enumerate((d, f) for d in ("0.7", "0.99") for f in ("effective_mass", "paper"))]
    paths = plot_sweep(tmp_path, axes, rows, against=True)
    assert paths == [tmp_path / "sweep-steady_velocity.png", tmp_path / "sweep-max_abs_v.png"]  # no figure, no plot
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in paths)
    text = plot_sweep(tmp_path, [parse_vary("station.name=a,b")], [{"station.name": "a", "max_abs_v": 1.0}])
    assert text == [tmp_path / "sweep-max_abs_v.png"]  # a key whose values are no numbers: in sweep order


def test_without_matplotlib_the_plot_is_skipped_and_says_how_to_get_it(tmp_path, monkeypatch):
    import sys

    from hilsplc.analysis.sweep_plot import plot_sweep
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.delitem(sys.modules, "matplotlib.figure", raising=False)
    monkeypatch.delitem(sys.modules, "matplotlib.backends.backend_agg", raising=False)
    why = plot_sweep(tmp_path, [parse_vary("a.b.c=1")], [{"a.b.c": "1", "max_abs_v": 1.0}])
    assert why == "plots skipped: matplotlib is not installed (pip install 'hilsplc[plot]')"
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_the_command_line_grid_shows_progress_draws_and_resumes(tmp_path, capsys):
    from hilsplc.cli import main
    from hilsplc.scan.stop import StopRequest
    out = tmp_path / "sw"
    cmd = ["sweep", str(ROOT / "stations/sim-exp4-hils-w5.yaml"), "--vary", "blocks.command.omega=5:10:5 deg/s",
           "--duration", "12", "--jobs", "1"]
    assert main(cmd + ["--out", str(out)], stop=StopRequest()) == 0
    first = capsys.readouterr()
    assert "[1/2] 000-omega=5_deg_s: duration" in first.err and "[2/2] 001-omega=10_deg_s: duration" in first.err
    assert (out / "sweep-steady_velocity.png").exists() and "plots: " in first.out
    assert main(cmd + ["--out", str(out)], stop=StopRequest()) == 2
    assert f"--resume {out} goes on with the sweep it holds" in capsys.readouterr().err
    assert main(cmd + ["--resume", str(out)], stop=StopRequest()) == 0
    assert capsys.readouterr().out.splitlines()[1:3] == first.out.splitlines()[1:3]
    assert main(cmd + ["--resume", str(tmp_path)], stop=StopRequest()) == 2
    assert "is no sweep directory (it has no sweep.json)" in capsys.readouterr().err


def test_axis_values_give_every_value_once_with_the_others_at_their_first():
    from hilsplc.analysis.sweep import Axis, axis_values
    axes = [Axis("a", ("1", "2", "3")), Axis("b", ("x", "y"))]
    assert axis_values(axes) == [("a=1", "b=x"), ("a=2", "b=x"), ("a=3", "b=x"), ("a=1", "b=y")]


def test_a_bad_value_of_a_later_axis_fails_the_sweep_before_anything_runs(tmp_path):
    from hilsplc.cli import main
    from hilsplc.scan.stop import StopRequest
    out = tmp_path / "bad"
    assert main(["sweep", str(ROOT / "stations/sim-exp4-hils-w5.yaml"), "--vary", "blocks.dynamics.d=0.990,0.994",
                 "--vary", "blocks.dynamics.F_D=4 N,-1 kg", "--duration", "1", "--out", str(out)],
                stop=StopRequest()) == 2
    assert not out.exists()


def test_values_that_conflict_only_together_end_as_that_combinations_error_row(tmp_path):
    from hilsplc.cli import main
    from hilsplc.scan.stop import StopRequest
    out = tmp_path / "sw"
    assert main(["sweep", str(ROOT / "stations/sim-exp4-hils-w5.yaml"), "--set", "blocks.dynamics.form=adaptive",
                 "--vary", "blocks.dynamics.d_min=0.9,0.99", "--vary", "blocks.dynamics.d_max=0.999,0.95",
                 "--duration", "1", "--out", str(out), "--jobs", "1"], stop=StopRequest()) == 0
    with open(out / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    ended = {(r["blocks.dynamics.d_min"], r["blocks.dynamics.d_max"]): r["ended"] for r in rows}
    assert ended[("0.99", "0.95")] == "error" and ended[("0.9", "0.999")] == "duration"
    bad = next(r for r in rows if r["ended"] == "error")
    assert "d_min (0.99) must not exceed d_max (0.95)" in bad["reason"]


def test_a_diverged_run_without_the_figure_is_still_marked():
    """A run that diverged has no steady velocity: its red cross stands at the bottom of the axes, at its d."""
    from hilsplc.analysis.sweep import parse_vary
    from hilsplc.analysis.sweep_plot import sweep_figures
    rows = [{"blocks.dynamics.d": d, "steady_velocity": v, "diverged": v is None}
            for d, v in (("0.7", None), ("0.99", 0.0155), ("0.994", 0.0156))]
    (metric, fig), = sweep_figures([parse_vary("blocks.dynamics.d=0.7,0.99,0.994")], rows)
    crosses = [line for line in fig.axes[0].get_lines() if line.get_marker() == "x"]
    assert metric == "steady_velocity" and len(crosses) == 1
    assert list(crosses[0].get_xdata()) == [0.7] and list(crosses[0].get_ydata()) == [0.04]  # axes fraction

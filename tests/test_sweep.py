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
    stable, unstable = float(table[1]["relative_error"]), float(table[0]["v_max"])
    assert stable < 0.05
    assert unstable > 5 * 1.56e-2
    # the table flags the run that diverged: max |v| beyond 3 x its last-10 s mean
    assert [r["diverged"] for r in table] == ["True", "False"]
    assert float(table[1]["steady_velocity"]) == pytest.approx(1.556e-2, rel=0.01)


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

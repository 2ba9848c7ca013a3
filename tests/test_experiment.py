"""hilsplc experiment: every run of an experiment, its table from compare and metrics, its figures."""
from __future__ import annotations

import csv
import importlib.util
import json
import subprocess
import sys

import pytest
from conftest import ROOT

from hilsplc.analysis.compare import compare
from hilsplc.analysis.experiments import figures
from hilsplc.analysis.experiments.catalog import EXPERIMENTS, STATIONS
from hilsplc.analysis.experiments.runner import run_experiments
from hilsplc.analysis.experiments.tables import experiment_table
from hilsplc.analysis.metrics import bar_metrics, transient_metrics
from hilsplc.analysis.runs import load_run
from hilsplc.cli import main
from hilsplc.errors import UsageError

SHORT = ("scan.duration=12",)  # long enough for the last-10 s window of the metrics


@pytest.fixture(scope="module")
def exp1(tmp_path_factory):
    out = tmp_path_factory.mktemp("exp1") / "report"
    return out, run_experiments("exp1", out, overrides=SHORT, workers=1)


def png_ok(path):
    import matplotlib.image
    image = matplotlib.image.imread(path)
    return image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100


@pytest.mark.slow
def test_exp1_table_is_compare_on_the_same_runs(exp1):
    out, outcome = exp1
    c = compare(load_run(out / "hils"), load_run(out / "actual"))
    rows = {r["quantity"].split(" [")[0]: r for r in outcome.tables["exp1"].rows}
    assert rows["average velocity at steady state"]["hils"] == c.v_hils
    assert rows["average velocity at steady state"]["actual"] == c.v_actual
    assert rows["average of relative error"]["hils"] == c.relative_error
    assert rows["maximum driving force at t = dt"]["hils"] == c.f_max_hils
    assert rows["maximum driving force at t = dt"]["paper_hils"] == 25.02
    text = (out / "table2.txt").read_text()
    assert c.table().splitlines()[1] in text and "5.39 %" in text  # ours beside the paper's
    data = json.loads((out / "table2.json").read_text())
    assert data["rows"][0]["hils"] == c.v_hils and data["paper"]["v_hils"] == 1.58e-2
    table = list(csv.DictReader(open(out / "table2.csv")))
    assert float(table[2]["actual"]) == c.f_max_actual


def test_exp1_figures_decode_with_units_and_every_run_in_the_legend(exp1):
    out, outcome = exp1
    assert [p.name for p in outcome.figures["exp1"]] == ["velocity.png", "force.png", "slip_sinkage.png"]
    assert all(png_ok(p) for p in outcome.figures["exp1"])
    series = [figures.Series(r.label, r.role, r.group, load_run(out / r.key)) for r in EXPERIMENTS["exp1"].runs]
    fig = figures.velocity(series)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "time t [s]" and ax.get_ylabel() == "velocity v [m/s]"
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["HILS", "actual"]
    assert [line.get_linestyle() for line in ax.get_lines()] == ["-", "--"]
    assert figures.force(series).axes[0].get_ylabel() == "traction force F_hat [N]"
    slip_ax, sink_ax = figures.slip_sinkage(series).axes
    assert sink_ax.get_ylabel() == "sinkage [mm]" and "[-]" in slip_ax.get_ylabel()
    # the slip without a slip signal: 1 - v / (r omega) with r = 0.10 m of the station, ~0.11 at steady state
    s = figures.slip(series[1].run)
    assert s is not None and s[-1] == pytest.approx(1 - series[1].run.columns["v"][-1]
                                                    / (0.10 * series[1].run.columns["omega"][-1]))


@pytest.mark.slow
def test_exp3_and_exp4_tables_are_the_metrics(tmp_path):
    out = tmp_path / "all"
    outcome = run_experiments("all", out, overrides=("scan.duration=20",), workers=2, figures=False)
    bar = outcome.tables["exp3"].rows
    assert [(r["condition"], r["role"]) for r in bar][:2] == [("surface", "HILS"), ("surface", "actual")]
    m = bar_metrics(load_run(out / "exp3/hils-surface"))
    assert bar[0]["dip"] == m["dip"] and bar[0]["surge"] == m["surge"] and m["dip"] > 0
    grid = outcome.tables["exp4"].rows
    assert [(r["omega"], r["d"]) for r in grid[:6]] == [(5.0, 0.990), (5.0, 0.992), (5.0, 0.994), (5.0, 0.996),
                                                       (5.0, 0.998), (5.0, None)]
    for r, key in ((grid[0], "hils-w5-d0.990"), (grid[5], "actual-w5"), (grid[10], "hils-w15-d0.998")):
        assert r["steady_velocity"] == transient_metrics(load_run(out / "exp4" / key))["steady_velocity"]
    d998 = json.loads((out / "exp4/hils-w15-d0.998/summary.json").read_text())
    assert d998["resolved_station"]["blocks"]["dynamics"]["d"] == 0.998  # the grid's own override
    loads = outcome.tables["exp2"].rows
    assert [r["load"] for r in loads] == ["3.9", "9.8", "19.6", "28.4", "38.3", "46.1"]
    assert loads[0]["v_ss_hils"] == transient_metrics(load_run(out / "exp2/hils-3.9"))["steady_velocity"]
    assert all((out / e / f"{EXPERIMENTS[e].table}.csv").exists() for e in EXPERIMENTS)
    assert not list(out.rglob("*.png"))


@pytest.mark.slow
def test_the_grid_and_bar_figures(tmp_path):
    out = tmp_path / "e3"
    outcome = run_experiments("exp3", out, overrides=("scan.duration=20",), workers=2)
    assert [p.name for p in outcome.figures["exp3"]] == ["bar.png", "force.png"] and all(map(png_ok,
                                                                                            outcome.figures["exp3"]))
    series = [figures.Series(r.label, r.role, r.group, load_run(out / r.key)) for r in EXPERIMENTS["exp3"].runs]
    ax = figures.bar(series).axes[0]
    assert ax.get_xlabel() == "carriage position x [m]" and ax.get_title() == "surface"
    assert {"HILS surface", "actual surface", "bar"} <= {t.get_text() for t in ax.get_legend().get_texts()}
    grid = figures.grid([figures.Series(f"HILS d = {d}", "hils", f"w{w}", series[0].run)
                         for w in (5, 15) for d in (0.99, 0.992)]
                        + [figures.Series("actual", "actual", f"w{w}", series[1].run) for w in (5, 15)])
    assert len([a for a in grid.axes if a.get_visible()]) == 4
    assert grid.axes[3].get_title() == "omega = 15 deg/s, d = 0.992"


def test_a_stop_cancels_the_runs_not_started_and_still_writes_the_table(tmp_path):
    calls = iter([False])
    outcome = run_experiments("exp1", tmp_path / "r", overrides=SHORT, workers=1, figures=False,
                              should_stop=lambda: next(calls, True))
    assert set(outcome.rows["exp1"]) == {"hils"}
    assert (tmp_path / "r/hils/scan.csv").exists() and not (tmp_path / "r/actual").exists()
    text = (tmp_path / "r/table2.txt").read_text()
    assert "not run: HILS duration, actual not run" in text
    table = experiment_table(EXPERIMENTS["exp1"], tmp_path / "r", outcome.rows["exp1"])
    assert table.rows == []


def test_bad_overrides_and_directories_fail_before_anything_runs(tmp_path, capsys):
    with pytest.raises(UsageError, match="exp1 actual: .*blocks.dynamics"):
        run_experiments("exp1", tmp_path / "x", overrides=("blocks.dynamics.d=0.99",))
    assert not (tmp_path / "x").exists()
    with pytest.raises(UsageError, match="exp3: the tables and figures read scan.csv"):
        run_experiments("exp3", tmp_path / "x", overrides=("record.format=mcap",))
    (tmp_path / "full").mkdir()
    (tmp_path / "full/keep").write_text("x")
    assert main(["experiment", "exp1", "--out", str(tmp_path / "full")]) == 2
    assert "--out: report directory" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["experiment", "exp9"])
    assert exc.value.code == 2


def test_without_matplotlib_the_tables_are_still_written(tmp_path, monkeypatch, capsys):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "matplotlib" else real(name, *a))
    assert main(["experiment", "exp1", "--set", SHORT[0], "--out", str(tmp_path / "r"), "--jobs", "1"]) == 1
    out, err = capsys.readouterr()
    assert "pip install 'hilsplc[plot]'" in err and "Average velocity at steady state" in out
    assert (tmp_path / "r/table2.json").exists() and not list((tmp_path / "r").glob("*.png"))


@pytest.mark.slow
def test_the_command_line_prints_the_tables_and_where_the_figures_are(tmp_path):
    out = tmp_path / "cli"
    r = subprocess.run([sys.executable, "-m", "hilsplc", "experiment", "exp1", "--set", SHORT[0], "--out", str(out)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert "Maximum driving force at t = dt" in r.stdout
    assert f"exp1: figures in {out}: velocity.png, force.png, slip_sinkage.png" in r.stdout
    assert "[2/2] exp1 " in r.stderr  # the progress, a line per run off a terminal


def doc_tool():
    spec = importlib.util.spec_from_file_location("make_experiments_doc", ROOT / "tools/make_experiments_doc.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_docs_experiments_was_generated_from_the_current_sources():
    tool, text = doc_tool(), (ROOT / "docs/experiments.md").read_text()
    assert f"<!-- sources digest: {tool.digest()} -->" in text, \
        "docs/experiments.md was generated from other stations or code: run python tools/make_experiments_doc.py"
    assert STATIONS / "sim-exp4-hils-w15.yaml" in tool.sources()
    figures = [line.split("](")[1].rstrip(")") for line in text.splitlines() if line.startswith("![")]
    assert len(figures) == sum(len(e.figures) for e in EXPERIMENTS.values())
    assert all(png_ok(ROOT / "docs" / f) for f in figures)


def test_docs_experiments_table2_is_a_fresh_run(tmp_path):
    outcome = run_experiments("exp1", tmp_path / "r", workers=1, figures=False)
    text = (ROOT / "docs/experiments.md").read_text()
    lines = doc_tool().markdown_table(outcome.tables["exp1"])
    assert len(lines) == 5
    for line in lines:
        assert line in text, line


def test_a_figure_that_cannot_be_drawn_is_named_and_the_others_are_drawn(tmp_path):
    exp = EXPERIMENTS["exp4"]
    for r in exp.runs:  # records without the velocity the grid draws
        (tmp_path / r.key).mkdir()
        (tmp_path / r.key / "scan.csv").write_text("t[s],F_hat[N]\n0.0,1.0\n0.1,2.0\n")
    rows = {"exp4": {r.key: {"ended": "duration"} for r in exp.runs}}
    paths, errors = figures.draw_experiments([exp], {"exp4": tmp_path}, rows, workers=1)
    assert paths == {"exp4": []}
    assert errors == [f"exp4: figure {tmp_path / 'grid.png'} not drawn: KeyError: 'v'"]


def test_the_docs_claims_are_the_declared_ones_and_the_readme_rows_are_theirs():
    """Every claim of docs/experiments.md and the README's experiment rows is a declared claim, printed with the
    verdict docs/experiments/claims.json records (which the slow test below re-evaluates on fresh runs)."""
    from hilsplc.analysis.experiments.claims import CLAIMS, render
    tool = doc_tool()
    findings = json.loads((ROOT / "docs/experiments/claims.json").read_text())
    assert [(f["id"], f["text"], f["paper"]) for f in findings] == [(c.id, c.text, c.paper) for c in CLAIMS]
    doc = (ROOT / "docs/experiments.md").read_text()
    claim_lines = [line for line in doc.splitlines() if line.startswith("- **Holds**") or
                   line.startswith("- **Does not hold**")]
    assert claim_lines == [render(f) for f in findings]
    readme = (ROOT / "README.md").read_text()
    assert tool.readme_block(findings) in readme
    for f in findings:  # a README row says what the claim's verdict is, never the opposite
        if f["readme"]:
            assert f"{'holds' if f['holds'] else 'does not hold'}: {f['text']}" in readme


def test_the_claims_paper_fit_runs_are_the_commands():
    from hilsplc.analysis.experiments.claims import RUN_SETS
    from hilsplc.cli.analysis_commands import soil_overrides
    for exp in ("exp1", "exp2"):
        assert RUN_SETS[f"{exp}-paper-fit"] == (exp, tuple(soil_overrides(exp, "paper-fit")))


@pytest.mark.slow
def test_every_claim_of_the_docs_holds_as_printed_on_fresh_runs(tmp_path):
    """The doc test of the claims: every run set run afresh, every claim evaluated; a verdict or its numbers that
    differ from what docs/experiments.md prints fail (rerun python tools/make_experiments_doc.py)."""
    from hilsplc.analysis.experiments.claims import evaluate, gather
    findings = json.loads((ROOT / "docs/experiments/claims.json").read_text())
    fresh = [f.as_dict() for f in evaluate(gather(tmp_path, workers=2))]
    assert [(f["id"], f["holds"], f["evidence"]) for f in fresh] == \
        [(f["id"], f["holds"], f["evidence"]) for f in findings]

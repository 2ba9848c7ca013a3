"""hilsplc.analysis.limits and the commands' --limit: PASS/FAIL per limit, exit 1 when one fails."""
from __future__ import annotations

import json

import numpy as np
import pytest

from hilsplc.analysis.limits import parse_limit, report, verdict
from hilsplc.cli import main
from hilsplc.errors import UsageError


@pytest.mark.parametrize("text, values, passed", [
    ("rel_error<=5%", {"relative_error": 0.049}, True),
    ("rel_error<=5%", {"relative_error": 0.051}, False),
    ("rel_error<5%", {"relative_error": 0.05}, False),
    ("v_ss=1.56e-2+-10%", {"steady_velocity": 1.70e-2}, True),
    ("v_ss=1.56e-2+-10%", {"steady_velocity": 1.73e-2}, False),
    ("v_ss=1.56e-2+-1e-3", {"steady_velocity": 1.65e-2}, True),
    ("v_ss_difference=0+-5%", {"v_ss_difference": -0.049}, True),   # around 0: the fraction itself
    ("v_ss_difference=0+-5%", {"v_ss_difference": 0.051}, False),
    ("v_hils=v_actual+-1%", {"v_hils": 1.56e-2, "v_actual": 1.57e-2}, True),
    ("v_hils=v_actual+-1%", {"v_hils": 1.50e-2, "v_actual": 1.57e-2}, False),
    ("f_max_hils>f_max_actual", {"f_max_hils": 22.1, "f_max_actual": 4.6}, True),
    ("diverged=no", {"diverged": False}, True),
    ("diverged=no", {"diverged": True}, False),
    ("overshoot>=0", {"overshoot": None}, False),              # not measured never passes
    ("overshoot>=0", {"overshoot": float("nan")}, False),
    ("v_hils=v_actual+-1%", {"v_hils": 1.0, "v_actual": None}, False),
])
def test_a_limit_passes_only_what_meets_it(text, values, passed):
    v = parse_limit(text).check(values)
    assert v.passed is passed, v.why
    assert v.word == ("PASS" if passed else "FAIL")
    assert v.as_dict()["limit"] == text


@pytest.mark.parametrize("text, message", [
    ("rel_error", "expected KEY<=BOUND"), ("rel_error<=", "one comparison only"),
    ("rel_error<=5x", "neither a number nor a key"), ("v=1+-x", "tolerance 'x' must be a number"),
    ("v=1+--2", "must be a number >= 0"), ("diverged<=no", "compares with = only"), ("v<=inf", "not a finite"),
    ("v<=<3", "one comparison only"),
])
def test_bad_limits_say_what_is_wrong(text, message):
    with pytest.raises(UsageError, match=message) as exc:
        parse_limit(text)
    assert exc.value.option == "--limit"


def test_the_overall_verdict_and_report():
    vs = [parse_limit("a<=1").check({"a": 0.5}), parse_limit("b>=2").check({"b": 1.0})]
    assert verdict(vs) == "FAIL" and verdict(vs[:1]) == "PASS" and verdict([]) == "-"
    text = report(vs)
    assert "PASS  a<=1" in text and "FAIL  b>=2" in text and "1 is not >= 2" in text
    assert text.endswith("verdict: FAIL (1 of 2 limits failed)")


def _run(path, v, omega=0.1745):
    path.mkdir()
    t = np.arange(len(v)) * 0.1
    rows = "".join(f"{float(a)!r},{float(b)!r},{omega!r},{float(c)!r}\n" for a, b, c in zip(t, v, np.cumsum(v) * 0.1))
    (path / "scan.csv").write_text("t[s],v[m/s],omega[rad/s],F_hat[N]\n" + rows)
    (path / "summary.json").write_text(json.dumps({"resolved_station": {"devices": {
        "testbed": {"type": "sim.testbed", "r": 0.1}}}, "ended": "duration"}))
    return path


def test_compare_and_metrics_exit_1_on_a_failed_limit_and_carry_the_verdicts(tmp_path, capsys):
    hils = _run(tmp_path / "h", np.full(300, 0.0156))
    actual = _run(tmp_path / "a", np.full(300, 0.0157))
    assert main(["compare", str(hils), str(actual), "--limit", "rel_error<=1%"]) == 0
    assert "PASS  rel_error<=1%" in capsys.readouterr().out
    assert main(["compare", str(hils), str(actual), "--limit", "rel_error<=0.5%", "--json"]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert doc["verdict"] == "FAIL" and doc["limits"][0]["verdict"] == "FAIL"
    assert doc["limits"][0]["value"] == pytest.approx(1 / 157, rel=1e-6)
    assert main(["compare", str(hils), str(actual)]) == 0  # no limit: a result, exit 0
    assert main(["compare", str(hils), str(actual), "--limit", "v_ss<=1"]) == 2  # compare has no v_ss
    assert "compare has no 'steady_velocity'" in capsys.readouterr().err
    assert main(["metrics", str(hils), str(actual), "--limit", "v_ss=0.0156+-0.5%", "--json"]) == 1
    rows = json.loads(capsys.readouterr().out)
    assert [r["verdict"] for r in rows] == ["PASS", "FAIL"]
    assert main(["metrics", str(hils), "--limit", "diverged=no"]) == 0
    assert "PASS  diverged=no" in capsys.readouterr().out


def test_an_experiment_limit_on_no_key_fails_before_anything_runs(tmp_path, capsys):
    assert main(["experiment", "exp1", "--limit", "v_ss_hils<=1", "--out", str(tmp_path / "x")]) == 2
    assert "the table2 table has no 'v_ss_hils'" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_an_experiment_judges_its_rows_and_exits_1_when_one_fails(tmp_path, capsys):
    short = ["--set", "scan.duration=20", "--no-figures", "--jobs", "1"]
    assert main(["experiment", "exp1", *short, "--out", str(tmp_path / "a")]) == 0  # the paper's bands hold
    out = capsys.readouterr().out
    assert "PASS  average of relative error: PASS relative_error<=5.39%" in out and "verdict: PASS (3 rows)" in out
    assert main(["experiment", "exp1", *short, "--limit", "rel_error<=0.001%", "--out", str(tmp_path / "b")]) == 1
    out = capsys.readouterr().out
    assert "FAIL  average of relative error:" in out and "FAIL rel_error<=0.001%" in out
    doc = json.loads((tmp_path / "b/table2.json").read_text())
    assert doc["verdict"] == "FAIL"
    error_row = doc["rows"][1]
    assert error_row["verdict"] == "FAIL" and [v["limit"] for v in error_row["limits"]] == [
        "relative_error<=5.39%", "rel_error<=0.001%"]
    assert main(["experiment", "exp1", *short, "--no-paper-limits", "--out", str(tmp_path / "c")]) == 0
    assert json.loads((tmp_path / "c/table2.json").read_text())["verdict"] is None  # nothing judged


def test_the_exp3_table_fails_the_paper_band_where_the_hils_surge_is_larger(tmp_path):
    """The paper's 'no large spikes' as a per-row limit: the half-buried HILS surge exceeds the actual one."""
    from hilsplc.analysis.experiments import run_experiments
    outcome = run_experiments("exp3", tmp_path / "r", figures=False, workers=2)
    rows = {(r["condition"], r["role"]): r for r in outcome.tables["exp3"].rows}
    assert rows[("half-buried", "HILS")]["verdict"] == "FAIL"
    assert rows[("surface", "HILS")]["verdict"] == "PASS"
    assert "verdict" in [c[0] for c in outcome.tables["exp3"].columns]
    assert "bar: verdict FAIL (1 of 4 rows failed)" in outcome.tables["exp3"].as_text()

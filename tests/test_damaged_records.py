"""The analysis tools never print a wrong number: damaged records, generated (hypothesis), through ``main([...])``.

A real short run (and its "actual" run) is recorded once; each example copies it, damages it (rows
dropped, duplicated or swapped, bytes cut or flipped, header cells changed, summary and status values
of the wrong type or invalid, whole files replaced by ``null``, a list, nothing, a directory) and runs
``compare``, ``metrics``, ``plot``, ``replay`` and ``status`` on it in this process. Each must either
exit 0 with the same output as on the undamaged record (paths aside: the damage was harmless), or
exit 2 with one line ``hilsplc: error: ...`` naming a file of the damaged run: never a traceback,
another exit status, or other numbers. ``sweep --resume`` over a damaged point, and ``--against`` a
damaged run, are checked the same way (fewer examples: each runs a sweep).
"""
from __future__ import annotations

import contextlib
import io
import json
import shutil
from pathlib import Path

import pytest
from conftest import ROOT
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hilsplc.analysis.runs import load_run
from hilsplc.cli import main
from hilsplc.scan.stop import StopRequest

EXP1 = str(ROOT / "stations" / "sim-exp1-hils.yaml")
ACTUAL = str(ROOT / "stations" / "sim-exp1-actual.yaml")


def index(data: st.DataObject, low: int, n: int) -> int:
    """A position from ``low`` to ``n - 1``, drawn with the same constraints whatever ``n`` is: a damaged
    file's size can change from one run to the next (a summary holds wall times), and hypothesis replays a
    case only when each draw has the constraints it had (else FlakyStrategyDefinition)."""
    return low + data.draw(st.integers(0, 2**20)) % max(n - low, 1)


def cli(*args: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args), stop=StopRequest())
        except SystemExit as exc:  # argparse
            code = int(exc.code or 0)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    d = tmp_path_factory.mktemp("damaged")
    for station, name in ((EXP1, "hils"), (ACTUAL, "actual")):
        code, _, err = cli("run", station, "--duration", "3", "--out", str(d / name), "-q")
        assert code == 0, err
    return d


TOOLS = {  # name -> the arguments, given the damaged run directory, the actual run and a scratch directory
    "compare": lambda run, actual, tmp: ["compare", str(run), str(actual)],
    "metrics": lambda run, actual, tmp: ["metrics", str(run), "--window", "1", "--json"],
    "plot": lambda run, actual, tmp: ["plot", str(run), "--signal", "v,F_hat", "-o", str(tmp / "p.png")],
    "replay": lambda run, actual, tmp: ["replay", str(run), "--out", str(tmp / "replayed")],
    "status": lambda run, actual, tmp: ["status", str(run), "--json"],
}


def _normal(text: str, run: Path, tmp: Path) -> str:
    return text.replace(str(tmp), "TMP").replace(str(run), "RUN")


def outcome(tool: str, run: Path, actual: Path, tmp: Path) -> tuple[int, str, str]:
    tmp.mkdir(parents=True, exist_ok=True)
    code, out, err = cli(*TOOLS[tool](run, actual, tmp))
    if tool == "status":  # the time it was last updated is not a number of the record
        out = "\n".join(line for line in out.splitlines() if '"updated"' not in line)
    return code, _normal(out, run, tmp), err


def held(tool: str, got: tuple[int, str, str], want: tuple[int, str, str], run: Path) -> list[str]:
    """What is wrong with ``got`` (empty when it is the undamaged output, or a one-line refusal naming a file)."""
    code, out, err = got
    problems = []
    if "Traceback" in err:
        problems.append("a traceback")
    if code == 0:
        if out != want[1]:
            problems.append(f"exit 0 with another output: {out[:300]!r}")
    elif code == 2:
        lines = [line for line in err.splitlines() if line.strip() and not line.startswith("usage:")]
        if len(lines) != 1 or not lines[0].startswith("hilsplc: error: "):
            problems.append(f"not one error line: {err[:400]!r}")
        elif str(run) not in lines[0]:
            problems.append(f"the error does not name the damaged run's file: {lines[0][:300]!r}")
    else:
        problems.append(f"exit {code}: {err[-300:]!r}")
    return problems


# ---- the damage ----------------------------------------------------------------------------------

BAD_VALUES = [None, 0, -1, -0.1, float("nan"), 1000, "0.1 s", [], {}, "x", True, 1e308, 0.05]
CELLS = ["nan", "inf", "-inf", "1e300", "abc", "", "1.0.0", "0x10", "1,2"]
SUMMARY_KEYS = ["period", "scans", "skipped_scans", "station", "ended", "signals", "overrides", "resolved_station",
                "replay", "clock", "timing", "fault", "warnings", "device_counts", "exit_code", "requested_duration"]
VALID_NULL = {"ended", "requested_duration", "fault", "exit_code", "reason"}
"""Keys of ``summary.json`` and ``status.json`` whose null is valid (a run still going or killed, a run until
stopped): setting them to null is no damage, so the mutation uses ``[null]`` instead."""
STATUS_KEYS = ["state", "station", "clock", "period", "t", "scans", "overruns", "skipped", "devices", "warnings",
               "fault", "exit_code", "pid", "updated", "lateness_p99_us", "host"]


def _lines(path: Path) -> list[bytes]:
    return path.read_bytes().splitlines(keepends=True)


def damage(run: Path, data: st.DataObject) -> str:
    """Damage the run directory ``run`` in one way drawn from ``data``; a description of what was done."""
    target = data.draw(st.sampled_from([f for f in ("scan.csv", "summary.json", "status.json") if (run / f).exists()]))
    path = run / target
    raw = path.read_bytes()
    if target == "scan.csv":
        lines = _lines(path)
        op = data.draw(st.sampled_from(["drop", "dup", "swap", "cut", "flip", "header", "cell", "width", "empty",
                                        "header-only", "blank-line", "directory"]))
        i = index(data, 1, len(lines))
        j = index(data, 1, len(lines))
        if op == "drop":
            del lines[i]
        elif op == "dup":
            lines.insert(i, lines[i])
        elif op == "swap":
            lines[i], lines[j] = lines[j], lines[i]
        elif op in ("cut", "flip"):
            k = index(data, 0, len(raw))
            path.write_bytes(raw[:k] if op == "cut" else raw[:k] + bytes([raw[k] ^ 0x80]) + raw[k + 1:])
            return f"{target}: {op} at byte {k}"
        elif op == "header":
            cells = lines[0].rstrip(b"\n").split(b",")
            c = index(data, 0, len(cells))
            how = data.draw(st.sampled_from(["rename", "unit", "no-unit", "drop", "add", "swap"]))
            if how == "rename":
                cells[c] = b"w" + cells[c]
            elif how == "unit":
                cells[c] = cells[c].split(b"[")[0] + b"[mm]"
            elif how == "no-unit":
                cells[c] = cells[c].split(b"[")[0]
            elif how == "drop":
                del cells[c]
            elif how == "add":
                cells.insert(c, b"extra[m]")
            else:
                d = index(data, 0, len(cells))
                cells[c], cells[d] = cells[d], cells[c]
            lines[0] = b",".join(cells) + b"\n"
            op = f"header {how} of cell {c}"
        elif op == "cell":
            cells = lines[i].rstrip(b"\n").split(b",")
            c = index(data, 0, len(cells))
            cells[c] = data.draw(st.sampled_from(CELLS)).encode()
            lines[i] = b",".join(cells) + b"\n"
            op = f"cell {c} of row {i} = {cells[c]!r}"
        elif op == "width":
            cells = lines[i].rstrip(b"\n").split(b",")
            cells = cells[:-1] if data.draw(st.booleans()) else cells + [b"0.0"]
            lines[i] = b",".join(cells) + b"\n"
        elif op == "empty":
            lines = []
        elif op == "header-only":
            lines = lines[:1]
        elif op == "blank-line":
            lines.insert(i, b"\n")
        elif op == "directory":
            path.unlink()
            path.mkdir()
            return f"{target}: a directory"
        path.write_bytes(b"".join(lines))
        return f"{target}: {op} (rows {i}, {j})"
    op = data.draw(st.sampled_from(["value", "whole", "cut", "flip", "delete-key"] if target == "summary.json" else
                                   ["value", "whole", "cut", "flip"]))
    doc = json.loads(raw)
    if op == "value":
        key = data.draw(st.sampled_from(SUMMARY_KEYS if target == "summary.json" else STATUS_KEYS))
        value = data.draw(st.sampled_from(BAD_VALUES))
        if key in doc and type(doc[key]) is type(value) and not isinstance(value, (list, dict)):
            value = [value]  # always another type, or an invalid value of the same one
        if value is None and key in VALID_NULL:
            value = [None]  # null is a valid value there (a run not ended, a run until stopped): no damage
        doc[key] = value
        path.write_text(json.dumps(doc))
        return f"{target}: {key} = {value!r}"
    if op == "delete-key":  # what load_run can do without: the period (from the times), signals, scans
        key = data.draw(st.sampled_from(["period", "signals", "scans", "skipped_scans", "overrides"]))
        doc.pop(key, None)
        path.write_text(json.dumps(doc))
        return f"{target}: no {key}"
    if op == "whole":
        text = data.draw(st.sampled_from(["null", "[]", "", "5", '"x"', "{", "directory"]))
        if text == "directory":
            path.unlink()
            path.mkdir()
        else:
            path.write_text(text)
        return f"{target}: the whole file is {text!r}"
    k = index(data, 0, len(raw))
    path.write_bytes(raw[:k] if op == "cut" else raw[:k] + bytes([raw[k] ^ 0x80]) + raw[k + 1:])
    return f"{target}: {op} at byte {k}"


@pytest.fixture(scope="module")
def undamaged(base, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("undamaged")
    return {tool: outcome(tool, base / "hils", base / "actual", tmp / tool) for tool in TOOLS}


def test_the_undamaged_record_reads_and_every_tool_exits_0(undamaged, base):
    for tool, (code, _out, err) in undamaged.items():
        assert code == 0, (tool, err)
    run = load_run(base / "hils")
    assert run.period == 0.1 and len(run.t) == 30


@pytest.mark.slow  # 150 damaged records through five tools: about a minute
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                   HealthCheck.too_slow])
@given(data=st.data())
def test_damaged_records_give_the_same_numbers_or_exit_2_naming_the_file(base, undamaged, tmp_path, data):
    case = tmp_path / f"case{len(list(tmp_path.iterdir()))}"
    run = case / "hils"
    shutil.copytree(base / "hils", run)
    what = damage(run, data)
    for tool in TOOLS:
        got = outcome(tool, run, base / "actual", case / tool)
        problems = held(tool, got, undamaged[tool], run)
        assert not problems, f"{what}: {tool}: {problems}"


@pytest.mark.parametrize("text, why", [
    ("t[s],v[m/s]\n0.0,1.0,2.0\n0.1,1.0,2.0\n", "3 values, the header has 2 columns"),
    ("t[s],v[m/s],F[N]\n0.0,1.0\n0.1,1.0\n", "2 values, the header has 3 columns"),
    ("t[s],v[m/s]\n0.0,1.0\n0.1,nan\n", "v = nan is not finite"),
    ("t[s],v[m/s]\n0.0,1.0\n0.1,1e300\n", "beyond"),
    ("t[s],v\n0.0,1.0\n0.1,1.0\n", r"is not NAME\[UNIT\]"),
    ("t[s],v[m/s]\n0.0,1.0\n0.1,1.0\n0.1,1.0\n0.2,1.0\n", "does not follow"),
    ("t[s],v[m/s]\n0.0,1.0\n0.2,1.0\n0.1,1.0\n", "does not follow"),
    ("t[s],v[m/s]\n0.0,1.0\n0.1,1.0", "cut off"),
    ("", "empty"),
    ("t[s],v[m/s]\n", "fewer than two scans"),
])
def test_load_run_names_the_file_and_line(tmp_path, text, why):
    from hilsplc.errors import CompareError
    (tmp_path / "scan.csv").write_text(text)
    with pytest.raises(CompareError, match=why) as exc:
        load_run(tmp_path)
    assert str(tmp_path / "scan.csv") in str(exc.value)


@pytest.mark.parametrize("period", [None, 0, -0.1, "0.1 s", 1000, 0.05, True])
def test_a_bad_period_in_the_summary_is_refused_by_compare(base, tmp_path, period):
    run = tmp_path / "hils"
    shutil.copytree(base / "hils", run)
    summary = json.loads((run / "summary.json").read_text())
    (run / "summary.json").write_text(json.dumps({**summary, "period": period}))
    code, out, err = cli("compare", str(run), str(base / "actual"))
    assert code == 2 and out == "" and err.startswith(f"hilsplc: error: {run}/s") and err.count("\n") == 1, err


SWEEP = ["sweep", EXP1, "--vary", "blocks.dynamics.d=0.990,0.994", "--duration", "2", "--jobs", "1"]


def _table(out: str) -> str:
    return "\n".join(line for line in out.splitlines() if not line.startswith(("table:", "plots:")))


@pytest.mark.slow
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(data=st.data())
def test_a_sweep_resumed_over_a_damaged_point_or_against_a_damaged_run(base, tmp_path, data):
    case = tmp_path / f"case{len(list(tmp_path.iterdir()))}"
    case.mkdir()
    actual = case / "actual"
    shutil.copytree(base / "actual", actual)
    code, want, err = cli(*SWEEP, "--against", str(actual), "--out", str(case / "s"))
    assert code == 0, err
    if data.draw(st.booleans()):  # a damaged point of the sweep: it runs again, the table is the same
        run = case / "s" / "000-d=0.990"
        what = damage(run, data)
        got = cli(*SWEEP, "--against", str(actual), "--resume", str(case / "s"))
    else:  # a damaged actual run: the same table, or exit 2 before anything runs
        run = actual
        what = damage(actual, data)
        got = cli(*SWEEP, "--against", str(actual), "--out", str(case / "s2"))
    problems = held("sweep", (got[0], _table(got[1]).replace("/s2/", "/s/"), got[2]), (0, _table(want), ""), run)
    assert not problems, f"{what}: {problems}"

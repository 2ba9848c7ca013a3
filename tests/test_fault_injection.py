"""Fault injection through real ``hilsplc`` processes, and the report it writes: docs/reliability.md.

Each case runs ``hilsplc run`` (or ``hilsplc safe``) in a subprocess on a station of the witness
plugin (``tests/witness.py``: an output device that logs every lifecycle step to a file, fsynced,
so the log survives even a SIGKILL), injects one failure, and checks the four things that must
hold whatever happens:

* **safe**: every output device that was configured got ``safe()`` (from the run itself, or,
  after a SIGKILL, from ``hilsplc safe``), unless the run says which device it could not make safe;
* **record**: ``summary.json`` is valid and final (or, after a SIGKILL, the one written at the
  start), ``scan.csv`` has only complete rows, as many as the summary counts;
* **status**: the exit status is the documented one for what happened;
* **no traceback** on stderr.

The campaigns run a few processes in parallel (the machine has 2 cores). They are marked
``faults`` (selected by default; ``-m "not faults"`` skips them). After a full run the results are
written to ``docs/reliability.md``.
"""
from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from conftest import ROOT

pytestmark = pytest.mark.faults

TESTS = Path(__file__).resolve().parent
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]),
       "HILSPLC_PLUGINS": "witness"}
ENV.pop("NOTIFY_SOCKET", None)

STATION = """\
station: {{name: witness}}
scan: {{period: {period}, duration: {duration}, clock: realtime, overrun: {overrun}}}
devices:
  source: {{type: witness.source{source}}}
  out: {{type: witness.output, log: '{log}'{out}}}
  out2: {{type: witness.output, log: '{log}', signals: {{u: y}}}}
blocks:
  scale: {{type: witness.scale{scale}}}
"""
# out reads u straight from the source; out2 reads y, the block's output


@dataclass
class Outcome:
    case: str
    detail: str
    held: bool
    problems: list[str] = field(default_factory=list)
    kind: str = ""
    """What happened, to group the outcomes of a campaign by (e.g. the phase a signal hit)."""


RESULTS: dict[str, list[Outcome]] = {}


RELAXED = "{max_consecutive: 1000000, max_scan_periods: 1000}"
"""The overrun policy of the campaigns: three processes at a time on two cores overrun now and then, and
an overrun fault is not what they inject (the overrun storm case keeps the default policy)."""


def station(tmp: Path, *, period: float = 0.01, duration: float = 1.0, source: str = "", out: str = "",
            scale: str = "", overrun: str = RELAXED) -> tuple[Path, Path]:
    log = tmp / "witness.log"
    text = STATION.format(period=period, duration=duration, source=source, out=out, scale=scale, log=log,
                          overrun=overrun)
    path = tmp / "station.yaml"
    path.write_text(text)
    return path, log


def hilsplc(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "hilsplc", *args], cwd=ROOT, env=ENV, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def witness(log: Path) -> list[tuple[int, str, str, float]]:
    if not log.exists():
        return []
    rows = []
    for line in log.read_text().splitlines():
        pid, name, step, last = line.split()
        rows.append((int(pid), name, step, float(last)))
    return rows


def check_record(run: Path, *, killed: bool = False) -> list[str]:
    """The record's problems (empty when it is intact)."""
    if not run.exists():
        return []
    problems = []
    if killed and not (run / "summary.json").exists():
        # killed while the record was being created (before its first summary): nothing was recorded yet
        csv = run / "scan.csv"
        return ["rows recorded without a summary"] if csv.exists() and csv.read_text().count("\n") > 1 else []
    try:
        summary = json.loads((run / "summary.json").read_text())
    except (OSError, ValueError) as exc:
        return [f"summary.json unreadable: {exc}"]
    if summary.get("ended") is None and not killed:
        problems.append("summary.json was never finalised")
    csv = run / "scan.csv"
    if csv.exists():
        text = csv.read_text()
        if text and not text.endswith("\n"):
            problems.append("scan.csv ends with a partial row")
        lines = text.splitlines()
        widths = {len(line.split(",")) for line in lines}
        if len(widths) > 1:
            problems.append(f"scan.csv rows of different widths {sorted(widths)}")
        if summary.get("ended") is not None and len(lines) - 1 != summary["scans"]:
            problems.append(f"scan.csv has {len(lines) - 1} rows, the summary {summary['scans']} scans")
    return problems


def check_safe(log: Path, pid: int, exempt: frozenset[str] = frozenset()) -> list[str]:
    """Every output configured by process ``pid`` was made safe (by it) and closed."""
    rows = [r for r in witness(log) if r[0] == pid]
    problems = []
    for name in sorted({r[1] for r in rows if r[2] == "configure"} - exempt):
        steps = [r[2] for r in rows if r[1] == name]
        if "safe" not in steps:
            problems.append(f"{name} configured but never made safe")
        elif "close" not in steps[steps.index("safe"):]:
            problems.append(f"{name} made safe but not closed")
    return problems


def record(campaign: str, outcome: Outcome) -> Outcome:
    RESULTS.setdefault(campaign, []).append(outcome)
    return outcome


def ending_problems(returncode: int, stderr: str, documented: int, *, tail: bool = False) -> list[str]:
    """What is wrong with how a hilsplc process ended: a traceback on stderr, an undocumented exit status
    (with the end of stderr when ``tail``)."""
    problems = []
    if "Traceback" in stderr:
        problems.append("traceback on stderr")
    if returncode != documented:
        end = f": {stderr.strip()[-300:]}" if tail else ""
        problems.append(f"exit status {returncode}, documented {documented}{end}")
    return problems


def run_case(tmp: Path, args: list[str], *, signal_at: float | None = None, sig: int = signal.SIGTERM,
             timeout: float = 60) -> tuple[subprocess.Popen[str], str, str]:
    p = hilsplc(*args)
    if signal_at is not None:
        time.sleep(signal_at)  # the injection itself: a signal at this moment of the process's life
        p.send_signal(sig)
    out, err = p.communicate(timeout=timeout)
    return p, out, err


def campaign(name: str, case: Callable[[Path, int, float], Outcome], base: Path, rng: random.Random, n: int,
             lo: float, hi: float) -> list[Outcome]:
    """Run ``case`` at ``n`` random moments in [lo, hi) s, three processes at a time; every one must hold."""
    times = sorted(rng.uniform(lo, hi) for _ in range(n))
    with ThreadPoolExecutor(max_workers=3) as pool:
        outcomes = list(pool.map(lambda kt: case(base, *kt), enumerate(times)))
    for o in outcomes:
        record(name, o)
    bad = [f"{o.detail}: {o.problems}" for o in outcomes if not o.held]
    assert not bad, bad
    return outcomes


# ---- SIGTERM at random moments -------------------------------------------------------------

def _sigterm_case(base: Path, k: int, at: float) -> Outcome:
    tmp = base / f"term{k}"
    tmp.mkdir()
    path, log = station(tmp)
    run = tmp / "run"
    p, _, err = run_case(tmp, ["run", str(path), "--out", str(run), "-q"], signal_at=at)
    problems = []
    if "Traceback" in err:
        problems.append("traceback on stderr")
    if p.returncode == -signal.SIGTERM:
        phase = "interpreter start-up (killed by the signal, documented)"
        if run.exists() or witness(log):
            problems.append("killed by the signal after hilsplc had started")
    elif p.returncode != 0:
        phase = f"exit {p.returncode}"
        problems.append(f"exit status {p.returncode}, documented 0")
    elif "before the run started" in err:
        phase = "while loading (stopped before anything was opened)"
        if run.exists() or witness(log):
            problems.append("something was opened")
    else:
        summary = json.loads((run / "summary.json").read_text())
        phase = "during the run" if summary["ended"] == "stopped" else "after the run (ignored)"
        if summary["ended"] == "stopped" and summary["reason"] != "SIGTERM":
            problems.append(f"stopped for {summary['reason']!r}")
    problems += check_record(run) + check_safe(log, p.pid)
    return Outcome("SIGTERM", f"at {at * 1e3:.0f} ms: {phase}", not problems, problems, kind=phase)


def test_sigterm_at_50_random_moments_of_the_process_life(tmp_path):
    path, log = station(tmp_path)
    t0 = time.monotonic()
    p, _, err = run_case(tmp_path, ["run", str(path), "--out", str(tmp_path / "calib"), "-q"])
    life = time.monotonic() - t0
    assert p.returncode == 0, err
    outcomes = campaign("SIGTERM at a random moment", _sigterm_case, tmp_path,
                        random.Random(7), 50, 0.0, life * 1.1)
    phases = {o.kind for o in outcomes}
    assert "during the run" in phases, phases  # the campaign reached the scan loop


# ---- SIGKILL, then hilsplc safe ------------------------------------------------------------

def _sigkill_case(base: Path, k: int, at: float) -> Outcome:
    tmp = base / f"kill{k}"
    tmp.mkdir()
    path, log = station(tmp)
    run = tmp / "run"
    p, _, _ = run_case(tmp, ["run", str(path), "--out", str(run), "-q"], signal_at=at, sig=signal.SIGKILL)
    problems = check_record(run, killed=True)
    s, _, err = run_case(tmp, ["safe", str(path)])
    if s.returncode != 0 or "Traceback" in err:
        problems.append(f"hilsplc safe exited {s.returncode}: {err.strip()[-200:]}")
    safe_rows = [r for r in witness(log) if r[0] == s.pid and r[2] == "safe"]
    if {r[1] for r in safe_rows} != {"out", "out2"}:
        problems.append(f"hilsplc safe reached {sorted(r[1] for r in safe_rows)}")
    configured = [r for r in witness(log) if r[0] == p.pid and r[2] == "configure"]
    phase = "before configure" if not configured else "after configure"
    return Outcome("SIGKILL", f"at {at * 1e3:.0f} ms ({phase}), then hilsplc safe", not problems, problems,
                   kind=f"killed {phase}, then made safe by hilsplc safe")


def test_sigkill_at_20_random_moments_then_hilsplc_safe(tmp_path):
    campaign("SIGKILL at a random moment, then `hilsplc safe`", _sigkill_case, tmp_path, random.Random(11), 20,
             0.05, 1.6)


# ---- one failure each, in a run -------------------------------------------------------------

CASES = {
    # name: (station overrides as keyword arguments, documented exit status, faulting component or None)
    "a hung safe()": (dict(out=", hang_in_safe: true, safe_timeout: 1 s"), 3, "devices.out"),
    "a raising safe()": (dict(out=", raise_in_safe: true"), 3, "devices.out"),
    "NaN from a device's read": (dict(source=", bad_at: 20, bad: nan"), 3, "devices.source"),
    "infinity from a device's read": (dict(source=", bad_at: 20, bad: inf"), 3, "devices.source"),
    "NaN from a block": (dict(scale=", bad_at: 20, bad: nan"), 3, "blocks.scale"),
    "-infinity from a block": (dict(scale=", bad_at: 20, bad: -inf"), 3, "blocks.scale"),
    "a silent device (STALE)": (dict(source=", bad_at: 20, bad: silent"), 3, "devices.source"),
    "a device that raises (unplugged)": (dict(source=", bad_at: 20, bad: raise"), 3, "devices.source"),
    "an overrun storm": (dict(source=", bad_at: 20, bad: slow", overrun="{}"), 3, "scan"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_one_failure_in_a_run(tmp_path, case):
    overrides, status, component = CASES[case]
    path, log = station(tmp_path, duration=1.0, **overrides)
    run = tmp_path / "run"
    p, _, err = run_case(tmp_path, ["run", str(path), "--out", str(run), "-q"])
    problems = ending_problems(p.returncode, err, status)
    summary = json.loads((run / "summary.json").read_text())
    if (summary.get("fault") or {}).get("component") != component:
        problems.append(f"fault component {(summary.get('fault') or {}).get('component')!r}, expected {component!r}")
    unsafe = frozenset({"out"}) if case == "a hung safe()" else frozenset()
    problems += check_record(run) + check_safe(log, p.pid, exempt=unsafe)
    if case == "a hung safe()":
        if summary["safe_state"]["out"]["safe"] != "timed out after 1 s":
            problems.append(f"safe_state of out: {summary['safe_state']['out']}")
        if "safe outputs NOT confirmed on out" not in err:
            problems.append("stderr does not name the device left unsafe")
    o = record("one failure in a run", Outcome(case, f"exit {p.returncode}, fault of {component}", not problems,
                                                problems))
    assert o.held, o.problems


# ---- the record's disk ---------------------------------------------------------------------

def test_a_full_disk(tmp_path):
    """A 100 KiB tmpfs in a private mount namespace (root, util-linux's unshare) holds the record."""
    path, log = station(tmp_path, duration=60.0)
    mnt, copy = tmp_path / "small", tmp_path / "copy"
    mnt.mkdir()
    script = (f"mount -t tmpfs -o size=100k tmpfs {mnt} || exit 97; "
              f"{sys.executable} -m hilsplc run {path} --clock virtual --out {mnt}/run -q; rc=$?; "
              f"cp -a {mnt}/run {copy}; exit $rc")
    p = subprocess.run(["unshare", "--mount", "sh", "-c", script], cwd=ROOT, env=ENV, capture_output=True,
                       text=True, timeout=120)
    if p.returncode == 97 or "unshare failed" in p.stderr or "Operation not permitted" in p.stderr[:200]:
        pytest.skip(f"no private mount namespace here: {p.stderr.strip()[:200]}")
    problems = ending_problems(p.returncode, p.stderr, 3)
    summary = json.loads((copy / "summary.json").read_text())
    if (summary.get("fault") or {}).get("component") != "record" or summary.get("ended") != "fault":
        problems.append(f"summary: ended {summary.get('ended')}, fault {summary.get('fault')}")
    if "No space left on device" not in p.stderr:
        problems.append("stderr does not say the disk is full")
    if [f.name for f in copy.iterdir() if f.name.startswith(".") or f.suffix == ".tmp"]:
        problems.append("a stray temporary file")
    problems += check_record(copy) + check_safe(log, _pid_of(log))
    o = record("one failure in a run", Outcome("a full disk (100 KiB tmpfs)", f"exit {p.returncode}, fault of "
                                               f"record after {summary.get('scans')} complete rows", not problems,
                                               problems))
    assert o.held, o.problems


def _pid_of(log: Path) -> int:
    rows = witness(log)
    return rows[0][0] if rows else -1


def test_a_deleted_run_directory(tmp_path):
    import shutil
    path, log = station(tmp_path, duration=20.0)
    run = tmp_path / "run"
    p = hilsplc("run", str(path), "--out", str(run), "-q")
    from hilsplc.testing import wait_until
    wait_until(lambda: (run / "scan.csv").exists() and (run / "scan.csv").stat().st_size > 200, timeout=30,
               what="the run to start recording")
    shutil.rmtree(run)
    t0 = time.monotonic()
    _, err = p.communicate(timeout=60)
    took = time.monotonic() - t0
    problems = ending_problems(p.returncode, err, 3)
    if f"run directory {run} was deleted" not in err:
        problems.append("stderr does not say the run directory was deleted")
    if took > 10:
        problems.append(f"the run went on for {took:.0f} s after the deletion")
    problems += check_safe(log, p.pid)
    o = record("one failure in a run", Outcome("a deleted run directory", f"exit {p.returncode}, stopped "
                                               f"{took:.1f} s after the deletion, stderr says why", not problems,
                                               problems))
    assert o.held, o.problems


# ---- corrupt frames from a real serial device (the serial-scale emulator on a pty) -----------

@pytest.mark.parametrize("corrupt", ["every 10th line", "every line"])
def test_corrupt_frames_from_a_serial_scale(tmp_path, corrupt):
    pytest.importorskip("hilsplc_serial_scale")
    import threading

    from hilsplc_serial_scale.emulator import ScaleEmulator

    emu = ScaleEmulator(position=0.0, velocity=15.6).start()
    stop = threading.Event()

    def corrupting() -> None:
        while not stop.is_set():
            emu.corrupt_next(1 if corrupt == "every 10th line" else 50)
            stop.wait(0.5 if corrupt == "every 10th line" else 0.05)  # lines are requested every 50 ms

    feeder = threading.Thread(target=corrupting, daemon=True)
    feeder.start()
    run = tmp_path / "run"
    try:
        p, _, err = run_case(tmp_path, ["run", "stations/sim-exp1-hils-serial-scale.yaml", "--duration", "3",
                                        "--set", f"devices.x_scale.port={emu.port}", "--set", "scan.period=0.05",
                                        "--out", str(run), "-q"])
    finally:
        stop.set()
        feeder.join()
        emu.stop()
    expected = 0 if corrupt == "every 10th line" else 3
    problems = ending_problems(p.returncode, err, expected, tail=True)
    summary = json.loads((run / "summary.json").read_text())
    not_safe = {n: st for n, st in summary["safe_state"].items() if st.get("safe") not in ("done", None)
                and not st.get("safe", "").startswith("skipped")}
    if not_safe:
        problems.append(f"not made safe: {not_safe}")
    if expected == 3 and (summary.get("fault") or {}).get("component") != "devices.x_scale":
        problems.append(f"fault {summary.get('fault')}")
    problems += check_record(run)
    o = record("one failure in a run", Outcome(f"corrupt frames from a serial scale, {corrupt}",
                                               f"exit {p.returncode}" + (", fault of devices.x_scale" if expected
                                                                          else ", counted, run completed"),
                                               not problems, problems))
    assert o.held, o.problems


# ---- malformed station files -----------------------------------------------------------------

def _check_refused(rc: int, stdout: str, stderr: str) -> list[str]:
    problems = ending_problems(rc, stderr, 2)
    lines = [line for line in stderr.splitlines() if line.strip()]
    if len(lines) != 1 or not lines[0].startswith("hilsplc: error: "):
        problems.append(f"not one error line: {stderr.strip()[:300]!r}")
    return problems


def test_every_malformed_station_file_is_refused(tmp_path):
    """Every file of tests/hostile.py through `hilsplc check` in this process, and a sample of them
    through `hilsplc run` in real processes: exit 2, one error line, no traceback."""
    import contextlib
    import io

    from hostile import malformed_stations

    from hilsplc import cli

    items = list(malformed_stations())
    outcomes = []
    for k, (name, data) in enumerate(items):
        path = tmp_path / f"m{k}.yaml"
        path.write_bytes(data)
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = cli.main(["check", str(path)])
        problems = _check_refused(rc, out.getvalue(), err.getvalue())
        outcomes.append(Outcome(name, "hilsplc check", not problems, problems, kind="refused by check (in process)"))
    sample = random.Random(5).sample(range(len(items)), 40)

    def through_run(k: int) -> Outcome:
        run = tmp_path / f"run{k}"
        p, out, err = run_case(tmp_path, ["run", str(tmp_path / f"m{k}.yaml"), "--out", str(run)])
        problems = _check_refused(p.returncode, out, err)
        if run.exists():
            problems.append("a run directory was made")
        return Outcome(items[k][0], "hilsplc run", not problems, problems, kind="refused by run (a process)")

    with ThreadPoolExecutor(max_workers=3) as pool:
        outcomes += list(pool.map(through_run, sample))
    for o in outcomes:
        record("a malformed station file", o)
    bad = [f"{o.case} ({o.detail}): {o.problems}" for o in outcomes if not o.held]
    assert not bad, bad[:10]
    assert len(items) >= 400


# ---- record.format both: SIGKILL of the run and its MCAP writer together (a cgroup kill) -------------

MCAP_LAG = 1.5
"""Seconds of rows at the end of scan.csv that scan.mcap may lack after a cgroup kill: the writer flushes a
whole chunk at least once a second, plus the feeder's 0.05 s and a loaded machine's margin."""


def _mcap_rows(path: Path) -> tuple[list[list[float]], dict[str, dict[str, str]]]:
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        reader = make_reader(f)
        rows = [list(json.loads(m.data).values()) for _, _, m in reader.iter_messages()]
        return rows, {m.name: m.metadata for m in reader.iter_metadata()}


def _cgroup_kill_case(base: Path, k: int, at: float) -> Outcome:
    tmp = base / f"cgroup{k}"
    tmp.mkdir()
    run = tmp / "run"
    p = subprocess.Popen([sys.executable, "-m", "hilsplc", "run", str(ROOT / "stations/sim-exp1-hils.yaml"),
                          "--clock", "realtime", "--duration", "60", "--set", "scan.period=0.005",
                          "--set", "scan.overrun.max_scan_periods=1e6", "--set",
                          "scan.overrun.max_consecutive=1000000000", "--set", "record.format=both", "--out", str(run),
                          "-q"], cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True)
    time.sleep(at)  # the injection: a random moment of the run's life
    writers = [w for w in _children(p.pid) if b"hilsplc.record.mcap_file" in _cmdline(w)]
    for w in writers:  # the writer (in its own session) first: killed second, it could finish the file
        os.kill(w, signal.SIGKILL)
    os.killpg(p.pid, signal.SIGKILL)  # then the run's process group: together, as a cgroup kill does
    p.wait()
    problems: list[str] = []
    csv_path, mcap_path = run / "scan.csv", run / "scan.mcap"
    if not mcap_path.exists():
        kind = "killed before scan.mcap was created"
        if csv_path.exists() and csv_path.read_text().count("\n") > 1:
            problems.append("rows in scan.csv without a scan.mcap")
        return Outcome("cgroup kill", f"at {at * 1e3:.0f} ms: {kind}", not problems, problems, kind=kind)
    r = subprocess.run([sys.executable, "-m", "hilsplc", "recover", str(run)], cwd=ROOT, env=ENV, text=True,
                       capture_output=True, timeout=60)
    problems += ending_problems(r.returncode, r.stderr, 0, tail=True)
    try:
        rows, metadata = _mcap_rows(mcap_path)
    except Exception as exc:  # what the test is about: mcap's reader must read it
        problems.append(f"mcap's reader fails on the recovered file: {type(exc).__name__}: {exc}")
        return Outcome("cgroup kill", f"at {at * 1e3:.0f} ms", False, problems, kind="unreadable")
    lines = csv_path.read_text().splitlines()[1:] if csv_path.exists() else []
    csv_rows = [[float(x) for x in line.split(",")] for line in lines]
    if rows != csv_rows[:len(rows)]:
        problems.append("scan.mcap's messages are not the first rows of scan.csv, in order")
    last_csv = csv_rows[-1][0] if csv_rows else 0.0
    last_mcap = rows[-1][0] if rows else 0.0
    if csv_rows and last_csv - MCAP_LAG > last_mcap:
        problems.append(f"scan.mcap ends at t = {last_mcap} s, scan.csv at {last_csv} s: more than {MCAP_LAG} s lost")
    if "hilsplc.recovered" not in metadata and rows:
        problems.append("the recovered file does not say it was recovered")
    kind = ("recovered, every row up to the last flush" if rows else
            "recovered (killed before the first flush: no rows yet)")
    detail = f"at {at * 1e3:.0f} ms: {len(rows)} of {len(csv_rows)} rows in scan.mcap"
    return Outcome("cgroup kill", detail, not problems, problems, kind=kind)


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def test_a_cgroup_kill_leaves_an_mcap_that_hilsplc_recover_makes_readable(tmp_path):
    """10 random moments (seeded): SIGKILL of the run and its MCAP writer together, then `hilsplc recover`:
    mcap's reader gets every scan.csv row up to about a second before the kill, in order, the same values."""
    seed = 1616
    try:
        outcomes = campaign("SIGKILL of a run and its MCAP writer together (a cgroup kill), then `hilsplc recover`",
                            _cgroup_kill_case, tmp_path, random.Random(seed), 10, 0.5, 5.0)
    except AssertionError as exc:
        raise AssertionError(f"seed {seed}: {exc}") from None
    assert any(o.kind.startswith("recovered, every row") for o in outcomes)  # the campaign reached the scan loop


# ---- hilsplc sweep: SIGKILL of its parent ----------------------------------------------------

def _proc_stat(pid: int) -> tuple[int, str, int] | None:
    """(ppid, state, start time) of process ``pid``, or None when there is none."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2:].split()
    return int(fields[1]), fields[0], int(fields[19])


def _children(parent: int) -> dict[int, int]:
    """The live children of ``parent``: pid -> start time."""
    out = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit() and (st := _proc_stat(int(entry))) is not None and st[0] == parent and st[1] != "Z":
            out[int(entry)] = st[2]
    return out


def _alive(pid: int, start: int) -> bool:
    st = _proc_stat(pid)
    return st is not None and st[1] != "Z" and st[2] == start


def _sweep_kill_case(base: Path, k: int, at: float) -> Outcome:
    """SIGKILL a `hilsplc sweep --jobs 2` at ``at`` s after its first worker started: every worker must be
    gone within 2 s."""
    out = base / f"sweep{k}"
    p = hilsplc("sweep", str(ROOT / "stations/sim-exp4-hils-w5.yaml"), "--vary",
                "blocks.dynamics.d=0.990,0.991,0.992,0.993,0.994,0.995,0.996,0.997", "--duration", "600",
                "--jobs", "2", "--out", str(out))
    problems: list[str] = []
    workers: dict[int, int] = {}
    try:
        deadline = time.monotonic() + 60
        while not workers and p.poll() is None and time.monotonic() < deadline:
            workers = _children(p.pid)
            time.sleep(0.02)
        if not workers:
            problems.append(f"no worker started (exit {p.poll()})")
        time.sleep(at)  # the injection: a random moment of the workers' life
        workers = _children(p.pid) or workers
        p.kill()
        p.wait()
        gone_by = time.monotonic() + 2.0
        while time.monotonic() < gone_by and any(_alive(w, s) for w, s in workers.items()):
            time.sleep(0.05)
        left = [w for w, s in workers.items() if _alive(w, s)]
        if left:
            problems.append(f"workers {left} still running 2 s after the sweep's parent was killed")
    finally:
        for w, s in workers.items():  # never leave one behind, whatever the test found
            if _alive(w, s):
                os.kill(w, signal.SIGKILL)
        if p.poll() is None:
            p.kill()
        p.communicate()
    kind = f"{len(workers)} workers running at the kill, gone within 2 s" if not problems else "a worker outlived it"
    return Outcome("sweep SIGKILL", f"at {at * 1e3:.0f} ms after the first worker", not problems, problems, kind=kind)


def test_a_sigkilled_sweep_leaves_no_worker_running(tmp_path):
    """10 random moments (seeded): SIGKILL of the sweep's parent, all its workers gone within 2 s."""
    seed = 16
    try:
        campaign("SIGKILL of a `hilsplc sweep` parent (workers gone within 2 s)", _sweep_kill_case, tmp_path,
                 random.Random(seed), 10, 0.0, 3.0)
    except AssertionError as exc:
        raise AssertionError(f"seed {seed}: {exc}") from None


# ---- the report ----------------------------------------------------------------------------

def test_write_the_reliability_report():
    """Runs last in this module: writes docs/reliability.md from what the campaigns above saw."""
    if len(RESULTS) < 3:
        pytest.skip("the campaigns did not all run (e.g. -k selected a few): no report")
    lines = ["# Reliability: fault injection", "",
             "Written by `tests/test_fault_injection.py` (part of the test suite; "
             "`python -m pytest tests/test_fault_injection.py` reruns it). Every case runs real `hilsplc` processes "
             "on a station of the witness plugin (`tests/witness.py`), injects one failure and checks that "
             "**safe** outputs reached every device, the **record** was intact, the exit **status** was the "
             "documented one and there was **no traceback**.", "",
             f"Latest run: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
             f"CPython {sys.version.split()[0]}, {os.cpu_count()} CPUs.", "",
             "| injected | times | held | outcomes |", "|---|---|---|---|"]
    for campaign, outcomes in RESULTS.items():
        held = sum(o.held for o in outcomes)
        if campaign == "one failure in a run":
            for o in outcomes:
                lines.append(f"| {o.case} | 1 | {'yes' if o.held else 'NO'} | {o.detail} |")
            continue
        kinds: dict[str, int] = {}
        for o in outcomes:
            kinds[o.kind] = kinds.get(o.kind, 0) + 1
        summary = "; ".join(f"{k}: {n}" for k, n in sorted(kinds.items()))
        lines.append(f"| {campaign} | {len(outcomes)} | {held}/{len(outcomes)} | {summary} |")
    failures = [f"- {c}: {o.detail}: {o.problems}" for c, os_ in RESULTS.items() for o in os_ if not o.held]
    lines += ["", "Failures:" if failures else "Every case held.", *failures, ""]
    (ROOT / "docs" / "reliability.md").write_text("\n".join(lines))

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
``faults`` and ``slow`` (selected by default; ``-m "not faults"`` or the fast tier ``-m "not slow"``
skips them), those on the real-time clock ``realtime`` too. Its tests run on any pytest-xdist worker:
each outcome is also written to the folder that ``$HILSPLC_FAULT_RESULTS`` names (``tests/conftest.py``
makes one per session), and at the end of the session, when enough campaigns ran, ``tests/conftest.py``
writes what they all saw to ``docs/reliability.md`` (:func:`write_report`).
"""
from __future__ import annotations

import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import pytest
from conftest import ROOT

pytestmark = [pytest.mark.faults, pytest.mark.slow]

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
    return [row[:4] for row in witness_stamped(log)]


def witness_stamped(log: Path) -> list[tuple[int, str, str, float, float]]:
    """The witness's rows: pid, device, step, last command, and the ``time.monotonic()`` the step began at."""
    if not log.exists():
        return []
    rows = []
    for line in log.read_text().splitlines():
        pid, name, step, last, began = line.split()
        rows.append((int(pid), name, step, float(last), float(began)))
    return rows


def check_record(run: Path, *, killed: bool = False) -> list[str]:
    """The record's problems (empty when it is intact). A record whose CSV writer process failed may hold
    fewer rows than the run's scans, when its summary says how many were written (record_problems)."""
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
        said = [p for p in summary.get("record_problems") or () if f"{len(lines) - 1} of the " in p]
        if summary.get("ended") is not None and len(lines) - 1 != summary["scans"] and not said:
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


RESULTS_DIR = "HILSPLC_FAULT_RESULTS"
"""The environment variable naming the session's folder of outcomes (one JSON-lines file per process)."""


def record(campaign: str, outcome: Outcome) -> Outcome:
    RESULTS.setdefault(campaign, []).append(outcome)
    where = os.environ.get(RESULTS_DIR)
    if where:
        with open(Path(where) / f"outcomes-{os.getpid()}.jsonl", "a") as f:
            f.write(json.dumps({"campaign": campaign, **asdict(outcome)}) + "\n")
    return outcome


def collected(where: Path) -> dict[str, list[Outcome]]:
    """Every outcome the session's processes recorded in ``where``, by campaign, campaigns in the order this
    module declares them (the order of their names in its source)."""
    found: dict[str, list[Outcome]] = {}
    for path in sorted(where.glob("outcomes-*.jsonl")):
        for line in path.read_text().splitlines():
            row = json.loads(line)
            found.setdefault(row.pop("campaign"), []).append(Outcome(**row))
    source = Path(__file__).read_text()

    def place(campaign: str) -> tuple[int, str]:
        fragment = max(re.split(r"[`{}()]", campaign), key=len)  # a piece of the name as the source spells it
        at = source.find(fragment)
        return (at if at >= 0 else len(source), campaign)
    return {c: found[c] for c in sorted(found, key=place)}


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


@pytest.mark.realtime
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


@pytest.mark.realtime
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


@pytest.mark.realtime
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


# ---- hilsplc safe counts only what it applied -----------------------------------------------

@pytest.mark.parametrize("present", ["no port", "the CAN adapter and its drives only"])
def test_hilsplc_safe_on_the_rig_station_counts_only_the_devices_it_made_safe(tmp_path, present):
    """stations/rig-single-wheel.yaml with its ports missing: a device whose safe_open() failed, or whose
    stop was not confirmed, is not counted, and the message names each with why (exit 3)."""
    pytest.importorskip("hilsplc_cia402")
    import contextlib

    from hilsplc_can.slcan_emulator import SlcanAdapter
    from hilsplc_cia402.emulator import DriveEmulator

    missing = ["--set", f"devices.force.port={tmp_path}/no-leptrino",
               "--set", f"devices.z_scale.port={tmp_path}/no-dro"]
    with contextlib.ExitStack() as stack:
        if present == "no port":
            can = ["--set", "devices.can0.interface=slcan", "--set", f"devices.can0.channel={tmp_path}/no-adapter"]
            applied, not_applied = [], ["can0", "force", "wheel", "carriage", "z_scale"]
        else:
            channel = f"fi-safe-{os.getpid()}"
            adapter = stack.enter_context(SlcanAdapter(channel))
            drives = [stack.enter_context(DriveEmulator(channel, n)) for n in (2, 3)]
            for d in drives:
                d.target = 500
            can = ["--set", "devices.can0.interface=slcan", "--set", f"devices.can0.channel={adapter.port}",
                   "--set", "devices.can0.options={sleep_after_open: 0}"]
            applied, not_applied = ["can0", "wheel", "carriage"], ["force", "z_scale"]
        s, out, err = run_case(tmp_path, ["safe", "stations/rig-single-wheel.yaml", *can, *missing])
        if present != "no port" and not all(d.target == 0 for d in drives):
            not_applied.append("the drives' targets were not zeroed")
    problems = ending_problems(s.returncode, err, 3)
    head = f"rig-single-wheel: safe outputs applied to {len(applied)} of 5 devices; NOT applied to "
    if not out.startswith(head):
        problems.append(f"stdout: {out.strip()[:300]!r}")
    listed = out[len(head):] if out.startswith(head) else ""
    for name in not_applied:
        if f"{name} (safe_open() failed" not in listed and f"{name} (safe() NOT confirmed" not in listed:
            problems.append(f"{name} not listed with its reason")
    for name in applied:
        if f"{name} (" in listed:
            problems.append(f"{name} listed although it was made safe")
    o = record("one failure in a run", Outcome(f"hilsplc safe on the rig station, {present} present",
                                               f"exit {s.returncode}, applied to {len(applied)} of 5, the others "
                                               f"named with why", not problems, problems))
    assert o.held, o.problems


# ---- the record's disk ---------------------------------------------------------------------

@pytest.mark.parametrize("writer", ["scan", "process"])
def test_a_full_disk(tmp_path, writer):
    """A 100 KiB tmpfs in a private mount namespace (root, util-linux's unshare) holds the record; its CSV
    rows written by the scan thread or by the writer process (record.csv_writer)."""
    path, log = station(tmp_path, duration=60.0)
    mnt, copy = tmp_path / "small", tmp_path / "copy"
    mnt.mkdir()
    script = (f"mount -t tmpfs -o size=100k tmpfs {mnt} || exit 97; "
              f"{sys.executable} -m hilsplc run {path} --clock virtual --set record.csv_writer={writer} "
              f"--out {mnt}/run -q; rc=$?; "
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
    o = record("one failure in a run", Outcome(f"a full disk (100 KiB tmpfs), csv_writer {writer}",
                                               f"exit {p.returncode}, fault of "
                                               f"record after {summary.get('scans')} complete rows", not problems,
                                               problems))
    assert o.held, o.problems


def _pid_of(log: Path) -> int:
    rows = witness(log)
    return rows[0][0] if rows else -1


@pytest.mark.realtime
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

@pytest.mark.realtime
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


def test_a_sample_of_malformed_station_files_is_refused_by_real_runs(tmp_path):
    """A sample of the files of tests/hostile.py through `hilsplc run` in real processes: exit 2, one error
    line, no traceback, no run directory. (Every file of the corpus is checked in process, once, by
    tests/test_hostile_stations.py.)"""
    from hostile import malformed_stations

    items = list(malformed_stations())
    sample = random.Random(5).sample(range(len(items)), 8)

    def through_run(k: int) -> Outcome:
        path, run = tmp_path / f"m{k}.yaml", tmp_path / f"run{k}"
        path.write_bytes(items[k][1])
        p, out, err = run_case(tmp_path, ["run", str(path), "--out", str(run)])
        problems = _check_refused(p.returncode, out, err)
        if run.exists():
            problems.append("a run directory was made")
        return Outcome(items[k][0], "hilsplc run", not problems, problems, kind="refused by run (a process)")

    with ThreadPoolExecutor(max_workers=3) as pool:
        outcomes = list(pool.map(through_run, sample))
    for o in outcomes:
        record(f"a malformed station file (a sample of the {len(items)} that tests/test_hostile_stations.py "
               "refuses in process)", o)
    bad = [f"{o.case} ({o.detail}): {o.problems}" for o in outcomes if not o.held]
    assert not bad, bad


# ---- a hostile plugin the station does not use ------------------------------------------------

HOSTILE = {
    # kind: the plugin module's text ({mark}: a file it writes when its import begins)
    "sys.exit(7) at import": "import pathlib, sys\npathlib.Path({mark!r}).write_text('x')\nsys.exit(7)\n",
    "KeyboardInterrupt at import": "import pathlib\npathlib.Path({mark!r}).write_text('x')\nraise KeyboardInterrupt\n",
    "an import that hangs": "import pathlib, time\npathlib.Path({mark!r}).write_text('x')\ntime.sleep(3600)\n",
}
HOSTILE_EP = "witness_extras"
"""The hostile plugin's entry-point name: 'witness' is one of its words, so a station of witness.* types
imports it (the prefix rule of hilsplc.station.registry) without using any of its types."""


def hostile_env(tmp: Path, kind: str, timeout: float) -> tuple[dict[str, str], Path, str]:
    """An installed distribution (dist-info on PYTHONPATH) whose entry point HOSTILE_EP is ``kind``;
    the environment, the import-began marker file, and its distribution's name."""
    n = list(HOSTILE).index(kind)
    site, mark, dist = tmp / "site", tmp / "import-began", f"hilsplc-hostile-{n}"
    site.mkdir()
    (site / f"hostile_{n}.py").write_text(HOSTILE[kind].format(mark=str(mark)))
    info = site / f"hilsplc_hostile_{n}-0.3.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.3\n")
    (info / "entry_points.txt").write_text(f"[hilsplc]\n{HOSTILE_EP} = hostile_{n}\n")
    env = {**ENV, "PYTHONPATH": os.pathsep.join([str(site), ENV["PYTHONPATH"]]),
           "HILSPLC_PLUGIN_TIMEOUT": format(timeout, "g")}
    return env, mark, dist


def hilsplc_with(env: dict[str, str], *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "hilsplc", *args], cwd=ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _hostile_case(base: Path, kind: str, command: str) -> Outcome:
    tmp = base / f"hostile-{list(HOSTILE).index(kind)}-{command}"
    tmp.mkdir()
    env, mark, dist = hostile_env(tmp, kind, timeout=5.0)
    path, log = station(tmp, duration=0.3)
    run = tmp / "run"
    args = {"run": ["run", str(path), "--out", str(run), "-q"], "plugins": ["plugins"]}.get(command,
                                                                                              [command, str(path)])
    p = hilsplc_with(env, *args)
    try:
        out, err = p.communicate(timeout=120)
        problems = ending_problems(p.returncode, err, 0, tail=True)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
        problems = ["still running after 120 s (killed)"]
    if not mark.exists():
        problems.append("the hostile plugin was never imported (the case tests nothing)")
    named = f"plugin {HOSTILE_EP!r} from {dist} 0.3: failed to import"
    if named not in err:
        problems.append(f"no line naming the broken plugin and its distribution: {err.strip()[-300:]!r}")
    if command == "run":
        problems += check_record(run) + check_safe(log, p.pid)
        if not (run / "summary.json").exists():
            problems.append("no run was recorded")
    elif command == "safe":
        reached = {r[1] for r in witness(log) if r[0] == p.pid and r[2] == "safe"}
        if reached != {"out", "out2"}:
            problems.append(f"hilsplc safe reached {sorted(reached)}")
    elif command == "check" and "is valid" not in out:
        problems.append(f"check did not say the station is valid: {out.strip()[-200:]!r}")
    elif command == "plugins" and "hils.dynamics" not in out:
        problems.append("hilsplc plugins did not list the other plugins' types")
    return Outcome(kind, f"hilsplc {command}: exit {p.returncode}", not problems, problems,
                   kind=f"hilsplc {command}")


@pytest.mark.parametrize("kind", list(HOSTILE))
def test_a_hostile_plugin_the_station_does_not_use_breaks_only_itself(tmp_path, kind):
    """Each hostile plugin kind x (safe, check, run, plugins), through real processes, for a station of
    the witness plugin that uses none of its types but imports it (its name matches the prefix): the
    command does its work, exits 0 and names the plugin with its distribution and version."""
    commands = ["safe", "check", "run", "plugins"]
    with ThreadPoolExecutor(max_workers=3) as pool:
        outcomes = list(pool.map(lambda c: _hostile_case(tmp_path, kind, c), commands))
    for o in outcomes:
        record("a hostile plugin the station does not use", o)
    bad = [f"{o.case} ({o.detail}): {o.problems}" for o in outcomes if not o.held]
    assert not bad, bad


def _hung_import_sigterm_case(base: Path, k: int, at: float) -> Outcome:
    command = ("check", "safe", "run")[k % 3]
    tmp = base / f"hung{k}"
    tmp.mkdir()
    env, mark, _ = hostile_env(tmp, "an import that hangs", timeout=600.0)
    path, log = station(tmp)
    run = tmp / "run"
    p = hilsplc_with(env, *([command, str(path)] + (["--out", str(run), "-q"] if command == "run" else [])))
    problems = []
    deadline = time.monotonic() + 60
    while not mark.exists() and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    if not mark.exists():
        problems.append("the hung import never began")
    time.sleep(at)  # the injection: SIGTERM this long into the hung import
    sent = time.monotonic()
    p.send_signal(signal.SIGTERM)
    try:
        _, err = p.communicate(timeout=20)  # the import waits 600 s: 20 s is 'promptly' on a loaded machine
    except subprocess.TimeoutExpired:
        p.kill()
        _, err = p.communicate()
        problems.append("still running 20 s after SIGTERM")
    took = time.monotonic() - sent
    documented = 0 if command == "run" else 128 + signal.SIGTERM
    problems += ending_problems(p.returncode, err, documented, tail=True)
    said = "before the run started (nothing was opened)" if command == "run" else "interrupted by SIGTERM"
    if said not in err:
        problems.append(f"did not say {said!r}: {err.strip()[-200:]!r}")
    if run.exists() or witness(log):
        problems.append("something was opened")
    return Outcome(f"SIGTERM during a hung plugin import, hilsplc {command}",
                   f"hilsplc {command}: SIGTERM {at * 1e3:.0f} ms into the import, ended {took:.2f} s later, "
                   f"exit {p.returncode}", not problems, problems, kind=f"hilsplc {command}")


def test_sigterm_at_random_moments_of_a_hung_plugin_import_ends_the_command(tmp_path):
    """check, safe and run wait for a plugin whose import hangs (timeout 600 s): SIGTERM at a random
    moment of the wait ends each at once, documented (143; run: 0, nothing opened), 9 of 9 tries."""
    seed = 16
    try:
        campaign("SIGTERM during a hung plugin import", _hung_import_sigterm_case, tmp_path,
                 random.Random(seed), 9, 0.0, 1.0)
    except AssertionError as exc:
        raise AssertionError(f"seed {seed}: {exc}") from None


# ---- a stop signal to hilsplc status --watch of a live run --------------------------------------

def _watch_case(base: Path, k: int, at: float, run: Path) -> Outcome:
    import pty
    import threading
    sig = (signal.SIGINT, signal.SIGTERM)[k % 2]
    master, slave = pty.openpty()
    w = subprocess.Popen([sys.executable, "-m", "hilsplc", "status", str(run), "--watch", "--interval", "1"],
                         cwd=ROOT, env=ENV, stdin=slave, stdout=slave, stderr=subprocess.PIPE, text=True)
    os.close(slave)
    seen: list[bytes] = []

    def drain() -> None:
        try:
            while chunk := os.read(master, 4096):
                seen.append(chunk)
        except OSError:  # the pty closed with the process
            pass
    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    time.sleep(at)  # the injection: the signal this long into the watch (its 1 s refresh wait)
    sent = time.monotonic()
    w.send_signal(sig)
    problems = []
    try:
        _, err = w.communicate(timeout=8)  # the run goes on for ~20 s more: 8 s apart from it on a loaded machine
    except subprocess.TimeoutExpired:
        w.kill()
        _, err = w.communicate()
        problems.append(f"still watching 8 s after {sig.name}")
    took = time.monotonic() - sent
    os.close(master)
    reader.join(timeout=5)
    problems += ending_problems(w.returncode, err, 0, tail=True)
    status = json.loads((run / "status.json").read_text())
    if status.get("state") == "ended":
        problems.append("the run had ended: the case tests nothing")
    if b"scans" not in b"".join(seen):
        problems.append("the watch printed no status on its terminal")
    return Outcome(f"{sig.name} to hilsplc status --watch", f"{sig.name} at {at * 1e3:.0f} ms: ended {took:.2f} s "
                   f"later, exit {w.returncode}", not problems, problems, kind=f"{sig.name}, the run live")


def test_a_stop_signal_ends_status_watch_of_a_live_run(tmp_path):
    """hilsplc status --watch on a pty, of a live hilsplc run (realtime, 30 s): SIGINT or SIGTERM at a
    random moment ends the watch (exit 0) while the run goes on; 6 seeded tries."""
    path, _ = station(tmp_path, duration=30.0)
    run = tmp_path / "run"
    r = hilsplc("run", str(path), "--out", str(run), "-q")
    try:
        deadline = time.monotonic() + 60
        while not (run / "status.json").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert (run / "status.json").exists(), "the run wrote no status.json"
        seed = 1616
        rng = random.Random(seed)
        outcomes = [record("a stop signal to hilsplc status --watch", _watch_case(tmp_path, k, rng.uniform(0.3, 2.0),
                                                                                    run)) for k in range(6)]
        bad = [f"{o.detail}: {o.problems}" for o in outcomes if not o.held]
        assert not bad, f"seed {seed}: {bad}"
    finally:
        r.send_signal(signal.SIGTERM)
        r.communicate(timeout=60)


# ---- SIGTERM during the start-up: nothing is activated after the stop ------------------------

def _startup_term_case(base: Path, k: int, at: float) -> Outcome:
    """SIGTERM ``at`` s after the first device began to configure (each output takes 0.3 s to configure): no
    device may begin ``activate()`` after the stop was sent (10 ms allowed for the signal's delivery)."""
    from hilsplc.testing import wait_until
    tmp = base / f"startup{k}"
    tmp.mkdir()
    path, log = station(tmp, out=", configure_time: 0.3 s")
    text = path.read_text().replace("signals: {u: y}}", "signals: {u: y}, configure_time: 0.3 s}")
    path.write_text(text)
    run = tmp / "run"
    p = hilsplc("run", str(path), "--out", str(run), "-q")
    try:
        wait_until(lambda: any(r[2] == "configure" for r in witness(log)) or p.poll() is not None, 60.0,
                   what="the first configure")
        time.sleep(at)
        p.send_signal(signal.SIGTERM)
        sent = time.monotonic()
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    rows = [r for r in witness_stamped(log) if r[0] == p.pid]
    late = [f"{r[1]} activated {(r[4] - sent) * 1e3:.0f} ms after the SIGTERM" for r in rows
            if r[2] == "activate" and r[4] > sent + 0.01]
    problems = ending_problems(p.returncode, err, 0) + late + check_record(run) + check_safe(log, p.pid)
    activated = [r for r in rows if r[2] == "activate"]
    if activated and min(r[4] for r in activated) <= sent:
        kind = "after the activates began (the run then stopped)"
    else:
        kind = "before activate: no device activated"
        if activated:
            problems.append("a device was activated although the stop came before activate")
    summary = json.loads((run / "summary.json").read_text()) if (run / "summary.json").exists() else {}
    if summary.get("ended") != "stopped" or summary.get("reason") != "SIGTERM":
        problems.append(f"ended {summary.get('ended')!r} for {summary.get('reason')!r}")
    return Outcome("SIGTERM in the start-up", f"at {at * 1e3:.0f} ms after the first configure: {kind}",
                   not problems, problems, kind=kind)


def test_sigterm_at_10_random_moments_of_the_start_up_activates_nothing_after_it(tmp_path):
    """10 of 10 tries (seeded): a stop during configure or between activates means no device is activated
    after it (the executive checks the stop before each configure and each activate)."""
    seed = 1604
    outcomes = campaign("SIGTERM at a random moment of the start-up (during configure/activate)",
                        _startup_term_case, tmp_path, random.Random(seed), 10, 0.0, 0.7)
    assert any(o.kind.startswith("before activate") for o in outcomes), f"seed {seed}: {[o.kind for o in outcomes]}"


# ---- CiA 402 drives: SIGKILL at random moments of the start-up ----------------------------

def _cia402_kill_case(tmp: Path, k: int, at: float) -> Outcome:
    """``hilsplc run`` of stations/cia402-example.yaml against two emulated drives behind a fake slcan adapter,
    SIGKILLed ``at`` s after its summary.json appears (configure and activate run then): a drive that was enabled
    must leave OPERATION ENABLED by itself (its consumer heartbeat expired: quick stop) within its heartbeat
    time, whatever moment the kill hit."""
    from hilsplc.testing import wait_until
    from hilsplc_can.slcan_emulator import SlcanAdapter
    from hilsplc_cia402.emulator import ENABLED, DriveEmulator

    channel = f"fi-cia402-{os.getpid()}-{k}"
    run = tmp / f"cia402-{k}"
    consumer = 0.3  # the station's consumer_heartbeat
    with SlcanAdapter(channel) as adapter, DriveEmulator(channel, 2) as wheel, DriveEmulator(channel, 3) as carriage:
        p = subprocess.Popen([sys.executable, "-m", "hilsplc", "run", "stations/cia402-example.yaml", "--duration",
                              "30", "--out", str(run), "-q", "--set", "devices.can0.interface=slcan",
                              "--set", f"devices.can0.channel={adapter.port}",
                              "--set", "devices.can0.options={sleep_after_open: 0}"],
                             cwd=ROOT, env=ENV, text=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            wait_until(lambda: (run / "summary.json").exists() or p.poll() is not None, 60.0,
                       what="summary.json of the run")
            time.sleep(at)
            p.kill()
            killed = time.monotonic()
            p.wait(30)
            enabled = [d.node_id for d in (wheel, carriage) if d.state == ENABLED]
            try:  # the kill is the injection; the drives' own watchdog must do the rest, within its time
                wait_until(lambda: wheel.state != ENABLED and carriage.state != ENABLED, consumer + 1.0,
                           interval=0.01)
                problems = []
            except AssertionError:
                problems = [f"node {d.node_id} still OPERATION ENABLED {time.monotonic() - killed:.1f} s after the "
                            f"kill (consumer heartbeat armed: {d.last_master_heartbeat is not None})"
                            for d in (wheel, carriage) if d.state == ENABLED]
        finally:
            if p.poll() is None:
                p.kill()
                p.wait(30)
    kind = (f"killed with {len(enabled)} drive(s) enabled: each stopped by its consumer heartbeat" if enabled
            else "killed before any drive was enabled")
    return Outcome("SIGKILL in the start-up of CiA 402 drives", f"at {at * 1e3:.0f} ms after summary.json: {kind}",
                   not problems, problems, kind=kind)


@pytest.mark.slow
def test_sigkill_at_10_random_moments_of_a_cia402_start_up_leaves_no_drive_enabled(tmp_path):
    """10 of 10 tries (seeded; the seed and each moment are in the failure): a drive never stays enabled
    after a SIGKILL at any moment of the start-up (0-0.25 s after summary.json appears)."""
    pytest.importorskip("hilsplc_cia402")
    if not sys.platform.startswith("linux"):
        pytest.skip("needs a pty")
    seed = 1602
    rng = random.Random(seed)
    outcomes = [record("SIGKILL at a random moment of a CiA 402 start-up (0-0.25 s after summary.json)",
                       _cia402_kill_case(tmp_path, k, rng.uniform(0.0, 0.25))) for k in range(10)]
    bad = [f"{o.detail}: {o.problems}" for o in outcomes if not o.held]
    assert not bad, f"seed {seed}: {bad}"


# ---- one owner per piece of hardware: a second run, and hilsplc safe, on the running emulated rig -------------

RIG = ROOT / "stations" / "emulated-rig.yaml"
RIG_MARGINS = [  # the margins of a loaded machine: what is tested is the ownership, not the heartbeat timing
    "--set", "devices.wheel.watchdog=2 s", "--set", "devices.carriage.watchdog=2 s",
    "--set", "devices.wheel.consumer_heartbeat=4 s", "--set", "devices.carriage.consumer_heartbeat=4 s",
    "--set", "devices.force.max_age=2 s", "--set", "devices.x_scale.stale_timeout=4 s",
    "--set", "devices.z_scale.stale_timeout=4 s", "--set", f"scan.overrun={RELAXED}",
    *(a for dev in ("force", "x_scale", "z_scale", "wheel", "carriage")
      for a in ("--set", f"devices.{dev}.stale_limit=2 s"))]
OWNER_DURATION = 60.0
"""The runs of the second-run test: stopped once the checks are done (see _second_run_case)."""


def _rig_emulator(where: Path) -> tuple[subprocess.Popen[str], list[str]]:
    """``python -m hilsplc_rig_emulator`` in a process; the ``--set`` options that point the station at its links."""
    ports_file = where / "ports.json"
    # a coarser physics step and a slower Leptrino than the defaults (1 ms, 1200 frames/s): the emulator must keep
    # up on a loaded machine while two hilsplc processes start beside it (its SDO answers have 0.3 s)
    emu = subprocess.Popen([sys.executable, "-m", "hilsplc_rig_emulator", "--links", str(where / "links"),
                            "--ports-file", str(ports_file), "--step", "0.005", "--leptrino-rate", "200"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=ENV)
    deadline = time.monotonic() + 30
    while not ports_file.exists() and emu.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert ports_file.exists(), "the rig emulator did not start"
    links = json.loads(ports_file.read_text())["links"]
    keys = {"can": "devices.can0.channel", "leptrino": "devices.force.port", "x_scale": "devices.x_scale.port",
            "z_scale": "devices.z_scale.port"}
    return emu, [a for name, key in keys.items() for a in ("--set", f"{key}={links[name]}")]


def _refusal_problems(rc: int, out: str, err: str, what: str, holder: int) -> list[str]:
    """A refusal: exit 2, nothing on stdout, one error line naming the adapter's port and the holder's pid."""
    problems = ending_problems(rc, err, 2)
    lines = [line for line in err.splitlines() if line.strip()]
    if out.strip() or len(lines) != 1 or not lines[0].startswith(f"hilsplc: error: {what} refused: device 'can0': "
                                                                    "slcan adapter "):
        problems.append(f"not one refusal line: {err.strip()[-300:]!r}")
    elif f"is in use by pid {holder} (" not in lines[0] or "hilsplc run" not in lines[0]:
        problems.append(f"the holder (pid {holder}) is not named: {lines[0]!r}")
    return problems


def _second_run_case(base: Path, k: int, at: float, rig: list[str]) -> tuple[Outcome, Outcome]:
    tmp = base / f"owner{k}"
    tmp.mkdir()
    runs = [tmp / "first", tmp / "second"]
    # Each run is given OWNER_DURATION, far longer than the checks take even on a loaded machine, and the owner
    # is stopped (SIGTERM, as an operator would) once hilsplc safe has been refused: the owner must still run
    # while the second run and hilsplc safe try the rig. (With a 6 s duration, a loaded machine's slow start of
    # the refused run and of hilsplc safe let the owner end first, and hilsplc safe then rightly took the rig.)
    args = ["run", str(RIG), "--duration", str(OWNER_DURATION), "-q", *rig, *RIG_MARGINS]
    first = hilsplc(*args, "--out", str(runs[0]))
    time.sleep(at)  # the injection: a second run at this moment of the first one's life
    second = hilsplc(*args, "--out", str(runs[1]))
    procs = [first, second]
    deadline = time.monotonic() + 120
    while all(pr.poll() is None for pr in procs) and time.monotonic() < deadline:
        time.sleep(0.02)
    # the refused one is out; the one that took the rig first still runs: hilsplc safe now must not seize it
    safe = hilsplc("safe", str(RIG), *rig, *RIG_MARGINS)
    safe_out, safe_err = safe.communicate(timeout=60)
    running = [pr for pr in procs if pr.poll() is None]
    for pr in running:
        pr.send_signal(signal.SIGTERM)
    texts = [pr.communicate(timeout=120) for pr in procs]
    results = [(pr.returncode, *text) for pr, text in zip(procs, texts)]
    problems: list[str] = []
    winners = [i for i in (0, 1) if results[i][0] == 0]
    if len(winners) != 1:
        problems.append(f"exit statuses {[r[0] for r in results]}: not exactly one run kept the rig "
                        f"({[r[2].strip()[-200:] for r in results]})")
        kind = "no single owner"
        safe_problems = ["not checked"]
    else:
        w, loser = winners[0], 1 - winners[0]
        kind = "the first run kept the rig, the second was refused" if w == 0 else \
            "the second run took the rig first, the first was refused"
        problems += _refusal_problems(*results[loser], "run", procs[w].pid)
        if procs[w] not in running:
            problems.append("the owner had ended before hilsplc safe was refused: nothing was tested")
        summary = json.loads((runs[w] / "summary.json").read_text())
        if summary["ended"] != "stopped" or summary["fault"] is not None:
            problems.append(f"the owner noticed: ended {summary['ended']}: {summary['reason']}")
        if summary.get("device_warnings"):
            problems.append(f"the owner noticed: warnings {summary['device_warnings']}")
        problems += ending_problems(results[w][0], results[w][2], 0) + check_record(runs[w])
        lost = json.loads((runs[loser] / "summary.json").read_text()) if (runs[loser] / "summary.json").exists() else {}
        if lost.get("ended") != "refused" or lost.get("exit_code") != 2 or lost.get("scans"):
            problems.append(f"the refused run's summary says {lost.get('ended')}, exit {lost.get('exit_code')}")
        safe_problems = _refusal_problems(safe.returncode, safe_out, safe_err, "safe", procs[w].pid)
    return (Outcome("second run", f"at {at * 1e3:.0f} ms: {kind}", not problems, problems, kind=kind),
            Outcome("hilsplc safe", f"try {k}", not safe_problems, safe_problems,
                    kind="refused, naming the run that holds the rig" if not safe_problems else "NOT refused"))


@pytest.mark.slow
@pytest.mark.parametrize("half", [0, 1], ids=["tries 1-5", "tries 6-10"])
def test_a_second_run_and_hilsplc_safe_on_the_running_rig_at_10_random_moments(tmp_path, half):
    """An operator's slip, 10 times (two halves of 5, each with its own emulated rig, so that the two xdist
    workers share them): a second ``hilsplc run`` on the emulated rig (slcan adapter, Leptrino and
    two scales on ptys behind symlinks) at a random moment of the first run's life, then ``hilsplc safe``
    while one of them runs. Each time exactly one run owns the rig and runs, with no warning, until it is
    stopped (SIGTERM) once the others were refused, with a complete record; the other is refused (exit 2, one
    line naming the adapter and the owner's pid and command line); hilsplc safe is refused the same way.
    Seeded; the seed is in the failure message."""
    pytest.importorskip("hilsplc_rig_emulator")
    seed = 1616 + half
    rng = random.Random(seed)
    emu, rig = _rig_emulator(tmp_path)
    try:
        outcomes = [_second_run_case(tmp_path, k, rng.uniform(0.0, 3.0), rig) for k in range(5 * half, 5 * half + 5)]
    finally:
        emu.send_signal(signal.SIGTERM)
        emu.communicate(timeout=30)
    for run_o, safe_o in outcomes:
        record("a second `hilsplc run` on the running rig, at a random moment", run_o)
        record("`hilsplc safe` while a run owns the rig", safe_o)
    bad = [f"{o.detail}: {o.problems}" for pair in outcomes for o in pair if not o.held]
    assert not bad, f"seed {seed}: {bad}"


# ---- garbled lines from an slcan adapter, in a run ---------------------------------------------------------

def test_garbled_slcan_lines_during_a_run(tmp_path):
    """The DBC node's emulator in its own process behind the fake slcan adapter; ``hilsplc run`` of the DBC
    station on it while the adapter sends 30 garbled lines between its good frames: the run completes (exit 0),
    Fx arrives every scan, can0 counts each garbled line as one malformed_frame warning."""
    pytest.importorskip("hilsplc_can_dbc")
    emu = subprocess.Popen([sys.executable, "-m", "hilsplc_can_dbc.emulator", "--set", "ForceSensor.Fx=4.33",
                            "--set", "ForceSensor.Fz=60"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                           env=ENV)
    assert emu.stdin is not None and emu.stdout is not None
    port = emu.stdout.readline().strip()
    run = tmp_path / "run"
    p = hilsplc("run", "stations/can-dbc-example.yaml", "--duration", "4", "--out", str(run), "-q",
                "--set", "devices.can0.interface=slcan", "--set", f"devices.can0.channel={port}",
                "--set", "devices.can0.bitrate=null", "--set", "devices.can0.options={sleep_after_open: 0}",
                "--set", "devices.force.max_age=1 s", "--set", f"scan.overrun={RELAXED}", "--clock", "realtime")
    rng = random.Random(30)
    garbled = [b"t18211\r", b"\xff\xfe\x00noise\r", b"tXYZ0\r", b"FZZ\r", b"T1FFFFFFF9\r"]
    try:
        deadline = time.monotonic() + 30
        while not (run / "scan.csv").exists() or (run / "scan.csv").read_text().count("\n") < 3:
            assert time.monotonic() < deadline and p.poll() is None, "the run did not start scanning"
            time.sleep(0.05)
        for _ in range(30):
            emu.stdin.write(f"inject {rng.choice(garbled).hex()}\n")
            emu.stdin.flush()
            assert emu.stdout.readline().startswith("ok inject")
            time.sleep(rng.uniform(0.0, 0.05))
        _, err = p.communicate(timeout=60)
    finally:
        emu.stdin.close()
        emu.wait(20)
    problems = ending_problems(p.returncode, err, 0, tail=True) + check_record(run)
    summary = json.loads((run / "summary.json").read_text())
    if summary["device_warnings"] != {"can0": {"malformed_frame": 30}}:
        problems.append(f"warnings {summary['device_warnings']}")
    if summary["device_counts"]["force"]["fault"] or summary["device_counts"]["force"]["ok"] < 30:
        problems.append(f"force counts {summary['device_counts']['force']}")
    o = record("one failure in a run", Outcome("30 garbled slcan lines between good frames",
                                               f"exit {p.returncode}, counted (malformed_frame), run completed",
                                               not problems, problems))
    assert o.held, o.problems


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

def write_report(results: dict[str, list[Outcome]]) -> None:
    """docs/reliability.md from what the campaigns of a session saw (``tests/conftest.py`` calls it at its end)."""
    lines = ["# Reliability: fault injection", "",
             "Written by `tests/test_fault_injection.py` (part of the test suite; "
             "`python -m pytest tests/test_fault_injection.py` reruns it). Every case runs real `hilsplc` processes "
             "on a station of the witness plugin (`tests/witness.py`), injects one failure and checks that "
             "**safe** outputs reached every device, the **record** was intact, the exit **status** was the "
             "documented one and there was **no traceback**.", "",
             f"Latest run: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
             f"CPython {sys.version.split()[0]}, {os.cpu_count()} CPUs.", "",
             "| injected | times | held | outcomes |", "|---|---|---|---|"]
    for campaign, outcomes in results.items():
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
    failures = [f"- {c}: {o.detail}: {o.problems}" for c, os_ in results.items() for o in os_ if not o.held]
    lines += ["", "Failures:" if failures else "Every case held.", *failures, ""]
    (ROOT / "docs" / "reliability.md").write_text("\n".join(lines))

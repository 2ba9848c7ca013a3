"""Tasks at their own rates (``tasks:``): the station section, the multi-task scan loop, the record's
tables, the rate-crossing blocks, and the tools that read multi-task runs."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import fakes
import pytest
from conftest import ROOT

from hilsplc.analysis.replay import NotReplayable, replay
from hilsplc.analysis.runs import load_run, load_task_run
from hilsplc.contract.clock import VirtualClock
from hilsplc.errors import CompareError, StationError
from hilsplc.record.recorder import Recorder
from hilsplc.scan.executive import EXIT_FAULT, EXIT_OK, Executive
from hilsplc.scan.tasks import crossings, record_layout
from hilsplc.session import Session
from hilsplc.station.assembly import build


def two_tasks(name: str) -> str:
    """A station's start: a 1 ms base tick, the tasks fast (1 ms) and slow (5 ms), a sensor in fast."""
    return f"""
station: {{name: {name}}}
scan: {{period: 1 ms}}
tasks:
  fast: {{period: 1 ms}}
  slow: {{period: 5 ms}}
devices:
  sensor: {{type: fake.sensor, task: fast}}
"""


TWO = two_tasks("two") + """  actuator: {type: fake.actuator}
blocks:
  probe: {type: fake.trace, task: fast, signals: {a: y, b: y_fast}}
  seen: {type: fake.trace, signals: {a: y_fast, b: y_seen}}
  gain: {type: fake.gain, k: 2, signals: {y: y_seen}}
"""
EXP1_TASKS = ROOT / "stations/sim-exp1-hils-1khz-sensor.yaml"


def table(path: Path) -> list[dict[str, float]]:
    with open(path) as f:
        reader = csv.reader(f)
        names = [h.split("[")[0] for h in next(reader)]
        return [dict(zip(names, map(float, r))) for r in reader]


def run(station, tmp_path: Path, duration: float, name: str = "run", clock=None):
    assembly = build(station, clock or VirtualClock())
    cols, tables = record_layout(assembly)
    out = tmp_path / name
    rec = Recorder(out, assembly.image, station_text=station.text, fsync_interval=0, columns=cols, tables=tables)
    return Executive(assembly, recorder=rec, duration=duration).run(), assembly, out


# ---- the station section ----------------------------------------------------------------------

def test_tasks_give_each_component_its_task_and_period(station_from):
    st = station_from(TWO)
    assert [(t.name, t.period, t.ticks) for t in st.tasks] == [("fast", 0.001, 1), ("slow", 0.005, 5)]
    by = {s.name: s.task.name for s in st.devices + st.blocks}
    assert by == {"sensor": "fast", "actuator": "slow", "probe": "fast", "seen": "slow", "gain": "slow"}
    assert st.main_period == 0.005  # the slowest task is the default one, scan.csv's
    assembly = build(st, VirtualClock())
    periods = {c.name: c.ctx.period for c in [*assembly.devices, *assembly.blocks]}
    assert periods == {"sensor": 0.001, "actuator": 0.005, "probe": 0.001, "seen": 0.005, "gain": 0.005}
    assert st.resolved["tasks"]["slow"] == {"period": 0.005, "ticks": 5, "overrun": {
        "max_consecutive": 5, "max_scan_periods": 10.0, "grace_scans": 0}}
    assert st.resolved["devices"]["sensor"]["task"] == "fast"


def test_a_station_without_tasks_resolves_as_before(station_from):
    st = station_from(TWO.split("tasks:")[0] + "devices:\n  sensor: {type: fake.sensor}\n")
    assert st.tasks == () and "tasks" not in st.resolved and "task" not in st.resolved["devices"]["sensor"]


@pytest.mark.parametrize("edit, line, key, says", [
    (("slow: {period: 5 ms}", "slow: {period: 2.5 ms}"), 6, "tasks.slow.period",
     "not a whole multiple of the base tick scan.period = 0.001 s (2.5 ticks)"),
    (("sensor: {type: fake.sensor, task: fast}", "sensor: {type: fake.sensor, task: fsat}"), 8,
     "devices.sensor.task", "unknown task 'fsat' (did you mean 'fast'?)"),
    (("fast: {period: 1 ms}", "2fast: {period: 1 ms}"), 5, "tasks.2fast", "a task name must be an identifier"),
    (("fast: {period: 1 ms}", "fast: {period: 1 ms, prio: 3}"), 5, "tasks.fast.prio", "unknown key"),
    (("fast: {period: 1 ms}", "fast: {period: 20 s}"), 5, "tasks.fast.period", "from 1 ms to 10 s"),
    (("fast: {period: 1 ms}", "fast: {period: 1 kg}"), 5, "tasks.fast.period", "cannot convert"),
    (("fast: {period: 1 ms}", "fast: {period: 1 ms, overrun: {max_consecutive: 0}}"), 5,
     "tasks.fast.overrun.max_consecutive", "must be at least 1"),
])
def test_a_wrong_task_is_refused_at_its_line(station_from, edit, line, key, says):
    with pytest.raises(StationError) as info:
        station_from(TWO.replace(*edit))
    err = info.value
    assert err.key == key and says in err.message, (err.key, err.message)
    assert err.location is not None and err.location.line == line


def test_a_task_key_needs_a_tasks_section(station_from):
    text = "station: {name: one}\nscan: {period: 0.1}\ndevices:\n  sensor: {type: fake.sensor, task: fast}\n"
    with pytest.raises(StationError) as info:
        station_from(text)
    assert info.value.key == "devices.sensor.task" and "needs a tasks: section" in info.value.message


def test_a_task_overrun_policy_takes_the_scan_overrun_for_what_it_does_not_set(station_from):
    st = station_from(TWO.replace("scan: {period: 1 ms}", "scan: {period: 1 ms, overrun: {grace_scans: 4}}")
                      .replace("fast: {period: 1 ms}", "fast: {period: 1 ms, overrun: {max_consecutive: 2}}"))
    fast, slow = st.tasks
    assert (fast.overrun.max_consecutive, fast.overrun.grace_scans) == (2, 4)
    assert (slow.overrun.max_consecutive, slow.overrun.grace_scans) == (5, 4)


def test_stale_limits_count_in_the_scans_of_the_devices_task(station_from):
    st = station_from(TWO.replace("task: fast}", "task: fast, stale_limit: 5 ms}")
                      .replace("actuator: {type: fake.actuator}", "actuator: {type: fake.actuator, stale_limit: 5 ms}"))
    limits = {d.name: d.stale_limit for d in st.devices}
    assert limits == {"sensor": 5, "actuator": 1}


def test_mcap_records_are_allowed_for_tasks(station_from):  # a channel a table: tests/test_record_mcap.py
    assert station_from(TWO + "record: {format: both}\n").record.format == "both"


# ---- the scan loop ----------------------------------------------------------------------------

def test_faster_tasks_run_first_and_a_slow_task_reads_the_fast_value_of_its_tick(station_from, tmp_path):
    result, assembly, out = run(station_from(TWO), tmp_path, duration=0.012)
    assert result.exit_code == EXIT_OK
    calls = [(name, round(t, 9)) for name, t, _ in fakes.TRACE]
    expected = []
    for k in range(12):
        expected.append(("probe", round(k * 0.001, 9)))
        if k % 5 == 0:
            expected.append(("seen", round(k * 0.001, 9)))
    assert calls == expected
    seen = {round(t, 9): x for name, t, x in fakes.TRACE if name == "seen"}
    assert seen == {0.0: 0.0, 0.005: 0.005, 0.01: 0.01}  # the fast sensor's y = t of the same tick
    s = result.summary
    assert s["tasks"]["fast"]["scans"] == 12 and s["tasks"]["slow"]["scans"] == 3
    assert s["scans"] == 3 and s["period"] == 0.005 and s["duration"] == 0.015 and s["base_tick"] == 0.001
    assert s["crossings"] == [{"signal": "y_fast", "writer": "blocks.probe", "task": "fast",
                               "readers": {"blocks.seen": "slow"}}]
    assert s["device_counts"]["sensor"]["ok"] == 12 and s["device_counts"]["actuator"]["ok"] == 3
    assert [c.signal for c in crossings(assembly)] == ["y_fast"]


def test_each_task_has_its_table_with_its_signals_and_what_it_reads_from_others(station_from, tmp_path):
    _, _, out = run(station_from(TWO), tmp_path, duration=0.01)
    assert sorted(p.name for p in out.glob("*.csv")) == ["scan.csv", "scan.fast.csv"]
    assert (out / "scan.fast.csv").read_text().splitlines()[0] == "t[s],y[m],y_fast[m],status__sensor[1]"
    assert (out / "scan.csv").read_text().splitlines()[0] == "t[s],y_seen[m],u[m],status__actuator[1],y_fast[m]"
    fast, slow = table(out / "scan.fast.csv"), table(out / "scan.csv")
    assert [r["t"] for r in fast] == [k / 1000 for k in range(10)]
    assert [r["t"] for r in slow] == [0.0, 0.005]
    assert [r["u"] for r in slow] == [0.0, 0.01]
    run_ = load_run(out)
    assert run_.table == "scan.csv" and run_.period == 0.005 and list(run_.columns) == [
        "t", "y_seen", "u", "status__actuator", "y_fast"]
    fast_run = load_run(out, "fast")
    assert fast_run.table == "scan.fast.csv" and fast_run.period == 0.001 and len(fast_run.t) == 10


def test_a_task_that_overruns_skips_its_own_slots_and_never_the_other_tasks(station_from, tmp_path):
    # the sensor's read at its scan 3 takes 3 fast periods (virtual time)
    st = station_from(TWO, ["devices.sensor.slow_at=3", "devices.sensor.slow_periods=3"])
    result, _, out = run(st, tmp_path, duration=0.02)
    assert result.exit_code == EXIT_OK
    fast, slow = result.summary["tasks"]["fast"], result.summary["tasks"]["slow"]
    assert fast["overruns"] == 1 and fast["skipped_scans"] == 2 and fast["scans"] == 18
    assert slow["overruns"] == 0 and slow["skipped_scans"] == 0 and slow["scans"] == 4
    assert [r["t"] for r in table(out / "scan.csv")] == [0.0, 0.005, 0.01, 0.015]
    assert slow["timing"]["lateness"]["max"] > 0  # its scan at 5 ms started late (behind the fast task)
    assert load_run(out, "fast").t.size == 18  # the skipped slots are allowed gaps


def test_a_task_faults_by_its_own_overrun_policy_naming_the_task(station_from, tmp_path):
    st = station_from(TWO.replace("fast: {period: 1 ms}", "fast: {period: 1 ms, overrun: {max_consecutive: 2}}"),
                      ["devices.sensor.slow_at=2", "devices.sensor.slow_every=true", "devices.sensor.slow_periods=1.5"])
    result, _, _ = run(st, tmp_path, duration=0.05)
    assert result.exit_code == EXIT_FAULT
    assert result.fault["component"] == "tasks.fast" and "2 consecutive overruns (limit 2)" in result.reason
    assert result.summary["safe_state"]["actuator"]["safe"] == "done"


def test_a_stale_device_faults_after_its_limit_in_its_tasks_scans(station_from, tmp_path):
    st = station_from(TWO, ["devices.sensor.stale_from=4", "devices.sensor.stale_limit=3"])
    result, _, _ = run(st, tmp_path, duration=0.05)
    assert result.exit_code == EXIT_FAULT and result.fault["component"] == "devices.sensor"
    assert "no fresh data for 4 consecutive scans (stale_limit 3)" in result.reason
    assert result.summary["tasks"]["fast"]["scans"] == 7  # scans 4, 5, 6 STALE; the 4th STALE read faults


def test_an_exception_in_a_fast_block_names_it_and_its_task(station_from, tmp_path):
    st = station_from(TWO.replace("probe: {type: fake.trace, task: fast, signals: {a: y, b: y_fast}}",
                                  "probe: {type: fake.gain, task: fast, raise_at: 7, signals: {y: y, u: y_fast}}"))
    result, _, _ = run(st, tmp_path, duration=0.05)
    assert result.exit_code == EXIT_FAULT and result.fault["component"] == "blocks.probe"
    assert "ZeroDivisionError in blocks (task fast): gain blew up" in result.reason


def test_one_declared_task_records_what_the_single_scan_records(tmp_path):
    plain = Session(ROOT / "stations/sim-exp1-hils.yaml")
    one = Session(ROOT / "stations/sim-exp1-hils.yaml", overrides=["tasks={hils: {period: 0.1 s}}"])
    a, b = tmp_path / "plain", tmp_path / "one"
    assert plain.executive(a, duration=5.0).run().exit_code == EXIT_OK
    assert one.executive(b, duration=5.0).run().exit_code == EXIT_OK
    assert (a / "scan.csv").read_bytes() == (b / "scan.csv").read_bytes()


def test_a_multi_task_run_is_byte_identical_for_the_same_seed(tmp_path):
    outs = []
    for name in ("a", "b"):
        out = tmp_path / name
        assert Session(EXP1_TASKS).executive(out, duration=3.0).run().exit_code == EXIT_OK
        outs.append(out)
    for f in ("scan.csv", "scan.fast.csv"):
        assert (outs[0] / f).read_bytes() == (outs[1] / f).read_bytes()
    c = tmp_path / "c"
    Session(EXP1_TASKS, seed=2).executive(c, duration=3.0).run()
    assert (c / "scan.fast.csv").read_bytes() != (outs[0] / "scan.fast.csv").read_bytes()


def test_status_snapshots_and_the_console_report_each_task(tmp_path):
    from hilsplc.scan.status_text import format_status
    snaps = []
    session = Session(EXP1_TASKS)
    session.executive(tmp_path / "r", duration=1.0, observers=[snaps.append]).run()
    last = snaps[-1]
    assert last["tasks"]["fast"]["scans"] == 1000 and last["tasks"]["hils"]["scans"] == 10
    text = format_status({**last, "run_dir": "r"})
    assert "task fast every 0.001 s: 1000 scans" in text and "task hils every 0.1 s: 10 scans" in text
    from hilsplc.scan.status import one_line
    assert "fast 1000 scans  hils 10 scans" in one_line(last)
    assert "fast 1000 scans  0 overruns  late p99" in one_line({**last, "clock": "realtime"})


# ---- online changes in a multi-task run -------------------------------------------------------

def test_a_signal_of_the_fast_task_can_be_forced_and_the_slow_task_sees_it(tmp_path):
    session = Session(EXP1_TASKS, overrides=["live.forceable=[F_hat]"])
    out = tmp_path / "forced"
    exe = session.executive(out, duration=1.0)
    exe.online.script([{"op": "force", "key": "F_hat", "new": 20.0, "scan": 250, "source": "s"}])
    assert exe.run().exit_code == EXIT_OK
    fast, slow = table(out / "scan.fast.csv"), table(out / "scan.csv")
    assert all(r["F_hat"] == 20.0 for r in fast[250:]) and all(r["F_hat"] != 20.0 for r in fast[:250])
    assert [r["F_hat"] == 20.0 for r in slow] == [False] * 3 + [True] * 7
    assert all(abs(r["F_t"] - (r["F_hat"] - 4.33)) < 1e-12 for r in slow)


# ---- rate-crossing blocks ---------------------------------------------------------------------

RATES = two_tasks("rates") + """blocks:
  mean: {type: hils.mean, task: fast, signal: y, unit: m, output: y_mean, window: 5 ms}
  low: {type: hils.lowpass, task: fast, signal: y, unit: m, output: y_low, f_c: 50 Hz}
  step: {type: fake.const, value: 1.0, signals: {b: cmd}}
  hold: {type: hils.hold, task: fast, signal: cmd, unit: '1', output: cmd_ramp, mode: ramp, window: 5 ms}
  zoh: {type: hils.hold, task: fast, signal: cmd, unit: '1', output: cmd_held}
  seen: {type: fake.trace, signals: {a: y_mean, b: y_mean_seen}}
"""


def test_the_mean_gives_the_slow_task_the_average_of_its_last_period(station_from, tmp_path):
    import math
    result, _, out = run(station_from(RATES), tmp_path, duration=0.02)
    assert result.exit_code == EXIT_OK
    fast, slow = table(out / "scan.fast.csv"), table(out / "scan.csv")
    for k, r in enumerate(fast):  # the sensor's y = t: the mean of the samples of the last 5 ms
        window = [j / 1000 for j in range(max(0, k - 4), k + 1)]
        assert r["y_mean"] == pytest.approx(sum(window) / len(window), abs=1e-15)
    assert [round(r["y_mean_seen"], 12) for r in slow] == [0.0, 0.003, 0.008, 0.013]
    alpha = 1 - math.exp(-2 * math.pi * 50 * 0.001)
    y = 0.0
    for k, r in enumerate(fast):
        y = k / 1000 if k == 0 else y + alpha * (k / 1000 - y)
        assert r["y_low"] == pytest.approx(y, abs=1e-15)


def test_the_hold_ramps_a_slow_command_over_its_window_or_holds_it(station_from, tmp_path):
    _, _, out = run(station_from(RATES), tmp_path, duration=0.01)
    fast = table(out / "scan.fast.csv")
    # the slow task writes cmd = 1 at tick 0 after the fast task ran: the fast task sees it from tick 1
    assert [r["cmd_held"] for r in fast] == [0.0] + [1.0] * 9
    assert [round(r["cmd_ramp"], 12) for r in fast] == [0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.0, 1.0, 1.0, 1.0]


@pytest.mark.parametrize("block, key, says", [
    ("{type: hils.mean, task: fast, signal: y, unit: m, output: y_mean, window: 2.5 ms}", "blocks.b.window",
     "not a whole number of this task's periods"),
    ("{type: hils.hold, task: fast, signal: y, unit: m, output: z, mode: ramp}", "blocks.b.window",
     "mode ramp needs a window"),
    ("{type: hils.hold, task: fast, signal: y, unit: m, output: z, window: 5 ms}", "blocks.b.window",
     "window is for mode ramp"),
    ("{type: hils.mean, task: fast, signal: y, unit: m, output: y, window: 5 ms}", "blocks.b.output",
     "another signal than the input"),
])
def test_rate_blocks_refuse_what_cannot_work(station_from, block, key, says):
    text = RATES.split("blocks:")[0] + f"blocks:\n  b: {block}\n"
    with pytest.raises(StationError) as info:
        build(station_from(text), VirtualClock())
    assert info.value.key == key and says in info.value.message


# ---- tools that read runs ---------------------------------------------------------------------

def test_the_tools_read_the_table_of_the_task_asked_for(station_from, tmp_path):
    _, _, out = run(station_from(TWO), tmp_path, duration=0.01)
    single, _, plain = run(station_from(TWO.split("tasks:")[0] + "devices:\n  sensor: {type: fake.sensor}\n"
                                        "blocks:\n  g: {type: fake.gain}\n"), tmp_path, 0.5, "plain")
    assert load_task_run(out, "fast").table == "scan.fast.csv"
    assert load_task_run(plain, "fast").table == "scan.csv"  # a run without tasks has one table
    with pytest.raises(CompareError, match="no task 'fsat' \\(tasks: fast, slow\\)"):
        load_run(out, "fsat")
    with pytest.raises(CompareError, match="a run without tasks has no task 'fast'"):
        load_run(plain, "fast")
    (out / "scan.fast.csv").write_text((out / "scan.fast.csv").read_text().splitlines()[0] + "\n0.0,1,2,0\n"
                                       "0.002,1,2,0\n")
    with pytest.raises(CompareError, match="scan.fast.csv"):
        load_run(out, "fast")


def test_a_multi_task_run_replays_bit_for_bit_and_keeps_its_tasks(tmp_path, registry):
    out = tmp_path / "run"
    assert Session(EXP1_TASKS).executive(out, duration=2.0).run().exit_code == EXIT_OK
    code, again, summary = replay(out, [], tmp_path / "again", registry)
    assert code == EXIT_OK
    for f in ("scan.csv", "scan.fast.csv"):
        assert (out / f).read_bytes() == (again / f).read_bytes(), f
    checks = {n: f["differences"] for n, f in summary["devices"].items() if "differences" in f}
    assert set(checks) == {"replay_check", "replay_check_fast"}
    assert all(d["rows"] == 0 for c in checks.values() for d in c.values())
    code, changed, summary = replay(out, ["blocks.dynamics.d=0.99"], tmp_path / "changed", registry)
    assert code == EXIT_OK and summary["devices"]["replay_check"]["differences"]["v"]["rows"] > 0
    for key in ("tasks.fast.period=2 ms", "blocks.anti_alias.task=hils"):
        with pytest.raises(NotReplayable, match="in the recorded tasks"):
            replay(out, [key], tmp_path / "no", registry)
    summ = json.loads((out / "summary.json").read_text())
    summ["tasks"]["fast"]["skipped_scans"] = 3
    (out / "summary.json").write_text(json.dumps(summ))
    with pytest.raises(NotReplayable, match="task fast skipped 3 scans"):
        replay(out, [], tmp_path / "no2", registry)


def test_max_warnings_counts_per_scan_of_the_devices_own_task(station_from, tmp_path, monkeypatch):
    """A fast device warning on every 3rd of its scans is at 1/3 per scan, not 5/3 per slow scan."""
    monkeypatch.setattr(Executive, "beat_interval", lambda self: 0.0)  # a beat (and the check) every tick
    def warner(limit: float):
        st = station_from(TWO.replace("sensor: {type: fake.sensor, task: fast}",
                                      f"sensor: {{type: fake.sensor, task: fast, "
                                      f"max_warnings: {{per_scan: {limit}, window: 10 s}}}}"))
        assembly = build(st, VirtualClock())
        sensor = assembly.devices[0]
        fresh, calls = sensor.read, [0]

        def read(t: float):
            calls[0] += 1
            if calls[0] % 3 == 0:
                sensor.warn("corrupt_frame")
            return fresh(t)

        sensor.read = read
        return Executive(assembly, duration=3.0).run()

    assert warner(0.5).exit_code == EXIT_OK
    result = warner(0.2)
    assert result.exit_code == EXIT_FAULT and result.fault["component"] == "devices.sensor"
    assert "(max_warnings: 0.2 per scan over 10 s)" in result.reason


def test_a_plot_of_a_task_table_labels_its_axes_with_that_tables_units(station_from, tmp_path):
    pytest.importorskip("matplotlib")
    from hilsplc.analysis.figure_kit import axis_label
    _, _, out = run(station_from(TWO), tmp_path, duration=0.01)
    fast = load_task_run(out, "fast")
    assert axis_label([fast], "y_fast") == "y_fast [m]" and axis_label([fast], "status__sensor") == (
        "status__sensor [1]")

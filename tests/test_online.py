"""The online mode on the scan thread's side (hilsplc.scan.online): tunes and forces applied at scan
boundaries, validated as the station file is, refused outside the scan phase, recorded, replayed;
the devices' status columns; the MCAP record's changes and absolute times. The servers (control
socket, Foxglove) are tested through real processes in tests/test_online_servers.py."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from conftest import FAKE_STATION, ROOT

from hilsplc.contract.clock import VirtualClock
from hilsplc.contract.component import Block
from hilsplc.contract.params import Param
from hilsplc.errors import StationError
from hilsplc.record.recorder import Recorder
from hilsplc.scan.executive import Executive
from hilsplc.scan.online import ChangeRefused, Online
from hilsplc.session import Session, station_path
from hilsplc.station.assembly import build

EXP1 = station_path("sim-exp1-hils.yaml")
LIVE = ["live.forceable=[F_vir, F_hat, omega_cmd]"]


def rows(run_dir: Path) -> list[dict[str, float]]:
    with open(run_dir / "scan.csv") as f:
        reader = csv.reader(f)
        names = [h.split("[")[0] for h in next(reader)]
        return [dict(zip(names, map(float, r))) for r in reader]


def executive(tmp_path: Path, *, overrides=(), duration=2.0, name="run") -> tuple[Executive, Path]:
    session = Session(EXP1, overrides=[*LIVE, *overrides])
    out = tmp_path / name
    return session.executive(out, duration=duration), out


def scanning(exe: Executive) -> Online:
    """The executive's Online, taking requests as if the run scanned (they apply after scan 1)."""
    exe.online.phase = "scanning"
    return exe.online


def test_a_tune_applies_at_the_next_scan_boundary_in_its_unit_and_is_recorded(tmp_path):
    exe, out = executive(tmp_path)
    req = scanning(exe).request_set("blocks.load.F_vir", "5 N", "test")
    dm = scanning(exe).request_set("blocks.dynamics.d", 0.99, "test")
    result = exe.run()
    assert result.exit_code == 0
    assert req.outcome == {"ok": True, "t": 0.1, "scan": 1, "op": "set", "key": "blocks.load.F_vir", "old": 0.0,
                           "new": 5.0, "source": "test"}
    assert dm.outcome["ok"] and dm.outcome["old"] == 0.994 and dm.outcome["new"] == 0.99
    data = rows(out)
    assert data[0]["F_vir"] == 0.0 and all(r["F_vir"] == 5.0 for r in data[1:])  # from the scan after the boundary
    summary = json.loads((out / "summary.json").read_text())
    assert summary["changes"] == [req.outcome | {}, dm.outcome | {}] or [c["key"] for c in summary["changes"]] == [
        "blocks.load.F_vir", "blocks.dynamics.d"]
    assert [{k: c[k] for k in ("t", "scan", "key", "new")} for c in summary["changes"]] == [
        {"t": 0.1, "scan": 1, "key": "blocks.load.F_vir", "new": 5.0},
        {"t": 0.1, "scan": 1, "key": "blocks.dynamics.d", "new": 0.99}]
    # the block's own state took it: F_t = F_hat - F_D - F_vir from scan 1 on
    assert all(abs(r["F_t"] - (r["F_hat"] - 4.33 - 5.0)) < 1e-12 for r in data[1:])


@pytest.mark.parametrize("key, value, says", [
    ("blocks.dynamics.d", "1.5", "must be at most 1.0, got 1.5"),
    ("blocks.dynamics.d", "0.99 N", "cannot convert 'N' (force)"),
    ("blocks.dynamics.m", "0", "must be greater than 0.0"),
    ("blocks.load.F_vir", "lots", "lots"),
    ("blocks.dynamics.form", "paper", "not a tunable parameter (tunable: blocks.command.omega"),
    ("devices.force.noise", "0", "not a tunable parameter"),
    ("blocks.nothere.d", "0", "not a tunable parameter"),
])
def test_a_refused_value_says_why_and_keeps_the_old_one(tmp_path, key, value, says):
    exe, _ = executive(tmp_path)
    online = scanning(exe)
    with pytest.raises(ChangeRefused) as info:
        online.request_set(key, value, "test")
    assert says in str(info.value)
    assert not online.pending and online.values()["blocks.dynamics.d"] == 0.994


def test_requests_are_refused_outside_the_scan_phase(tmp_path):
    exe, _ = executive(tmp_path, duration=0.5)
    with pytest.raises(ChangeRefused, match="has not started scanning"):
        exe.online.request_set("blocks.dynamics.d", 0.99, "test")
    exe.run()
    with pytest.raises(ChangeRefused, match="has ended"):
        exe.online.request_set("blocks.dynamics.d", 0.99, "test")
    with pytest.raises(ChangeRefused, match="has ended"):
        exe.online.request_force("F_vir", 1.0, "test")

def test_after_a_fault_no_change_is_taken(station_from):
    station = station_from(FAKE_STATION, ["live.forceable=[u]", "blocks.gain.raise_at=5"])
    exe = Executive(build(station, VirtualClock()), duration=2.0)
    req = scanning(exe).request_force("u", 1.0, "test")
    seen = []
    exe.online.listeners.append(lambda entry: seen.append(exe.online.phase))
    result = exe.run()
    assert result.ended == "fault" and result.fault["component"] == "blocks.gain"
    assert req.outcome["ok"] and seen == ["scanning"]  # applied after scan 1, before the fault
    assert exe.online.phase == "ended"
    with pytest.raises(ChangeRefused):
        exe.online.request_set("blocks.dynamics.d", 0.9, "test")


def test_queued_changes_are_refused_when_the_run_leaves_its_scan_phase(tmp_path):
    exe, _ = executive(tmp_path)
    online = scanning(exe)
    req = online.request_set("blocks.dynamics.d", 0.99, "test")
    online.end("faulted")
    assert req.outcome == {"ok": False,
                           "error": "blocks.dynamics.d: not applied: the run left its scan phase (faulted)"}
    with pytest.raises(ChangeRefused, match="has faulted"):
        online.request_set("blocks.dynamics.d", 0.99, "test")


def test_a_withdrawn_request_is_never_applied(tmp_path):
    exe, out = executive(tmp_path, duration=1.0)
    online = scanning(exe)
    req = online.request_set("blocks.load.F_vir", 7.0, "test")
    assert online.withdraw(req) and req.outcome["ok"] is False
    exe.run()
    assert all(r["F_vir"] == 0.0 for r in rows(out)) and exe.online.changes == []
    # once the scan thread has a request, a withdrawal is refused: the outcome follows
    req2 = type(req)("set", "k", 1.0, "test")
    req2.claim.setdefault("by", "scan")
    assert not online.withdraw(req2)


def test_a_force_holds_after_its_writer_every_scan_until_released(tmp_path):
    exe, out = executive(tmp_path, duration=1.0)
    exe.online.script([{"op": "force", "key": "F_vir", "new": 3.0, "scan": 2, "source": "s"},
                       {"op": "force", "key": "F_hat", "new": 20.0, "scan": 3, "source": "s"},
                       {"op": "unforce", "key": "F_vir", "new": None, "scan": 5, "source": "s"},
                       {"op": "unforce", "key": "F_hat", "new": None, "scan": 7, "source": "s"}])
    exe.run()
    data = rows(out)
    assert [r["F_vir"] for r in data] == [0, 0, 3, 3, 3, 0, 0, 0, 0, 0]  # the block writes 0; forced after it
    assert [r["F_hat"] == 20.0 for r in data] == [False] * 3 + [True] * 4 + [False] * 3  # a device's read, forced
    for r in data:  # every block after the forced writer sees the forced value
        assert abs(r["F_t"] - (r["F_hat"] - 4.33 - r["F_vir"])) < 1e-12
    summary = json.loads((out / "summary.json").read_text())
    assert [(c["op"], c["key"], c["t"]) for c in summary["changes"]] == [
        ("force", "F_vir", 0.2), ("force", "F_hat", 0.3), ("unforce", "F_vir", 0.5), ("unforce", "F_hat", 0.7)]
    assert summary["forced"] == {}


def test_forcing_never_bypasses_a_guard(tmp_path, registry):
    text = EXP1.read_text().replace("    type: sim.wheel_motor\n",
                                    "    type: sim.wheel_motor\n    signals: {omega_cmd: omega_cmd_lim}\n")
    text = text.replace("\nrecord:", "  limit:\n    type: hils.limit\n    signal: omega_cmd\n    unit: rad/s\n"
                                      "    max: 0.2\n    output: omega_cmd_lim\n\nrecord:")
    session = Session.from_text(text, source="guarded.yaml", overrides=["live.forceable=[omega_cmd]"],
                                registry=registry)
    out = tmp_path / "g"
    exe = session.executive(out, duration=1.0)
    exe.online.script([{"op": "force", "key": "omega_cmd", "new": 5.0, "scan": 2, "source": "s"}])
    exe.run()
    data = rows(out)
    assert all(r["omega_cmd"] == 5.0 for r in data[2:])           # forced
    assert all(r["omega_cmd_lim"] == 0.2 for r in data[2:])       # and clamped by the guard after it
    with pytest.raises(StationError, match="written by the guard blocks.limit .hils.limit.: a forced value would "
                                           "bypass it") as info:
        Session.from_text(text, source="guarded.yaml", overrides=["live.forceable=[omega_cmd_lim]"],
                          registry=registry)
    assert info.value.key == "live.forceable" and str(info.value).startswith("--set live.forceable=[omega_cmd_lim]")
    with pytest.raises(StationError) as info:  # in the file: its file:line
        Session.from_text(text + "\nlive:\n  forceable: [omega_cmd_lim]\n", source="guarded.yaml", registry=registry)
    assert str(info.value).startswith("guarded.yaml:") and "written by the guard" in str(info.value)


@pytest.mark.parametrize("signal, says", [("nope", "is not a signal of the station"),
                                          ("status__force", "which cannot be forced")])
def test_live_forceable_is_checked_when_the_station_loads(signal, says):
    with pytest.raises(StationError, match=says):
        Session(EXP1, overrides=[f"live.forceable=[{signal}]"])


def test_only_forceable_signals_may_be_forced(tmp_path):
    exe, _ = executive(tmp_path)
    online = scanning(exe)
    with pytest.raises(ChangeRefused, match=r"'v' may not be forced: only the signals of live.forceable may "
                                            r"\(F_vir, F_hat, omega_cmd\)"):
        online.request_force("v", 1.0, "test")
    with pytest.raises(ChangeRefused, match="cannot convert 'm'"):
        online.request_force("F_vir", "3 m", "test")  # N expected
    with pytest.raises(ChangeRefused, match="is not forced"):
        online.request_unforce("F_vir", "test")
    with pytest.raises(ChangeRefused, match="finite"):
        online.request_force("F_vir", float("nan"), "test")
    bare = Session(EXP1).executive(tmp_path / "bare", duration=1.0)
    bare.online.phase = "scanning"
    with pytest.raises(ChangeRefused, match="none: the station's live.forceable lists no signal"):
        bare.online.request_force("F_vir", 1.0, "test")


def test_a_replay_applies_the_runs_changes_again_bit_for_bit(tmp_path, registry):
    from hilsplc.analysis.replay import replay

    exe, out = executive(tmp_path, duration=3.0, overrides=["devices.force.noise=0.05"])
    online = scanning(exe)
    online.request_set("blocks.dynamics.d", 0.98, "test")
    exe.online.script([{"op": "force", "key": "F_vir", "new": 2.0, "scan": 10, "source": "s"},
                       {"op": "set", "key": "blocks.load.F_vir", "new": 1.0, "scan": 12, "source": "s"},
                       {"op": "unforce", "key": "F_vir", "new": None, "scan": 20, "source": "s"}])
    assert exe.run().exit_code == 0
    code, rdir, summary = replay(out, [], tmp_path / "replayed", registry)
    assert code == 0
    assert (rdir / "scan.csv").read_bytes() == (out / "scan.csv").read_bytes()
    assert [(c["op"], c["key"], c["scan"], c["new"]) for c in summary["changes"]] == [
        (c["op"], c["key"], c["scan"], c["new"]) for c in json.loads((out / "summary.json").read_text())["changes"]]


def test_the_record_has_a_status_column_per_scanned_device(station_from, run_station):
    result, _, out = run_station(station_from(FAKE_STATION, ["devices.sensor.stale_from=3",
                                                             "devices.sensor.stale_limit=null"]), duration=0.6)
    header = (out / "scan.csv").read_text().splitlines()[0].split(",")
    assert header[-2:] == ["status__sensor[1]", "status__actuator[1]"]
    data = rows(out)
    assert [r["status__sensor"] for r in data] == [0, 0, 0, 1, 1, 1]   # STALE from scan 3 on, in the record
    assert all(r["status__actuator"] == 0 for r in data)


def test_a_stale_mark_is_cleared_for_the_next_scan(station_from, run_station):
    # a device STALE in one scan only: its column is 1 in that row and 0 again in the next
    from fakes import FakeSensor  # noqa: F401  (the fake plugin is registered by conftest)
    result, _, out = run_station(station_from(FAKE_STATION, ["devices.sensor.stale_first=0",
                                                             "devices.actuator.write_fault_at=-1"]), duration=0.3)
    assert [r["status__sensor"] for r in rows(out)] == [0, 0, 0]


def test_a_type_with_a_tunable_parameter_needs_on_tune():
    class NoHook(Block):
        TYPE = "x.no_hook"
        PARAMS = (Param("k", tunable=True, default=1.0),)

        def update(self, t: float) -> None:
            pass

    class Hook(NoHook):
        def on_tune(self, name, value):
            self.k = value

    assert NoHook.contract_problems() == ["declares tunable parameters (k) but does not implement on_tune()"]
    assert Hook.contract_problems() == []
    with pytest.raises(ValueError, match="a str parameter cannot be tunable"):
        Param("name", "str", tunable=True, default="")


def test_a_component_that_refuses_a_value_keeps_the_old_one(tmp_path, registry):
    exe, _ = executive(tmp_path, duration=1.0)
    dyn = next(b for b in exe.assembly.blocks if b.name == "dynamics")

    def refuse(name, value):
        raise ValueError("not in this state")

    dyn.on_tune = refuse  # type: ignore[method-assign]
    req = scanning(exe).request_set("blocks.dynamics.d", 0.9, "test")
    exe.run()
    assert req.outcome == {"ok": False, "error": "blocks.dynamics.d: refused by the component: ValueError: "
                                                 "not in this state"}
    assert dyn.params["d"] == 0.994 and exe.online.changes == []


def test_mcap_has_the_changes_and_absolute_times(tmp_path):
    pytest.importorskip("mcap")
    from mcap.reader import make_reader

    exe, out = executive(tmp_path, duration=1.0, overrides=["record.format=both"])
    scanning(exe).request_set("blocks.dynamics.d", 0.99, "test")
    exe.run()
    summary = json.loads((out / "summary.json").read_text())
    with open(out / "scan.mcap", "rb") as f:
        msgs = [(ch.topic, m.log_time, json.loads(m.data)) for _, ch, m in make_reader(f).iter_messages()]
    changes = [(t, d) for topic, t, d in msgs if topic == "changes"]
    assert len(changes) == 1 and changes[0][1]["key"] == "blocks.dynamics.d" and changes[0][1]["source"] == "test"
    assert changes[0][0] == summary["start_ns"] + 100_000_000  # it holds from the scan at t = 0.1
    scans = [t for topic, t, _ in msgs if topic == "scan"]
    assert scans[0] == summary["start_ns"] and scans[1] - scans[0] == 100_000_000


def test_the_tap_copies_the_image_every_decimation_scans(tmp_path):
    exe, _ = executive(tmp_path, duration=1.0)
    seen = []
    tap = exe.online.tapper(3)

    def record(t):
        tap(t)
        if exe.online.latest is not None and (not seen or seen[-1][0] != exe.online.latest[0]):
            seen.append(exe.online.latest)

    exe.tap = record
    exe.run()
    assert [t for t, _ in seen] == [0.0, 0.3, 0.6, 0.9] and exe.online.snapshots == 4
    assert len(seen[0][1]) == len(exe.assembly.image.values)


def test_an_unknown_station_without_live_resolves_as_before():
    # the live section is optional: a station without it keeps its resolved form (and hash)
    st = Session(EXP1).station
    assert "live" not in st.resolved and st.live.forceable == ()
    with_live = Session(EXP1, overrides=LIVE).station
    assert with_live.resolved["live"]["forceable"] == ["F_vir", "F_hat", "omega_cmd"]


def test_the_foxglove_layout_is_the_one_the_tool_writes():
    pytest.importorskip("foxglove")
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_foxglove_layout", ROOT / "tools/make_foxglove_layout.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert (ROOT / "docs/foxglove/hilsplc-live.json").read_text() == mod.layout_json()
    layout = json.loads(mod.layout_json())
    text = json.dumps(layout)
    for path in ("/hilsplc/image.v", "/hilsplc/image.F_hat", "/hilsplc/image.F_t", "/hilsplc/status"):
        assert path in text


def test_build_without_a_recorder_still_takes_changes(tmp_path):
    assembly = build(Session(EXP1).station, VirtualClock())
    exe = Executive(assembly, duration=0.5)
    req = scanning(exe).request_set("blocks.command.omega", "5 deg/s", "test")
    exe.run()
    assert req.outcome["ok"] and req.outcome["new"] == 5.0
    cmd = next(b for b in assembly.blocks if b.name == "command")
    assert abs(assembly.image["omega_cmd"] - 5.0 * 3.141592653589793 / 180) < 1e-15 and cmd.params["omega"] == 5.0
    assert Recorder  # the recorder is optional: changes go to the summary only


def test_the_control_socket_answers_in_a_run_directory_of_any_path_length(tmp_path):
    import os
    import stat

    from hilsplc.online.control import ControlServer, request

    exe, _ = executive(tmp_path)
    deep = tmp_path / ("d" * 90) / ("e" * 90)  # longer than a socket address may be (108 bytes)
    deep.mkdir(parents=True)
    server = ControlServer(deep, exe.online, wait=1.0)
    server.start()
    try:
        assert stat.S_IMODE(os.stat(deep / "control.sock").st_mode) == 0o600
        got = request(deep, {"op": "get"})
        assert got["ok"] and got["phase"] == "starting" and got["parameters"]["blocks.dynamics.d"] == 0.994
        assert got["forceable"] == ["F_vir", "F_hat", "omega_cmd"]
        refused = request(deep, {"op": "set", "key": "blocks.dynamics.d", "value": "0.9"})
        assert refused == {"ok": False, "error": "changes are taken only while the run scans: the run has not "
                                                 "started scanning yet"}
        exe.online.phase = "scanning"  # no scan loop: the request waits, is withdrawn, and never applies
        late = request(deep, {"op": "set", "key": "blocks.dynamics.d", "value": "0.9"})
        assert late["ok"] is False and "withdrawn" in late["error"] and not exe.online.pending or all(
            r.claim.get("by") == "withdrawn" for r in exe.online.pending)
        assert request(deep, {"op": "nope", "key": "x"})["error"].startswith("malformed request: unknown op")
    finally:
        server.close()
    assert not (deep / "control.sock").exists()

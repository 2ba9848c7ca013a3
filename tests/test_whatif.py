"""hilsplc whatif: a recorded run's station re-run closed loop on the simulated testbed, against replay."""
from __future__ import annotations

import json

import pytest
from conftest import ROOT

from hilsplc.analysis.whatif import RecordedRun, substitute, whatif
from hilsplc.cli import main
from hilsplc.errors import UsageError
from hilsplc.scan.stop import StopRequest
from hilsplc.station.registry import load_registry

EXP1 = str(ROOT / "stations" / "sim-exp1-hils.yaml")
SHORT = ("--set", "scan.duration=20")  # the issue's case, shortened: the record and the fresh run


def hilsplc(*args: object) -> int:
    return main([str(a) for a in args], stop=StopRequest())


def summary(run_dir):
    return json.loads((run_dir / "summary.json").read_text())


def error(capsys, hils, actual) -> float:
    capsys.readouterr()
    assert hilsplc("compare", hils, actual, "--json") == 0
    return float(json.loads(capsys.readouterr().out)["average_relative_error"])


def test_the_issues_case_whatif_closes_the_loop_where_replay_does_not(tmp_path, capsys):
    rec, fresh = tmp_path / "d0.994", tmp_path / "d0.990"
    assert hilsplc("run", EXP1, *SHORT, "--out", rec, "-q") == 0
    assert hilsplc("run", EXP1, *SHORT, "--set", "blocks.dynamics.d=0.990", "--out", fresh, "-q") == 0
    assert hilsplc("replay", rec, "--set", "blocks.dynamics.d=0.990", "--out", tmp_path / "replay") == 0
    assert "changes what the blocks command to the devices" in capsys.readouterr().err  # replay says so
    assert hilsplc("whatif", rec, "--set", "blocks.dynamics.d=0.990", "--out", tmp_path / "whatif") == 0
    out = capsys.readouterr().out
    assert "closed loop on the simulated testbed (soil: recorded)" in out and "ended: duration" in out
    assert f"record: {tmp_path / 'whatif'}" in out
    assert hilsplc("whatif", rec, "--set", "blocks.dynamics.d=0.990", "--calibrate", "--out", tmp_path / "cal") == 0
    replayed = error(capsys, tmp_path / "replay", fresh)
    closed = error(capsys, tmp_path / "whatif", fresh)
    calibrated = error(capsys, tmp_path / "cal", fresh)
    assert replayed > 0.3  # the recorded force does not react to the changed motion
    assert closed == 0.0  # the recorded station, seed and soil: the fresh run itself
    assert (tmp_path / "whatif" / "scan.csv").read_bytes() == (fresh / "scan.csv").read_bytes()
    assert calibrated < 0.01  # on the soil fitted to the record itself
    s = summary(tmp_path / "cal")
    assert s["whatif"]["soil"] == "calibrated" and s["whatif"]["fit"]["soil"]["phi"] > 0
    assert (tmp_path / "cal" / "soil.yaml").is_file()
    assert s["resolved_station"]["devices"]["testbed"]["phi"] == s["whatif"]["fit"]["soil"]["phi"]
    # the what-if is a run like any other: its overrides re-run it (and it can be replayed)
    sets = [a for o in s["overrides"] for a in ("--set", o)]
    assert hilsplc("run", EXP1, "--out", tmp_path / "again", "-q", *sets) == 0
    assert (tmp_path / "again" / "scan.csv").read_bytes() == (tmp_path / "cal" / "scan.csv").read_bytes()


def test_whatif_without_changes_reproduces_the_run_and_soil_takes_a_soil_file(tmp_path, capsys):
    rec = tmp_path / "run"
    assert hilsplc("run", EXP1, "--duration", 5, "--out", rec, "-q") == 0
    code, out, s = whatif(rec, [], None, load_registry())
    assert code == 0 and out.parent == rec and out.name.startswith("whatif-")
    assert (out / "scan.csv").read_bytes() == (rec / "scan.csv").read_bytes()
    assert s["whatif_of"] == str(rec) and s["whatif"]["substituted"] == {}
    assert hilsplc("whatif", rec, "--soil", "paper-fit", "--out", tmp_path / "pf") == 0
    s = summary(tmp_path / "pf")
    assert s["whatif"]["soil"] == "paper-fit" and s["resolved_station"]["devices"]["testbed"]["soil"] is None
    assert (tmp_path / "pf" / "scan.csv").read_bytes() != (rec / "scan.csv").read_bytes()
    with pytest.raises(SystemExit, match="2"):  # one or the other
        hilsplc("whatif", rec, "--soil", "toyoura", "--calibrate")
    assert hilsplc("whatif", rec, "--soil", "no-such-soil", "--out", tmp_path / "x") == 2
    assert "--soil" in capsys.readouterr().err
    assert hilsplc("replay", rec, "--out", tmp_path / "re") == 0
    assert hilsplc("whatif", tmp_path / "re") == 2  # a replay: what-if the run it replays
    assert "a replay (of" in capsys.readouterr().err


# a rig's record (stations/rig-single-wheel.yaml's devices and signals): no hardware needed to re-run it
RIG_DEVICES = {"can0": "can.bus", "force": "leptrino.ft_sensor", "wheel": "cia402.drive",
               "carriage": "cia402.drive", "z_scale": "serial.scale"}
RIG_SIGNALS = [("F_hat", "N", "devices.force", ["blocks.dynamics"]), ("Fz", "N", "devices.force", []),
               ("omega", "rad/s", "devices.wheel", []), ("wheel_angle", "rad", "devices.wheel", []),
               ("wheel_statusword", "1", "devices.wheel", []), ("v_c", "m/s", "devices.carriage", []),
               ("x", "m", "devices.carriage", []), ("carriage_statusword", "1", "devices.carriage", []),
               ("sinkage", "m", "devices.z_scale", []), ("omega_cmd", "rad/s", "blocks.command", ["devices.wheel"]),
               ("F_vir", "N", "blocks.load", ["blocks.dynamics"]), ("F_t", "N", "blocks.dynamics", []),
               ("a", "m/s^2", "blocks.dynamics", []), ("v", "m/s", "blocks.dynamics",
                                                       ["devices.carriage", "blocks.guard"])]


def rig_record(tmp_path, signals=RIG_SIGNALS):
    out = tmp_path / "rig"
    out.mkdir()
    (out / "station.yaml").write_text((ROOT / "stations" / "rig-single-wheel.yaml").read_text())
    (out / "summary.json").write_text(json.dumps({
        "station": "rig-single-wheel", "seed": 1, "overrides": [], "period": 0.1, "duration": 5.0,
        "resolved_station": {"devices": {n: {"type": t} for n, t in RIG_DEVICES.items()}},
        "signals": [{"name": n, "unit": u, "writer": w, "readers": r} for n, u, w, r in signals]}))
    return out


def test_a_rigs_run_runs_on_the_simulated_testbed_in_place_of_its_devices(tmp_path, capsys):
    rig = rig_record(tmp_path)
    plan = substitute(RecordedRun(rig))
    assert plan.substituted == {"can0": [], "force": ["force"], "wheel": ["wheel"],
                                "carriage": ["carriage", "carriage_x"], "z_scale": ["z_scale"]}
    assert {x["signal"] for x in plan.not_simulated} == {"Fz", "wheel_angle", "wheel_statusword", "carriage_statusword"}
    assert hilsplc("whatif", rig, "--set", "blocks.dynamics.d=0.990", "--set", "devices.testbed.W=60 N",
                   "--out", tmp_path / "w") == 0
    assert "can0 -> left out; force -> force;" in capsys.readouterr().out
    s = summary(tmp_path / "w")
    devices = s["resolved_station"]["devices"]
    assert devices["testbed"]["type"] == "sim.testbed" and devices["testbed"]["W"] == 60.0
    assert devices["carriage"] == {**devices["carriage"], "type": "sim.carriage", "mode": "servo",
                                   "signals": {"v_cmd": "v", "v_c": "v_c"}}
    assert devices["z_scale"]["axis"] == "vertical" and devices["carriage_x"]["axis"] == "horizontal"
    assert s["ended"] == "duration" and s["scans"] == 50 and s["clock"] == "virtual"


def test_a_rig_device_the_testbed_cannot_stand_in_for_is_refused_by_name(tmp_path):
    read_status = [(n, u, w, ["blocks.guard"] if n == "wheel_statusword" else r) for n, u, w, r in RIG_SIGNALS]
    with pytest.raises(UsageError, match=r"device wheel \(cia402.drive; reads omega_cmd.*a block reads its "
                                         r"wheel_statusword \[1\], which no simulated device measures"):
        substitute(RecordedRun(rig_record(tmp_path, read_status)))
    (tmp_path / "rig").rename(tmp_path / "rig1")
    load_cmd = [*RIG_SIGNALS, ("W_cmd", "N", "blocks.load", ["devices.force"])]
    with pytest.raises(UsageError, match=r"device force \(leptrino.ft_sensor; reads W_cmd \[N\].*one wheel-speed"):
        substitute(RecordedRun(rig_record(tmp_path, load_cmd)))

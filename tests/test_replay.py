"""hilsplc replay: the blocks of a recorded run re-run on its recorded device inputs."""
from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import ROOT

from hilsplc.analysis.replay import NotReplayable, differences, replay
from hilsplc.cli import main
from hilsplc.scan.stop import StopRequest
from hilsplc.station.registry import load_registry

EXP1 = str(ROOT / "stations" / "sim-exp1-hils.yaml")
# a stateful station: the adaptive damping (its estimator and d schedule carry state from scan to
# scan) and band-limited noise drawn from the run's seed, entering the dynamics as a force
STATEFUL = ("--set", "blocks.dynamics.form=adaptive", "--set", "blocks.dynamics.forces=[F_dist]",
            "--set", "blocks.noise={type: hils.disturbance, shape: noise, std: 0.5 N, cutoff: 2 Hz}")


def hilsplc(*args: object) -> int:
    return main([str(a) for a in args], stop=StopRequest())


def record(tmp_path, *args: object, duration: float = 10.0, name: str = "run"):
    out = tmp_path / name
    assert hilsplc("run", EXP1, "--duration", duration, "--out", out, "-q", *args) == 0
    return out


def columns(run_dir):
    text = (run_dir / "scan.csv").read_text().splitlines()
    names = [h.split("[")[0] for h in text[0].split(",")]
    data = np.array([[float(x) for x in line.split(",")] for line in text[1:]])
    return {n: data[:, k] for k, n in enumerate(names)}


def summary(run_dir):
    return json.loads((run_dir / "summary.json").read_text())


@pytest.mark.parametrize("extra", [(), STATEFUL], ids=["exp1-hils", "adaptive+seeded-noise"])
def test_replay_without_changes_reproduces_every_column_bit_for_bit(tmp_path, extra, capsys):
    run = record(tmp_path, *extra)
    assert summary(run)["replayable"] is True
    assert hilsplc("replay", run, "--out", tmp_path / "re") == 0
    assert (tmp_path / "re" / "scan.csv").read_bytes() == (run / "scan.csv").read_bytes()
    s = summary(tmp_path / "re")
    assert s["replay_of"] == str(run) and s["ended"] == "duration" and s["scans"] == summary(run)["scans"]
    assert all(d["rows"] == 0 for d in differences(s).values())
    assert "differ from the recording: none" in capsys.readouterr().out
    if extra:  # the noise is really there, and really from the recorded seed
        assert np.std(columns(run)["F_dist"]) > 0.1
        assert hilsplc("replay", run, "--set", "station.seed=7", "--out", tmp_path / "seed7") == 0
        assert not np.array_equal(columns(tmp_path / "seed7")["F_dist"], columns(run)["F_dist"])


def test_replay_builds_no_device(tmp_path, monkeypatch):
    run = record(tmp_path, duration=2.0)
    reg = load_registry()

    def touched(self, *a, **k):
        raise AssertionError(f"replay constructed device {type(self).__name__}")

    for t in reg.devices.values():
        monkeypatch.setattr(t.cls, "__init__", touched)
    code, out, s = replay(run, [], tmp_path / "re", reg)
    assert code == 0 and s["scans"] == 20
    assert (out / "scan.csv").read_bytes() == (run / "scan.csv").read_bytes()


def test_replay_with_another_d_gives_what_the_blocks_would_have_commanded(tmp_path):
    run = record(tmp_path)
    assert hilsplc("replay", run, "--set", "blocks.dynamics.d=0.99") == 0
    (re,) = run.glob("replay-*")  # the default place: inside the run directory
    rec, new = columns(run), columns(re)
    for sig in ("t", "F_hat", "omega", "v_c", "x", "sinkage"):  # the recorded device inputs, unchanged
        assert np.array_equal(new[sig], rec[sig])
    # the effective-mass form by hand on the recorded force: v_t = v_{t-1} + (1 - d) (F_hat - F_D) / m dt
    v = np.cumsum((1 - 0.99) * (rec["F_hat"] - 4.33) / 10.0 * 0.1)
    np.testing.assert_allclose(new["v"], v, rtol=1e-12, atol=1e-15)
    assert not np.allclose(new["v"], rec["v"])
    s = summary(re)
    assert s["overrides"][-1] == "blocks.dynamics.d=0.99" and s["resolved_station"]["blocks"]["dynamics"]["d"] == 0.99
    assert differences(s)["v"]["rows"] == len(v)
    # compare reads a replay as any run
    assert hilsplc("compare", re, run, "--json") == 0
    assert hilsplc("replay", re, "--out", tmp_path / "re2") == 0  # and a replay replays
    assert (tmp_path / "re2" / "scan.csv").read_bytes() == (re / "scan.csv").read_bytes()


def test_compare_of_an_unchanged_replay_finds_no_error(tmp_path, capsys):
    run = record(tmp_path, duration=30.0)
    assert hilsplc("replay", run, "--out", tmp_path / "re") == 0
    capsys.readouterr()
    assert hilsplc("compare", tmp_path / "re", run, "--json") == 0
    assert json.loads(capsys.readouterr().out)["average_relative_error"] == 0.0


GUARD = "blocks.guard={type: hils.divergence_guard, max_abs: 0.012 m/s, reversals: 0}"  # v reaches it mid-way


def test_a_faulted_run_replays_up_to_its_last_row(tmp_path):
    out = tmp_path / "run"
    assert hilsplc("run", EXP1, "--duration", 30, "--out", out, "-q", "--set", GUARD) == 3
    rows = len((out / "scan.csv").read_text().splitlines()) - 1
    assert summary(out)["fault"]["component"] == "blocks.guard" and 0 < rows < 300
    assert hilsplc("replay", out, "--out", tmp_path / "re") == 0
    assert (tmp_path / "re" / "scan.csv").read_bytes() == (out / "scan.csv").read_bytes()
    assert summary(tmp_path / "re")["scans"] == rows


def test_a_block_fault_in_the_replay_ends_it_with_the_rows_before(tmp_path):
    run = record(tmp_path, duration=30.0)
    code, out, s = replay(run, [GUARD], tmp_path / "re", load_registry())
    assert code == 3 and s["ended"] == "fault" and s["fault"]["component"] == "blocks.guard"
    assert "blocks.guard: " in s["reason"] and " at t = " in s["reason"]
    assert len((out / "scan.csv").read_text().splitlines()) - 1 == s["scans"] < 300
    assert (run / "scan.csv").read_text().startswith((out / "scan.csv").read_text())  # the guard writes no signal


def not_replayable(run, *sets, match):
    with pytest.raises(NotReplayable, match=match):
        replay(run, list(sets), None, load_registry())


def test_not_replayable_cases_say_why(tmp_path, capsys):
    run = record(tmp_path, duration=2.0)
    # a block reading a signal no device wrote and no block computes
    not_replayable(run, "blocks.dynamics.forces=[F_push]",
                   match=r"not replayable: .*signal 'F_push' is read by blocks.dynamics but written by no device")
    # the inputs and their times are the recording's
    not_replayable(run, "devices.force.noise=0", match=r"--set devices.force.noise=0: .*cannot change")
    not_replayable(run, "scan.period=0.05", match="scan.period cannot change")
    # rows missing in the middle of the record
    lines = (run / "scan.csv").read_text().splitlines(keepends=True)
    holed = tmp_path / "holed"
    holed.mkdir()
    for f in ("summary.json", "station.yaml"):
        (holed / f).write_bytes((run / f).read_bytes())
    (holed / "scan.csv").write_text("".join(lines[:5] + lines[6:]))
    not_replayable(holed, match=r"holed/scan.csv: not replayable: rows are missing: 1 slots .* skipped 0 scans")
    (holed / "scan.csv").write_text("".join(lines[:1] + lines[2:]))
    not_replayable(holed, match=r"scan.csv:2: not replayable: the first row is at t = 0.1 s")
    (holed / "scan.csv").write_text("".join(lines[:3] + ["0.2,x\n"] + lines[3:]))
    not_replayable(holed, match=r"scan.csv:4: not replayable: malformed row")
    # a record made before signals had their writers
    s = summary(run)
    for sig in s["signals"]:
        del sig["writer"]
    (holed / "scan.csv").write_bytes((run / "scan.csv").read_bytes())
    (holed / "summary.json").write_text(json.dumps(s))
    not_replayable(holed, match="summary.json: not replayable: it does not say which component wrote each signal")
    # on the command line: exit 2, one message, no traceback
    capsys.readouterr()
    assert hilsplc("replay", holed) == 2
    err = capsys.readouterr().err
    assert "hilsplc: error:" in err and "not replayable" in err and "Traceback" not in err
    assert hilsplc("replay", tmp_path / "nowhere") == 2


def test_an_mcap_only_record_says_it_is_not_replayable(tmp_path):
    run = record(tmp_path, "--set", "record.format=mcap", duration=1.0)
    s = summary(run)
    assert s["replayable"] is False and "record.format is mcap" in s["replay"]["not_replayable"]
    not_replayable(run, match="summary.json: not replayable: record.format is mcap")


def test_a_killed_run_replays_its_complete_rows(tmp_path):
    run = record(tmp_path, duration=3.0)
    killed = tmp_path / "killed"
    killed.mkdir()
    (killed / "station.yaml").write_bytes((run / "station.yaml").read_bytes())
    s = summary(run)
    start = {k: v for k, v in s.items() if k not in ("reason", "fault", "exit_code", "skipped_scans", "duration",
                                                      "timing", "safe_state")}
    (killed / "summary.json").write_text(json.dumps({**start, "ended": None, "scans": 0}))  # as written at the start
    text = (run / "scan.csv").read_text()
    (killed / "scan.csv").write_text(text[:-7])  # the last row cut off by the kill
    code, out, r = replay(killed, [], tmp_path / "re", load_registry())
    assert code == 0 and r["scans"] == 29
    assert (out / "scan.csv").read_text() == text[:text.rindex("\n", 0, -1) + 1]


def test_skipped_scans_stay_skipped(tmp_path):
    run = record(tmp_path, duration=3.0)
    lines = (run / "scan.csv").read_text().splitlines(keepends=True)
    gap = tmp_path / "gap"
    gap.mkdir()
    (gap / "station.yaml").write_bytes((run / "station.yaml").read_bytes())
    (gap / "summary.json").write_text(json.dumps({**summary(run), "skipped_scans": 1, "scans": 29}))  # an overrun
    (gap / "scan.csv").write_text("".join(lines[:11] + lines[12:]))  # the slot at t = 1.0 s was skipped
    code, out, r = replay(gap, [], tmp_path / "re", load_registry())
    assert code == 0 and r["scans"] == 29 and r["skipped_scans"] == 1
    assert list(columns(out)["t"]) == list(columns(gap)["t"]) and 1.0 not in columns(out)["t"]


def test_a_rig_record_replays_without_its_hardware_or_its_device_plugins(tmp_path, monkeypatch):
    # a record as a rig run leaves it (Leptrino sensor, CiA 402 drives on CAN, serial scale), made here from
    # the station's own wiring: the replay must build none of those devices, nor need their plugins
    from hilsplc.contract.clock import VirtualClock
    from hilsplc.station.assembly import build
    from hilsplc.station.registry import Registry
    from hilsplc.station.spec import load_station

    path = ROOT / "stations" / "rig-single-wheel.yaml"
    reg = load_registry()
    image = build(load_station(path, reg), VirtualClock()).image
    run = tmp_path / "rig"
    run.mkdir()
    (run / "station.yaml").write_bytes(path.read_bytes())
    (run / "summary.json").write_text(json.dumps({
        "station": "rig-single-wheel", "station_file": str(path), "period": 0.1, "overrides": [], "ended": None,
        "replayable": True, "replay": {"seed": 1},
        "signals": [{"name": s.name, "unit": s.unit, "writer": s.writer} for s in image.signals]}))
    rows = ["t[s]," + ",".join(image.header())]
    for k in range(50):
        values = [12.0 if s.name == "F_hat" else 0.0 for s in image.signals]  # a steady pull, the rest at rest
        rows.append(",".join(map(repr, [k / 10, *values])))
    (run / "scan.csv").write_text("\n".join(rows) + "\n")
    blocks_only = Registry(plugins=reg.plugins, devices={}, blocks=reg.blocks, broken=[])
    code, out, s = replay(run, [], tmp_path / "re", blocks_only)
    assert code == 0 and s["scans"] == 50
    v = columns(out)["v"]  # the dynamics on the recorded pull: (1 - d) (F_hat - F_D) / m dt per scan
    np.testing.assert_allclose(np.diff(v), (1 - 0.994) * (12.0 - 4.33) / 10.0 * 0.1, rtol=1e-9)


SLIP = "blocks.slip={type: hils.slip, r: 0.1 m}"  # a monitor: reads v and omega, no device reads its slip


def test_a_change_inside_the_loop_warns_naming_the_recorded_inputs_it_would_have_changed(tmp_path, caplog):
    run = record(tmp_path, "--set", SLIP, duration=2.0)
    with caplog.at_level("WARNING", logger="hilsplc"):
        code, out, s = replay(run, ["blocks.dynamics.d=0.99"], tmp_path / "re", load_registry())
    assert code == 0
    (warning,) = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert "replay: --set blocks.dynamics.d=0.99" in warning and "v of blocks.dynamics" in warning
    assert "devices.carriage" in warning and "F_hat from device force (read by blocks.dynamics)" in warning
    assert "hilsplc whatif" in warning
    inputs = summary(out)["replay"]["open_loop_inputs"]
    assert inputs[0] == {"signal": "F_hat", "device": "force", "read_by": ["dynamics"]}  # the one closing the loop
    assert {i["signal"] for i in inputs} == {"F_hat", "omega", "v_c", "x", "sinkage"}  # every recorded input
    loop = summary(out)["replay"]["open_loop"]
    assert loop["blocks"] == ["dynamics", "slip"] and loop["commands"] == [
        {"signal": "v", "writer": "dynamics", "devices": ["carriage"]}]
    # through the wiring: the load's F_vir reaches the carriage through the dynamics
    caplog.clear()
    with caplog.at_level("WARNING", logger="hilsplc"):
        _, out, _ = replay(run, ["blocks.load.F_vir=1 N"], tmp_path / "re2", load_registry())
    assert summary(out)["replay"]["open_loop"]["blocks"] == ["load", "dynamics", "slip"]
    assert any("blocks.load.F_vir" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize("change", ["blocks.slip.v_eps=0.001 m/s", GUARD, "record.fsync_interval=2 s"],
                         ids=["monitor-block", "added-guard", "record"])
def test_a_change_outside_the_loop_gives_no_warning(tmp_path, caplog, change):
    run = record(tmp_path, "--set", SLIP, duration=2.0)
    with caplog.at_level("WARNING", logger="hilsplc"):
        code, out, _ = replay(run, [change], tmp_path / "re", load_registry())
    assert code in (0, 3)
    assert not [r for r in caplog.records if r.levelname == "WARNING"]
    assert summary(out)["replay"]["open_loop_inputs"] == [] and summary(out)["replay"]["open_loop"] is None

"""The online mode through real processes: ``hilsplc run`` on the real-time clock, changed through its
control socket by ``hilsplc set/force/unforce``, and watched and changed through its Foxglove live
server by a WebSocket client (tests/foxglove_client.py) speaking the SDK's subprotocol.

Each run lasts until the test is done with it (then SIGTERM: a stop, exit 0), so a loaded machine
makes the test slower, never wrong; no timing is asserted."""
from __future__ import annotations

import csv
import json
import os
import re
import signal
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT

from hilsplc.testing import wait_until

pytestmark = [pytest.mark.slow, pytest.mark.realtime]

STATION = ROOT / "stations" / "sim-exp1-hils.yaml"
LIVE = "live.forceable=[F_vir, F_hat]"
WAIT = 60.0  # generous: a loaded machine starts processes slowly


def hilsplc(*args: object, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hilsplc", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


def start(out: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "hilsplc", "run", str(STATION), "--clock", "realtime",
                             "--duration", "600", "--out", str(out), "--set", LIVE, *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def status(out: Path) -> dict:
    try:
        return json.loads((out / "status.json").read_text())
    except (OSError, ValueError):
        return {}


def scanning(out: Path) -> dict:
    return wait_until(lambda: (s := status(out)).get("online") == "scanning" and s.get("scans", 0) > 0 and s,
                      WAIT, what=lambda: f"the run scanning ({status(out)})")


def stop(proc: subprocess.Popen[str]) -> tuple[str, str]:
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=WAIT)
    assert proc.returncode == 0, err
    return out, err


def rows(run_dir: Path) -> list[dict[str, float]]:
    with open(run_dir / "scan.csv") as f:
        reader = csv.reader(f)
        names = [h.split("[")[0] for h in next(reader)]
        return [dict(zip(names, map(float, r))) for r in reader]


def test_set_force_unforce_through_the_control_socket(tmp_path):
    out = tmp_path / "run"
    proc = start(out)
    try:
        scanning(out)
        sock = out / "control.sock"
        mode = os.stat(sock).st_mode
        assert stat.S_ISSOCK(mode) and stat.S_IMODE(mode) == 0o600  # owner-only
        ok = hilsplc("set", out, "blocks.dynamics.d=0.99")
        assert ok.returncode == 0, ok.stderr
        assert re.match(r"blocks\.dynamics\.d = 0\.99 \(was 0\.994\), from t = [0-9.]+ s \(after scan \d+\); "
                        r"source: control socket: user \S+ \(uid \d+, pid \d+\)", ok.stdout), ok.stdout
        for args, says in [(("set", out, "blocks.dynamics.d=1.5"), "must be at most 1.0, got 1.5"),
                           (("set", out, "blocks.dynamics.form=paper"), "not a tunable parameter"),
                           (("force", out, "v=1"), "'v' may not be forced: only the signals of live.forceable"),
                           (("unforce", out, "F_vir"), "F_vir is not forced"),
                           (("set", out, "blocks.dynamics.d"), "expected KEY=VALUE")]:
            bad = hilsplc(*args)
            assert bad.returncode == 2 and says in bad.stderr, (args, bad.stderr)
        forced = hilsplc("force", out, "F_vir=5 N")
        assert forced.returncode == 0 and "F_vir = 5.0 (was 0.0)" in forced.stdout, forced.stderr
        shown = wait_until(lambda: "FORCED" in (r := hilsplc("status", out)).stdout and r.stdout, WAIT,
                           what="hilsplc status marking F_vir forced")
        assert re.search(r"^\s+F_vir\s+5\.0 N  FORCED$", shown, re.M), shown
        assert re.search(r"^\s+v\s+\S+ m/s$", shown, re.M), shown
        assert "device force: OK " in shown and "; state OK" in shown, shown
        assert "tunable parameters: " in shown and "'blocks.dynamics.d': 0.99" not in shown
        assert "blocks.dynamics.d = 0.99" in shown and "control socket: " in shown
        released = hilsplc("unforce", out, "F_vir")
        assert released.returncode == 0 and "F_vir unforced (was 5.0)" in released.stdout, released.stderr
    finally:
        if proc.poll() is None:
            stop(proc)
    assert not (out / "control.sock").exists()
    gone = hilsplc("set", out, "blocks.dynamics.d=0.98")
    assert gone.returncode == 2 and "does not exist: the run has ended" in gone.stderr
    summary = json.loads((out / "summary.json").read_text())
    changes = summary["changes"]
    assert [(c["op"], c["key"], c["new"]) for c in changes] == [
        ("set", "blocks.dynamics.d", 0.99), ("force", "F_vir", 5.0), ("unforce", "F_vir", None)]
    assert all(c["source"].startswith("control socket: user ") for c in changes)
    assert summary["forced"] == {}
    t_on, t_off = changes[1]["t"], changes[2]["t"]
    for r in rows(out):
        assert (r["F_vir"] == 5.0) == (t_on <= r["t"] < t_off), r  # forced from its scan until released


def test_watch_tune_and_force_through_foxglove(tmp_path):
    from foxglove_client import FoxgloveClient

    out = tmp_path / "run"
    proc = start(out, "--live", "0")
    try:
        line = proc.stderr.readline()
        url = re.search(r"live: (ws://127\.0\.0\.1:\d+) ", line).group(1)  # port 0: a free port, printed
        scanning(out)
        assert wait_until(lambda: status(out).get("live"), WAIT) == url
        with FoxgloveClient(url, timeout=WAIT) as client:
            client.until(lambda: len(client.channels) == 3, "the three channels")
            image = client.channels["/hilsplc/image"]
            schema = json.loads(image["schema"])
            assert image["encoding"] == "json" and image["schemaEncoding"] == "jsonschema"
            assert schema["properties"]["F_hat"]["unit"] == "N" and schema["properties"]["v"]["unit"] == "m/s"
            img, events = client.subscribe("/hilsplc/image"), client.subscribe("/hilsplc/events")
            st = client.subscribe("/hilsplc/status")
            client.until(lambda: len(client.messages.get(img, [])) >= 5, "image messages")
            params = client.get_parameters([])
            assert params["blocks.dynamics.d"] == 0.994 and params["blocks.load.F_vir"] == 0.0
            assert params["forced.F_vir"] is False and params["blocks.command.omega"] == 10.0
            assert client.set_parameters({"blocks.dynamics.d": 0.99}) == {"blocks.dynamics.d": 0.99}
            assert client.set_parameters({"blocks.dynamics.d": 2.0}) == {"blocks.dynamics.d": 0.99}  # old kept
            assert any(s["level"] == 2 and "must be at most 1.0, got 2.0" in s["message"] for s in client.statuses)
            assert client.set_parameters({"forced.F_vir": 4.5}) == {"forced.F_vir": 4.5}
            client.until(lambda: any(m["F_vir"] == 4.5 for _, m in client.messages.get(img, [])), "a forced F_vir")
            assert client.set_parameters({"forced.F_vir": False}) == {"forced.F_vir": False}
            changes = ("set", "force", "unforce")
            client.until(lambda: sum(m["kind"] in changes for _, m in client.messages.get(events, [])) >= 3,
                         "the change events")
            client.until(lambda: client.messages.get(st), "a status message")
    finally:
        if proc.poll() is None:
            stop(proc)
    summary = json.loads((out / "summary.json").read_text())
    assert [(c["op"], c["key"], c["new"]) for c in summary["changes"]] == [
        ("set", "blocks.dynamics.d", 0.99), ("force", "F_vir", 4.5), ("unforce", "F_vir", None)]
    assert all(re.fullmatch(r"foxglove client \d+", c["source"]) for c in summary["changes"])
    by_t = {r["t"]: r for r in rows(out)}
    start_ns = summary["start_ns"]
    msgs = client.messages[img]
    for log_time, msg in msgs:  # every published scan is the recorded one, exactly, at its absolute time
        assert msg == by_t[msg["t"]] and log_time == start_ns + round(msg["t"] * 1e9)
    ts = [m["t"] for _, m in msgs]
    assert ts == sorted(ts) and all(round((b - a) / 0.1) % 1 == 0 for a, b in zip(ts, ts[1:]))
    last_status = client.messages[st][-1][1]
    assert last_status["devices"]["force"]["state"] == "OK" and "scans" in last_status
    kinds = [m["kind"] for _, m in client.messages[events]]
    assert kinds.count("refused") == 1 and [k for k in kinds if k != "refused"][:3] == ["set", "force", "unforce"]


def test_a_live_server_off_loopback_is_read_only_unless_the_station_allows_changes(tmp_path):
    from foxglove_client import FoxgloveClient

    out = tmp_path / "ro"
    proc = start(out, "--live", "0.0.0.0:0")
    try:
        line = proc.stderr.readline()
        port = re.search(r"live: ws://0\.0\.0\.0:(\d+) .*read-only", line).group(1)
        scanning(out)
        with FoxgloveClient(f"ws://127.0.0.1:{port}", timeout=WAIT) as client:
            assert client.set_parameters({"blocks.dynamics.d": 0.9}) == {"blocks.dynamics.d": 0.994}
            assert client.set_parameters({"forced.F_vir": 1.0}) == {"forced.F_vir": False}
            assert any(s["level"] == 2 and "read-only" in s["message"] and "SSH tunnel" in s["message"]
                       for s in client.statuses)
    finally:
        if proc.poll() is None:
            _, err = stop(proc)
    assert json.loads((out / "summary.json").read_text())["changes"] == []
    out2 = tmp_path / "rw"
    proc = start(out2, "--live", "0.0.0.0:0", "--set", "live.allow_changes=true")
    try:
        warn = proc.stderr.readline() + proc.stderr.readline()
        assert "WARNING: live.allow_changes on 0.0.0.0, not loopback: anyone who can reach port" in warn, warn
        scanning(out2)
    finally:
        if proc.poll() is None:
            stop(proc)


def test_clients_that_flap_or_stall_do_not_disturb_the_run(tmp_path):
    from foxglove_client import SUBPROTOCOL, FoxgloveClient
    from websockets.sync.client import connect

    out = tmp_path / "churn"
    proc = start(out, "--live", "0", "--set", "live.rate=100 Hz")
    try:
        url = re.search(r"live: (ws://\S+) ", proc.stderr.readline()).group(1)
        scanning(out)
        stalled = FoxgloveClient(url, timeout=WAIT)  # subscribes and never reads again
        stalled.subscribe("/hilsplc/image")
        for _ in range(100):
            with connect(url, subprotocols=[SUBPROTOCOL], open_timeout=WAIT):
                pass
        with FoxgloveClient(url, timeout=WAIT) as client:  # a client after all that is served as ever
            sub = client.subscribe("/hilsplc/image")
            client.until(lambda: len(client.messages.get(sub, [])) >= 3, "image messages after the churn")
            assert client.set_parameters({"blocks.dynamics.d": 0.99}) == {"blocks.dynamics.d": 0.99}
        stalled.close()
    finally:
        if proc.poll() is None:
            stop(proc)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended"] == "stopped" and summary["fault"] is None and summary["scans"] > 0


def test_live_without_the_sdk_is_an_error_naming_the_extra(monkeypatch):
    from hilsplc.errors import UsageError
    from hilsplc.online import live

    monkeypatch.setitem(sys.modules, "foxglove", None)  # as if foxglove-sdk were not installed
    with pytest.raises(UsageError, match=r"--live: the live server needs the optional extra hilsplc\[live\]"):
        live._require_sdk()


@pytest.mark.parametrize("text, says", [("80000", "port from 0 to 65535"), ("host:", "expected [HOST:]PORT"),
                                        ("abc", "expected [HOST:]PORT")])
def test_a_bad_live_address_is_refused_before_anything_opens(tmp_path, text, says):
    r = hilsplc("run", STATION, "--live", text, "--out", tmp_path / "x", "--duration", "1")
    assert r.returncode == 2 and says in r.stderr and not (tmp_path / "x").exists()


def test_a_live_port_in_use_is_refused_before_anything_opens(tmp_path):
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        r = hilsplc("run", STATION, "--live", str(port), "--out", tmp_path / "x", "--duration", "1")
    assert r.returncode == 2 and f"--live: cannot serve on 127.0.0.1:{port}" in r.stderr, r.stderr
    assert not (tmp_path / "x").exists()


def test_check_refuses_a_forceable_signal_of_a_guard(tmp_path):
    text = STATION.read_text().replace("\nrecord:", "  limit: {type: hils.limit, signal: v, unit: m/s, max: 0.1}\n"
                                                   "\nrecord:") + "\nlive:\n  forceable: [v_lim]\n"
    path = tmp_path / "st.yaml"
    path.write_text(text)
    r = hilsplc("check", path)
    assert r.returncode == 2 and f"{path}:" in r.stderr and "written by the guard blocks.limit" in r.stderr, r.stderr

"""hilsplc plugins: one type or all, parameters, ports with units, the common keys; --json has everything."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest
from conftest import ROOT


def hilsplc(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hilsplc", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)


@pytest.mark.slow
def test_one_type_with_its_ports_and_common_keys():
    r = hilsplc("plugins", "sim.carriage")
    assert r.returncode == 0, r.stderr
    assert "mode: choice one of servo|free default 'servo'" in r.stdout
    assert "reads (they may depend on the parameters): v_cmd [m/s]" in r.stdout  # the defaults' ports
    assert "writes (they may depend on the parameters): v_c [m/s]" in r.stdout
    assert "common keys: type, signals, stale_limit, safe_timeout, max_warnings" in r.stdout
    assert "block types" not in r.stdout


@pytest.mark.slow
def test_params_json_has_everything():
    r = hilsplc("plugins", "--params", "--json")
    assert r.returncode == 0, r.stderr
    types = {t["type"]: t for t in json.loads(r.stdout)}
    dyn = types["hils.dynamics"]
    assert dyn["kind"] == "block" and dyn["distribution"] == "hilsplc"
    d = next(p for p in dyn["params"] if p["name"] == "d")
    assert d["kind"] == "float" and "doc" in d
    assert dyn["ports_depend_on_params"] is True  # a required 'form': no ports without a station
    assert set(dyn["common_keys"]) == {"type", "signals"}
    slip = types["hils.slip"]
    assert slip["reads"] == {"v": "m/s", "omega": "rad/s"} and slip["writes"] == {"slip": "1"}
    bed = types["sim.testbed"]
    assert bed["shared_resource"] is True and bed["safe_timeout"] == 2.0 and bed["simulated"] is True
    assert "stale_limit" in bed["common_keys"]


@pytest.mark.slow
def test_without_params_json_keeps_the_short_listing():
    r = hilsplc("plugins", "--json")
    first = json.loads(r.stdout)[0]
    assert set(first) == {"kind", "type", "distribution", "version", "summary"}


@pytest.mark.slow
def test_an_unknown_type_is_a_usage_error_with_a_hint():
    r = hilsplc("plugins", "sim.carriag")
    assert r.returncode == 2
    assert r.stderr.strip() == ("hilsplc: error: TYPE: no device or block type 'sim.carriag' "
                                "(did you mean 'sim.carriage'?)")


@pytest.mark.slow
def test_a_closed_pipe_ends_quietly():
    p = subprocess.Popen([sys.executable, "-m", "hilsplc", "plugins", "--params", "--json"], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert p.stdout is not None
    p.stdout.read(10)
    p.stdout.close()  # like `| head`
    _, err = p.communicate(timeout=60)
    assert b"Traceback" not in err and b"Broken pipe" not in err


def test_plugins_lists_conflicts_and_warnings_among_the_problems(tmp_path):
    from test_plugins import plugin_body, write_dist
    for dist, module, ep in (("hilsplc-vendor-a", "hilsplc_vendor_a", "vendor_a"),
                             ("hilsplc-vendor-b", "hilsplc_vendor_b", "vendor_b")):
        write_dist(tmp_path, dist, module, plugin_body(("Drive", "device", "vendor.drive")), ep)
    write_dist(tmp_path, "hilsplc-old", "hilsplc_old", plugin_body(("Old", "block", "old.block"), contract=None),
               "old", version="0.9")
    env = {"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"}

    def run(*args):
        return subprocess.run([sys.executable, "-m", "hilsplc", *args], cwd=tmp_path, capture_output=True,
                              text=True, env=env, timeout=60)
    conflict = ("device type 'vendor.drive' is provided by plugin 'vendor_a' (hilsplc-vendor-a 0.3) and plugin "
                "'vendor_b' (hilsplc-vendor-b 0.3): the type is unusable until all but one of them are uninstalled "
                "or disabled (HILSPLC_DISABLE_PLUGINS, entry-point names: vendor_a, vendor_b)")
    r = run("plugins")
    assert r.returncode == 0, r.stderr
    assert "vendor.drive" not in r.stdout and "old.block" in r.stdout
    assert f"conflict: {conflict}" in r.stderr.splitlines()
    assert "warning: plugin 'old' from hilsplc-old 0.9: declares no HILSPLC_CONTRACT" in r.stderr
    r = run("plugins", "vendor.drive")
    assert r.returncode == 2 and r.stderr.strip() == f"hilsplc: error: TYPE: {conflict}"
    station = tmp_path / "s.yaml"
    station.write_text("station: {name: s}\nscan: {period: 0.1}\ndevices:\n  d: {type: vendor.drive}\n")
    r = run("check", str(station))
    assert r.returncode == 2
    assert f"hilsplc: error: {station}:4:13: devices.d.type: {conflict}" in r.stderr.splitlines()
    assert f"hilsplc: warning: {conflict}" in r.stderr.splitlines()  # every command warns of it
    assert "HILSPLC_CONTRACT" not in r.stderr  # the missing range is for 'hilsplc plugins' (and -v) to say

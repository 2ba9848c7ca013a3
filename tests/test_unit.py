"""hilsplc unit: the systemd unit of a station, checked line by line and by systemd-analyze verify."""
from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import sys
import textwrap

import pytest
from conftest import ROOT

from hilsplc.systemd.unit import SAFE_DEADLINE, quote

RIG = """\
station: {name: rig}
scan:
  period: 0.1 s
  clock: realtime
  realtime: {fifo_priority: 50, cpus: [1]}
devices:
  testbed: {type: sim.testbed}
  force: {type: sim.force_sensor}
"""


def unit(station, *args, cwd):
    r = subprocess.run([sys.executable, "-m", "hilsplc", "unit", str(station), *args], capture_output=True,
                       text=True, cwd=cwd, timeout=60)
    return r


def settings(text: str) -> dict[str, list[str]]:
    """KEY -> values of the unit's (uncommented) settings."""
    out: dict[str, list[str]] = {}
    for line in text.splitlines():
        if "=" in line and not line.startswith("#"):
            k, _, v = line.partition("=")
            out.setdefault(k, []).append(v)
    return out


def exec_args(value: str) -> list[str]:
    """An Exec*= value split as systemd does for the quoting hilsplc uses (%% and $$ unescaped)."""
    return shlex.split(value.replace("%%", "%").replace("$$", "$"))


@pytest.fixture
def rig(tmp_path):
    path = tmp_path / "rig.yaml"
    path.write_text(RIG)
    return path


def test_system_unit_content(rig, tmp_path):
    r = unit(rig, "--duration", "7200", "--set", "devices.force.noise=0.1", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    s = settings(r.stdout)
    one = {k: v[0] for k, v in s.items()}
    assert one["Type"] == "notify" and int(one["WatchdogSec"]) >= 2
    assert one["Restart"] == "on-failure" and one["RestartPreventExitStatus"].split() == ["2", "3"]
    assert int(one["StartLimitBurst"]) >= 1 and int(one["StartLimitIntervalSec"]) > int(one["RestartSec"])
    assert int(one["TimeoutStopSec"]) > 2 * SAFE_DEADLINE  # two devices in the station
    run, safe = exec_args(one["ExecStart"]), exec_args(one["ExecStopPost"])
    k = run.index("run")
    assert run[k + 1:] == [str(rig), "--set", "devices.force.noise=0.1", "--duration", "7200"]
    assert safe[:k] == run[:k] and safe[k:] == ["safe", str(rig), "--set", "devices.force.noise=0.1"]
    assert run[0].startswith("/") and (run[1:k] in ([], ["-m", "hilsplc"]))  # the script, or python -m hilsplc
    assert one["WorkingDirectory"] == str(tmp_path) and "User" in one
    assert (one["CPUSchedulingPolicy"], one["CPUSchedulingPriority"], one["LimitRTPRIO"]) == ("fifo", "50", "50")
    assert (one["LimitMEMLOCK"], one["CPUAffinity"], one["TimerSlackNSec"]) == ("infinity", "1", "1")
    assert one["WantedBy"] == "multi-user.target"
    assert "[Unit]" in r.stdout and "[Service]" in r.stdout and "[Install]" in r.stdout


def test_stop_timeout_grows_with_the_devices(tmp_path):
    names = [f"s{i}" for i in range(6)]
    station = tmp_path / "six.yaml"
    station.write_text("station: {name: six}\nscan: {period: 0.1 s, duration: 1 s}\n"
                       "devices:\n  testbed: {type: sim.testbed}\n"
                       + "".join(f"  {n}: {{type: sim.scale, axis: vertical, signals: {{x: {n}}}}}\n" for n in names))
    r = unit(station, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    s = settings(r.stdout)
    assert int(s["TimeoutStopSec"][0]) > 7 * SAFE_DEADLINE
    assert "CPUSchedulingPolicy" not in s and "TimerSlackNSec" not in s  # virtual clock: no real-time settings


def test_user_unit(rig, tmp_path):
    r = unit(rig, "--user", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    s = settings(r.stdout)
    assert s["WantedBy"] == ["default.target"] and "User" not in s
    assert "CPUSchedulingPolicy" not in s and "LimitRTPRIO" not in s  # a user manager cannot grant them
    assert "# CPUSchedulingPolicy=fifo" in r.stdout and s["CPUAffinity"] == ["1"]


def test_readme_shows_what_the_command_prints(rig, tmp_path):
    r = unit(rig, "--duration", "7200", "--run-as", "lab", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    exe = r.stdout.split("ExecStart=", 1)[1].split(" run ", 1)[0]
    text = r.stdout[r.stdout.index("[Unit]"):].replace(exe, "/opt/hilsplc/.venv/bin/hilsplc")
    text = text.replace(str(rig), "/etc/hilsplc/rig.yaml").replace(str(tmp_path), "/var/lib/hilsplc")
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("## Running headless"):readme.index("## Benchmarks")]
    shown = re.search(r"```ini\n(.*?)```", section, re.S)
    assert shown and shown.group(1) == text
    assert "hilsplc unit" in section and "systemctl daemon-reload" in section


@pytest.mark.slow
def test_invalid_station_prints_no_unit(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("station: {name: x}\nscan: {period: 0.1}\nblocks:\n  dyn: {type: hils.dynamics, d: 1.5}\n")
    r = unit(bad, cwd=tmp_path)
    assert r.returncode == 2 and r.stdout == "" and "Traceback" not in r.stderr
    assert f"{bad}:4:33: blocks.dyn.d: must be at most 1.0" in r.stderr
    r = unit(ROOT / "stations/sim-exp1-hils-serial-scale.yaml", "--clock", "virtual", cwd=tmp_path)
    assert r.returncode == 2 and r.stdout == "" and "--clock" in r.stderr


def test_quote_round_trips_through_systemd_syntax():
    for arg in ("plain", "with space", 'q"uote', "back\\slash", "50%", "$HOME", "a;b", ""):
        assert exec_args(quote(arg)) == [arg], arg
    assert quote("50%") == "50%%" and quote("$HOME") == "$$HOME"


SYSTEMD_ANALYZE = shutil.which("systemd-analyze")


@pytest.mark.slow
@pytest.mark.skipif(SYSTEMD_ANALYZE is None, reason="systemd-analyze is not installed (apt-get install systemd)")
@pytest.mark.parametrize("user", [False, True])
def test_systemd_analyze_verify_accepts_the_unit(tmp_path, user):
    folder = tmp_path / "odd dir %"  # paths that need quoting and escaping
    folder.mkdir()
    station = folder / "rig.yaml"
    station.write_text(textwrap.dedent(RIG))
    r = unit(station, *(["--user"] if user else []), "--set", "station.description=a $1 50% rig", cwd=folder)
    assert r.returncode == 0, r.stderr
    path = folder / "hils-rig.service"
    path.write_text(r.stdout)
    v = subprocess.run([SYSTEMD_ANALYZE, "verify", str(path)], capture_output=True, text=True, timeout=60)
    if "Failed to initialize manager" in v.stderr or "Failed to lookup RuntimeDirectory" in v.stderr:
        pytest.skip(f"systemd-analyze cannot run here: {v.stderr.strip()}")
    assert v.returncode == 0 and "hils-rig.service" not in v.stderr, v.stderr  # no "Unknown key", no bad value


INJECTED = "\nExecStartPre=/bin/touch /tmp/hilsplc-injected"
"""A line break and a directive of its own: what a value must never smuggle into a unit."""


def refused(r, option):
    """The command refused the value naming ``option``, printed no unit, and said it in one line."""
    assert r.returncode == 2, r.stdout
    assert r.stdout == "" and "ExecStartPre" not in r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"hilsplc: error: {option}: control character U+000A"), r.stderr
    assert "it would break the unit file" in lines[0]


def test_a_run_as_with_a_line_break_is_refused(rig, tmp_path):
    refused(unit(rig, "--run-as", "alice" + INJECTED, cwd=tmp_path), "--run-as")
    r = unit(rig, "--run-as", "a\rb", cwd=tmp_path)
    assert r.returncode == 2 and "--run-as: control character U+000D" in r.stderr


def test_a_working_directory_with_a_line_break_is_refused(rig, tmp_path):
    cwd = tmp_path / ("runs" + INJECTED.replace("/", "_"))
    cwd.mkdir()
    refused(unit(rig, cwd=cwd), "the working directory")


def test_a_station_path_with_a_line_break_is_refused(tmp_path):
    folder = tmp_path / ("st" + INJECTED.replace("/", "_"))
    folder.mkdir()
    (folder / "rig.yaml").write_text(RIG)
    refused(unit(folder / "rig.yaml", cwd=tmp_path), "STATION")


def test_a_set_value_with_a_line_break_is_refused(rig, tmp_path):
    r = unit(rig, "--set", "station.description=a rig" + INJECTED, cwd=tmp_path)
    assert r.returncode == 2 and r.stdout == "", r.stdout
    assert "ExecStartPre" not in r.stdout and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_the_header_comments_escape_control_characters(tmp_path):
    """unit_text itself: a station path with a line break stays inside its comment lines and its quoted
    arguments; no line of the unit is a directive the path made."""
    from hilsplc.station.registry import load_registry
    from hilsplc.station.spec import parse_station
    from hilsplc.systemd.unit import comment, unit_text
    assert comment("# a\nb\rc\x1bd\u2028e") == "# a\\nb\\rc\\x1bd\\u2028e"
    station = parse_station(RIG, load_registry(lazy=True))
    text = unit_text(station, station_path=tmp_path / ("rig" + INJECTED + ".yaml"), exe=["/usr/bin/hilsplc"],
                     user=False, run_as="alice", workdir=tmp_path, clock="realtime")
    assert not any(line.startswith("ExecStartPre") for line in text.splitlines()), text
    assert text.splitlines()[0].startswith("# hils-rig.service: generated by 'hilsplc unit' from ")
    assert "\\nExecStartPre=/bin/touch" in text.splitlines()[0]
    with pytest.raises(ValueError, match="control character"):
        unit_text(station, station_path=tmp_path / "rig.yaml", exe=["/usr/bin/hilsplc"], user=False,
                  run_as="alice" + INJECTED, workdir=tmp_path, clock="realtime")

"""The emulated rig in-process: its ports, links and ports file, the physics thread, a clean close; the
command line's errors."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from hilsplc import UsageError
from hilsplc.testing import wait_until
from hilsplc_rig_emulator import EmulatedRig, RigParams
from hilsplc_rig_emulator.rig import PORT_NAMES

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a pty")


def test_the_rig_links_its_ports_writes_them_and_removes_them_on_close(tmp_path):
    links, ports_file = tmp_path / "links", tmp_path / "run" / "ports.json"
    rig = EmulatedRig(RigParams.from_mapping({}), links=links, ports_file=ports_file).start()
    try:
        described = json.loads(ports_file.read_text())
        assert described["pid"] == os.getpid() and described["nodes"] == {"wheel": 2, "carriage": 3}
        for name in PORT_NAMES:
            link = links / name
            assert described["links"][name] == str(link)
            assert os.readlink(link) == described["ptys"][name] == rig.ptys[name]
            assert Path(rig.ptys[name]).exists()
        assert described["physics"]["W"] == 60.0 and described["scaling"]["carriage_lead"] == 0.005
        steps = rig.steps
        wait_until(lambda: rig.steps > steps + 10, 5.0, what="the physics thread stepping")
        wait_until(lambda: rig.frames_from_drives >= 2, 5.0, what="the drives' heartbeats counted")
        assert rig.frames_from_master == 0                    # nobody drives the rig
        assert rig.physics.dp == 0.0 and rig.sensor.forces[2] == pytest.approx(60.0, abs=0.04)
        assert "frames_from_drives=" in rig.state_line()
        os.unlink(links / "z_scale")
        os.symlink("/dev/null", links / "z_scale")            # another rig took this name since
    finally:
        rig.close()
    assert not ports_file.exists()
    assert sorted(p.name for p in links.iterdir()) == ["z_scale"] and os.readlink(links / "z_scale") == "/dev/null"
    rig.close()                                               # idempotent


def test_a_links_directory_that_cannot_be_made_is_a_usage_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    rig = EmulatedRig(RigParams.from_mapping({}), links=blocker / "links")
    with pytest.raises(UsageError, match=f"cannot make the port links in {blocker / 'links'}: "):
        rig.start()
    assert rig.ptys["can"] and not Path(blocker / "links").exists()
    alive = [t.name for t in threading.enumerate() if any(port in t.name for port in rig.ptys.values())
             or t.name.startswith(("rig-physics", "cia402-emulator", "slcan-"))]
    assert alive == []                                        # closed: nothing left running


class BrokenSensor:
    def set_forces(self, *forces: float) -> None:
        raise OSError(5, "Input/output error")


def test_a_physics_thread_that_fails_says_why(tmp_path):
    with EmulatedRig(RigParams.from_mapping({}), links=tmp_path / "links") as rig:
        assert rig.failure is None and rig.coupling is not None
        rig.coupling.sensor = BrokenSensor()
        wait_until(lambda: rig.failure, 5.0, what="the failure")
        assert rig.failure == "physics thread: OSError: [Errno 5] Input/output error"


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hilsplc_rig_emulator", *args], capture_output=True, text=True,
                          timeout=60)


@pytest.mark.slow
def test_the_command_refuses_bad_options_without_a_traceback(tmp_path):
    r = run_cli("--links", str(tmp_path / "links"), "--step", "0.5")
    assert r.returncode == 2 and r.stderr == "hilsplc-rig-emulator: error: --step must be in (0, 0.01] s, got 0.5\n"
    r = run_cli("--kappa", "1,2")
    assert r.returncode == 2 and "--kappa: three numbers k2,k1,k0, got '1,2'" in r.stderr
    assert "Traceback" not in r.stderr
    r = run_cli("--help")
    assert r.returncode == 0 and "--tau-servo" in r.stdout and "default 0.05" in r.stdout

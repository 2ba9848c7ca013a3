"""One owner per piece of hardware (hilsplc.ports): the locks across real processes, and the duplicates
``hilsplc check`` refuses (Device.claims). The whole-rig case (a second ``hilsplc run`` and ``hilsplc safe``
on the running emulated rig, at random moments) is a campaign of tests/test_fault_injection.py."""
from __future__ import annotations

import re
import signal
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest
import serial

from hilsplc import StationError
from hilsplc.ports import PortBusyError, holder, lock_channel, lock_port
from hilsplc.session import Session
from hilsplc.testing import close_fds, open_raw_pty

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs ptys and /proc")

HOLD = textwrap.dedent("""\
    import sys
    import serial
    from hilsplc.ports import lock_channel, lock_port
    kind, name = sys.argv[1], sys.argv[2]
    if kind == "port":
        lock = lock_port(name, "holder")
    elif kind == "tty":
        lock = serial.Serial(name, exclusive=True)   # a pyserial program that locks the tty, not hilsplc
    else:
        lock = lock_channel(kind, name, "holder")
    print("held", flush=True)
    sys.stdin.read()
""")


@pytest.fixture(autouse=True)
def own_lock_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HILSPLC_LOCK_DIR", str(tmp_path / "locks"))  # inherited by the child processes


@pytest.fixture
def pty_port(tmp_path: Path) -> Iterator[tuple[str, str]]:
    """A real tty and a symlink to it (as the rig emulator's links and /dev/serial/by-id/ are)."""
    master, slave, port = open_raw_pty()
    link = tmp_path / "link"
    link.symlink_to(port)
    yield port, str(link)
    close_fds(master, slave)


class Holder:
    """A child process that holds a port (or a channel) until it is stopped."""

    def __init__(self, kind: str, name: str):
        self.proc = subprocess.Popen([sys.executable, "-c", HOLD, kind, name], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline().strip()
        assert line == "held", self.proc.communicate(timeout=10)

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)  # the harshest end: the lock must still die with the process
        self.proc.communicate(timeout=10)


def test_a_held_port_is_refused_naming_the_holder_and_is_freed_when_the_holder_is_killed(pty_port):
    port, link = pty_port
    h = Holder("port", port)
    try:
        with pytest.raises(PortBusyError) as err:
            lock_port(link, "second")  # another name of the same tty: the resolved path is the key
        msg = str(err.value)
        assert msg.startswith(f"device 'second': port {link} (= {port}) is in use by pid {h.proc.pid} (")
        assert "hilsplc.ports import lock_channel" in msg or "-c" in msg   # the holder's command line
        assert "\n" not in msg
        who = holder(link)
        assert who is not None and who.pid == h.proc.pid
    finally:
        h.kill()
    assert holder(link) is None
    lock = lock_port(link, "second")
    assert lock is not None and lock.held
    lock.release()
    lock.release()  # idempotent


def test_a_pyserial_program_holding_the_tty_is_refused_and_refused_by_a_held_lock(pty_port):
    """tty=True (python-can's slcan opens the port without a lock) flocks the tty itself, as pyserial's
    exclusive=True does: either way round, the second one is refused."""
    port, link = pty_port
    h = Holder("tty", port)
    try:
        with pytest.raises(PortBusyError, match="in use by another program"):
            lock_port(link, "can0", tty=True)
        assert holder(link) is None  # no lock file of hilsplc: nobody it could name
    finally:
        h.kill()
    with lock_port(link, "can0", tty=True):
        with pytest.raises(serial.SerialException, match="exclusively lock"):
            serial.Serial(port, exclusive=True)


def test_two_devices_of_one_process_and_virtual_channels():
    with lock_channel("socketcan", "can7", "can0"):
        with pytest.raises(PortBusyError, match=r"CAN channel \(socketcan\) can7 is in use by device 'can0' of this"):
            lock_channel("socketcan", "can7", "can1")
    with lock_channel("virtual", "rig", "can0"):
        with pytest.raises(PortBusyError, match="in use by device 'can0'"):
            lock_channel("virtual", "rig", "can1")
        h = Holder("virtual", "rig")   # another process's virtual channel 'rig' is another bus: not refused
        h.kill()
    h = Holder("socketcan", "can7")
    try:
        with pytest.raises(PortBusyError, match=f"in use by pid {h.proc.pid} "):
            lock_channel("socketcan", "can7", "can0")
    finally:
        h.kill()
    assert lock_port("loop://", "x") is None  # a pyserial loop is no shared device


def test_the_scale_and_the_leptrino_refuse_a_held_port_before_opening_it(pty_port, tmp_path):
    """The devices take the lock first: the port another process holds is never opened (its holder sees no
    byte), and the error names the holder."""
    pytest.importorskip("hilsplc_serial_scale")
    pytest.importorskip("hilsplc_leptrino")
    from hilsplc.testing import standalone
    from hilsplc_leptrino.sensor import LeptrinoFTSensor
    from hilsplc_serial_scale.scale import SerialScale
    port, link = pty_port
    h = Holder("port", port)
    try:
        for cls in (SerialScale, LeptrinoFTSensor):
            dev, _, _ = standalone(cls, name="x", port=link)
            with pytest.raises(PortBusyError, match=f"port {link} \\(= {port}\\) is in use by pid {h.proc.pid}"):
                dev.configure()
            assert getattr(dev, "_ser", None) is None
            dev.close()
    finally:
        h.kill()


# ---- duplicates refused by hilsplc check -----------------------------------------------------------------------

def check(tmp_path: Path, devices: str) -> StationError:
    path = tmp_path / "dup.yaml"
    path.write_text("station: {name: dup}\nscan: {period: 0.01 s, duration: 1 s, clock: realtime}\ndevices:\n"
                    + textwrap.indent(textwrap.dedent(devices), "  "))
    with pytest.raises(StationError) as err:
        Session(path)
    return err.value


def test_two_serial_devices_on_one_port_are_refused_with_both_locations(tmp_path, pty_port):
    pytest.importorskip("hilsplc_serial_scale")
    pytest.importorskip("hilsplc_leptrino")
    port, link = pty_port
    err = check(tmp_path, f"""\
        x_scale: {{type: serial.scale, port: {port}}}
        z_scale: {{type: serial.scale, port: {link}}}
        """)
    assert re.fullmatch(f"{tmp_path}/dup.yaml:5:[0-9]+: devices.z_scale: serial port {link} is also used by "
                        f"devices.x_scale at {tmp_path}/dup.yaml:4:[0-9]+ \\(there: serial port {port}\\): one owner "
                        "per piece of hardware", str(err)), str(err)
    err = check(tmp_path, f"""\
        force: {{type: leptrino.ft_sensor, port: {port}}}
        can0: {{type: can.bus, interface: slcan, channel: {link}}}
        """)
    assert "devices.can0: the slcan adapter's port" in str(err) and "devices.force at" in str(err)


CAN = "can0: {type: can.bus, interface: virtual, channel: c0}\n"


@pytest.mark.parametrize(("devices", "second", "first", "what"), [
    (CAN + "can1: {type: can.bus, interface: virtual, channel: c0}\n", "can1", "can0", "CAN channel 'c0' (virtual)"),
    (CAN + "a: {type: cia402.drive, node_id: 3}\nb: {type: cia402.drive, node_id: 3}\n", "b", "a",
     "CANopen node id 3 on bus can0"),
    (CAN + "a: {type: odrive.axis, node_id: 5}\nb: {type: odrive.axis, node_id: 5}\n", "b", "a",
     "ODrive node id 5 on bus can0"),
    # ODrive node 4's heartbeat 0x081 is the EMCY of CANopen node 1
    (CAN + "drive: {type: cia402.drive, node_id: 1}\naxis: {type: odrive.axis, node_id: 4}\n", "axis", "drive",
     "CAN id 0x081 (ODrive node 4, command 0x01) on bus can0"),
])
def test_can_duplicates_are_refused_with_both_locations(tmp_path, devices, second, first, what):
    pytest.importorskip("hilsplc_cia402")
    pytest.importorskip("hilsplc_odrive")
    err = check(tmp_path, devices)
    lines = {name: k + 4 for k, name in enumerate(line.split(":")[0] for line in devices.splitlines())}
    assert re.match(re.escape(f"{tmp_path}/dup.yaml:{lines[second]}:") + "[0-9]+: " +
                    re.escape(f"devices.{second}: {what} is also used by devices.{first} at {tmp_path}/dup.yaml:"
                              f"{lines[first]}:"), str(err)), str(err)


def test_two_dbc_devices_sending_one_message_are_refused_but_two_listeners_are_not(tmp_path):
    pytest.importorskip("hilsplc_can_dbc")
    from hilsplc_can_dbc.emulator import EXAMPLE_DBC
    sender = f"{{type: dbc.device, dbc: {EXAMPLE_DBC}, outputs: {{omega: WheelCommand.omega_cmd}}}}"
    listener = f"{{type: dbc.device, dbc: {EXAMPLE_DBC}, inputs: {{F: ForceSensor.Fx}}, signals: {{F: F_%s}}}}"
    err = check(tmp_path, CAN + f"a: {sender}\nb: {sender}\n")
    assert "devices.b: CAN id 0x201 (message WheelCommand sent by a dbc.device) on bus can0 is also used by devices.a" \
        in str(err)
    path = tmp_path / "ok.yaml"
    path.write_text("station: {name: ok}\nscan: {period: 0.01 s, duration: 1 s, clock: realtime}\ndevices:\n  " + CAN
                    + f"  a: {listener % 'a'}\n  b: {listener % 'b'}\n"
                    + "blocks:\n  sum: {type: hils.constant_load, F_vir: 0 N}\n")
    Session(path)  # listening takes nothing: no error


def test_distinct_hardware_is_not_a_duplicate(tmp_path):
    pytest.importorskip("hilsplc_cia402")
    pytest.importorskip("hilsplc_odrive")
    path = tmp_path / "ok.yaml"
    path.write_text(textwrap.dedent("""\
        station: {name: ok}
        scan: {period: 0.01 s, duration: 1 s, clock: realtime}
        devices:
          can0: {type: can.bus, interface: virtual, channel: c0}
          d1: {type: cia402.drive, node_id: 1, signals: {cmd: omega_cmd, vel: v1, pos: p1, statusword: s1}}
          d2: {type: cia402.drive, node_id: 2, signals: {cmd: omega_cmd, vel: v2, pos: p2, statusword: s2}}
          ax: {type: odrive.axis, node_id: 8, signals: {cmd: omega_cmd, vel: v3, pos: p3, axis_state: a, axis_error: e}}
        blocks:
          k: {type: hils.wheel_command, omega: 1 rad/s}
        """))
    Session(path)  # CANopen nodes 1 and 2 share NMT and SYNC by design; ODrive node 8 uses 0x101-0x11F

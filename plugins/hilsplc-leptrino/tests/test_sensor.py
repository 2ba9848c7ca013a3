"""Tests of the leptrino.ft_sensor device against the pty emulator, and of the emulator itself."""
from __future__ import annotations

import importlib.metadata as md
import subprocess
import sys
import time
from pathlib import Path

import pytest

import hilsplc
from hilsplc import DeviceError, StationError, Status
from hilsplc.testing import wait_until
from hilsplc_leptrino import LeptrinoFTSensor
from hilsplc_leptrino import messages as msg
from hilsplc_leptrino.emulator import LeptrinoEmulator

pytestmark = pytest.mark.skipif(not sys.platform.startswith(("linux", "darwin")), reason="needs a pty")

FORCES = (4.33, -1.5, 60.0, 0.12, -0.3, 0.05)


@pytest.fixture
def make():
    """make(port, activate=True, **params) -> (device, image, slots); every device is closed at teardown."""
    made = []

    def _make(port, *, configure=True, activate=True, **params):
        ctx = hilsplc.Context(name="force", period=0.001, clock=hilsplc.RealtimeClock(), seed=0,
                              station_dir=Path("."), lookup=lambda n: None)
        p = LeptrinoFTSensor.schema().validate({"port": port, **params}, prefix="devices.force")
        dev = LeptrinoFTSensor("force", p, ctx)
        made.append(dev)
        ports = dev.ports().writes
        slots = {name: i for i, name in enumerate(ports)}
        image = [0.0] * len(slots)
        dev.bind(image, slots)
        if configure:
            dev.configure()
            if activate:
                dev.activate()
        return dev, image, slots

    yield _make
    for dev in made:
        dev.safe()
        dev.close()


@pytest.fixture
def emu():
    with LeptrinoEmulator(FORCES, rate=1000.0) as e:
        yield e


def read_until(dev, pred, timeout=2.0):
    """Call dev.read() until pred(status); return the statuses seen."""
    seen = []

    def scan():
        seen.append(dev.read(0.0))
        return pred(seen[-1])
    wait_until(scan, timeout, interval=0.002,
               what=lambda: f"statuses {seen[-5:]}, fault {dev.fault_reason!r}, stale {dev.stale_reason!r}")
    return seen


def resolution(axis: int, emulator: LeptrinoEmulator) -> float:
    return emulator.rated[axis] / msg.FULL_SCALE_COUNTS


# --------------------------------------------------------------------------- discovery and schema

def test_entry_point_and_registry():
    eps = {ep.name: ep for ep in md.entry_points(group="hilsplc")}
    assert eps["leptrino"].value == "hilsplc_leptrino.plugin"
    from hilsplc import load_registry
    reg = load_registry()
    assert reg.devices["leptrino.ft_sensor"].plugin.distribution == "hilsplc-leptrino"


@pytest.mark.parametrize("params, message", [
    ({"tare": "later"}, "expected activate, none or a list of six"),
    ({"tare": [1, 2, 3]}, "list of six"),
    ({"extra_ports": ["Fq"]}, "unknown axis 'Fq'"),
    ({"extra_ports": ["Fz", "Fz"]}, "twice"),
    ({"axis": "Fw"}, "expected one of"),
    ({"sign": 2}, "expected one of"),
])
def test_bad_parameters_are_refused(params, message):
    with pytest.raises(StationError, match=message):
        LeptrinoFTSensor.schema().validate({"port": "/dev/x", **params}, prefix="devices.force")


def test_ports_follow_extra_ports(make):
    dev, _, slots = make("/dev/x", configure=False, extra_ports=["Fz", "Mz"])
    assert dev.ports().writes == {"F_hat": "N", "Fz": "N", "Mz": "N*m"}


# --------------------------------------------------------------------------- start-up

def test_start_up_order_stop_info_rated_then_start_at_activate(make, emu):
    dev, _, _ = make(emu.port, activate=False)
    assert emu.commands == [msg.STOP, msg.INFO, msg.RATED]
    assert not emu.streaming
    dev.activate()
    assert emu.commands == [msg.STOP, msg.INFO, msg.RATED, msg.START]
    assert dev.product.model == "PFS080YS102U6" and dev.rated == emu.rated


def test_start_up_while_the_sensor_is_already_streaming(make, emu):
    emu.streaming = True       # a previous program left it running: frames are in flight
    wait_until(lambda: emu.frames_sent > 20, what="the emulator streaming")
    dev, image, slots = make(emu.port)
    assert emu.commands[:3] == [msg.STOP, msg.INFO, msg.RATED]
    read_until(dev, lambda s: s == Status.OK)
    assert image[slots["F_hat"]] == pytest.approx(emu.forces[0])


def test_rated_values_come_from_the_device(make):
    with LeptrinoEmulator(FORCES, rated=(100.0, 100.0, 200.0, 4.0, 4.0, 4.0)) as e:
        dev, image, slots = make(e.port, extra_ports=["Fz"])
        read_until(dev, lambda s: s == Status.OK)
        assert dev.rated == (100.0, 100.0, 200.0, 4.0, 4.0, 4.0)
        assert image[slots["Fz"]] == pytest.approx(60.0, abs=200.0 / 10000)


def test_v113_short_product_info(make):
    with LeptrinoEmulator(FORCES, v113=True) as e:
        dev, image, slots = make(e.port)
        info = dev.info()
        assert info["model"] == "PFS080YS102U6" and info["output_rate"] == "" and info["max_age"] == 0.02
        read_until(dev, lambda s: s == Status.OK)


def test_default_max_age_is_three_output_periods(make):
    with LeptrinoEmulator(FORCES, rate=50.0) as e:
        dev, _, _ = make(e.port)
        assert dev.info()["max_age"] == pytest.approx(0.06)
        dev2_max_age = LeptrinoFTSensor.schema().validate({"port": "x", "max_age": "5 ms"}, prefix="d")["max_age"]
        assert dev2_max_age == pytest.approx(0.005)


@pytest.mark.parametrize("port, message", [
    ("/dev/does-not-exist-leptrino", "port /dev/does-not-exist-leptrino does not exist"),
    ("nosuchscheme://x", "cannot open port nosuchscheme://x"),
])
def test_a_port_that_cannot_be_opened_is_a_device_error_naming_it(make, port, message):
    with pytest.raises(DeviceError, match=message) as err:
        make(port)
    assert err.value.device == "force"


def test_busy_port(make, emu):
    make(emu.port)
    with pytest.raises(DeviceError, match="is in use by device 'force' of this process"):  # hilsplc's own lock
        make(emu.port)


def test_a_port_another_program_holds_is_busy(make, emu):
    import serial
    with serial.Serial(emu.port, exclusive=True):  # a program that locks the tty, not through hilsplc.ports
        with pytest.raises(DeviceError, match="busy"):
            make(emu.port)


def test_a_port_that_answers_garbage_is_not_a_leptrino(make):
    with LeptrinoEmulator(not_leptrino=True) as e:
        with pytest.raises(DeviceError) as err:
            make(e.port, timeout=0.3)
    text = str(err.value)
    assert e.port in text and "no reply to STOP" in text and "got 7e 00 7f" in text
    assert "is this a Leptrino sensor?" in text


def test_a_silent_port_says_nothing_came_back(make, emu):
    emu.silent = True
    with pytest.raises(DeviceError, match=r"no reply to STOP \(command 0x33\) within 0.2 s; nothing came back"):
        make(emu.port, timeout=0.2)


def test_a_nak_at_configure(make, emu):
    emu.nak = True
    with pytest.raises(DeviceError, match="answered STOP with a NAK"):
        make(emu.port)


def test_an_error_result_at_configure(make, emu):
    emu.refuse = {msg.RATED}
    with pytest.raises(DeviceError, match=r"rated values: the sensor answered result 2 \(undefined command\)"):
        make(emu.port)


def test_no_measurement_after_start(make, emu):
    dev, _, _ = make(emu.port, activate=False, timeout=0.2)
    emu.silent = True
    with pytest.raises(DeviceError, match="no measurement within 0.2 s of START"):
        dev.activate()


# --------------------------------------------------------------------------- values

def test_f_hat_axis_sign_and_extra_ports(make, emu):
    dev, image, slots = make(emu.port, axis="Fz", sign=-1, extra_ports=list(msg.AXES))
    read_until(dev, lambda s: s == Status.OK)
    q = emu.forces
    assert image[slots["F_hat"]] == pytest.approx(-q[2])
    for i, axis in enumerate(msg.AXES):
        assert image[slots[axis]] == pytest.approx(q[i])
        assert q[i] == pytest.approx(FORCES[i], abs=resolution(i, emu) / 2 + 1e-12)


def test_set_forces_is_followed(make, emu):
    dev, image, slots = make(emu.port)
    emu.set_forces(-12.34)

    def follows():
        dev.read(0.0)
        return image[slots["F_hat"]] == pytest.approx(-12.34, abs=resolution(0, emu))
    wait_until(follows, what="F_hat following set_forces")


def test_tare_at_activate(make, emu):
    dev, image, slots = make(emu.port, tare="activate", tare_samples=20, extra_ports=["Fz"])
    read_until(dev, lambda s: s == Status.OK)
    assert image[slots["F_hat"]] == pytest.approx(0.0, abs=1e-9)
    assert image[slots["Fz"]] == pytest.approx(0.0, abs=1e-9)
    assert dev.info()["tare"]["Fz"] == pytest.approx(emu.forces[2])
    emu.set_forces(FORCES[0] + 2.0, *FORCES[1:])
    wait_until(lambda: dev.read(0.0) == Status.OK and image[slots["F_hat"]] == pytest.approx(2.0, abs=0.03),
               what="the tared value following")


def test_tare_given_as_six_numbers(make, emu):
    dev, image, slots = make(emu.port, tare=[1.0, 0, 0, 0, 0, 0])
    read_until(dev, lambda s: s == Status.OK)
    assert image[slots["F_hat"]] == pytest.approx(emu.forces[0] - 1.0)


def test_tare_refuses_an_overloaded_sensor(make, emu):
    emu.overload = True
    with pytest.raises(DeviceError, match=r"tare: a sample reports overload \(status 0x04\)"):
        make(emu.port, tare="activate", tare_samples=5)


def reader_first(dev):
    """activate() as on a loaded machine: the reader thread has every tare sample before activate() looks."""
    first_wait = dev._first.wait
    dev._first.wait = lambda timeout=None: first_wait(timeout) and dev._tare_done.wait(timeout)


@pytest.mark.parametrize("overload", [False, True])
def test_the_tare_is_taken_when_the_reader_has_its_samples_first(make, emu, overload):
    dev, image, slots = make(emu.port, activate=False, tare="activate", tare_samples=5)
    reader_first(dev)
    emu.overload = overload
    if overload:
        with pytest.raises(DeviceError, match=r"tare: a sample reports overload \(status 0x04\)"):
            dev.activate()
    else:
        dev.activate()
        assert dev.info()["tare"]["Fx"] == pytest.approx(emu.forces[0])


# --------------------------------------------------------------------------- faults per scan

def test_corrupt_frames_are_counted_warnings(make, emu):
    dev, _, _ = make(emu.port)
    emu.set_corrupt_every(5)
    read_until(dev, lambda s: dev.__dict__.get("warning_counts", {}).get("corrupt_frame", 0) >= 5)
    assert dev.last_warning["corrupt_frame"].startswith("BCC 0x")
    assert dev.read(0.0) == Status.OK
    assert dev.info()["corrupt"] >= 5


def test_garbage_between_frames_is_a_counted_warning(make, emu):
    dev, _, _ = make(emu.port)
    emu.set_garbage(True)
    read_until(dev, lambda s: dev.__dict__.get("warning_counts", {}).get("garbage", 0) >= 3)
    assert "corrupt_frame" not in dev.warning_counts
    assert dev.read(0.0) == Status.OK


def test_silence_is_stale_with_a_reason(make, emu):
    dev, _, _ = make(emu.port, max_age="30 ms")
    read_until(dev, lambda s: s == Status.OK)
    emu.set_silent(True)
    read_until(dev, lambda s: s == Status.STALE)
    assert dev.stale_reason.startswith("no sample for ") and "(max_age 30 ms)" in dev.stale_reason
    emu.set_silent(False)
    read_until(dev, lambda s: s == Status.OK)


def test_a_stale_first_read_writes_the_newest_sample_not_the_image_zero(make, emu):
    dev, image, slots = make(emu.port, max_age="30 ms", extra_ports=["Fz"])
    emu.set_silent(True)                                  # activate() had the first sample; no read yet
    wait_until(lambda: time.monotonic() - dev._latest[2] > 0.05, 2.0, what="the newest sample older than 30 ms")
    assert image == [0.0, 0.0]
    assert dev.read(0.0) == Status.STALE and "(max_age 30 ms)" in dev.stale_reason
    assert image[slots["F_hat"]] == pytest.approx(emu.forces[0], abs=resolution(0, emu)) != 0.0
    assert image[slots["Fz"]] == pytest.approx(emu.forces[2], abs=resolution(2, emu)) != 0.0


@pytest.mark.realtime
@pytest.mark.slow
def test_silent_after_and_overload_after(make):
    with LeptrinoEmulator(FORCES, silent_after=0.8) as e:
        dev, _, _ = make(e.port)
        read_until(dev, lambda s: s == Status.STALE, timeout=5.0)
    with LeptrinoEmulator(FORCES, overload_after=0.8) as e:
        dev, _, _ = make(e.port)
        read_until(dev, lambda s: s == Status.FAULT, timeout=5.0)
        assert dev.fault_reason == f"port {e.port}: overload (status 0x04)"


@pytest.mark.parametrize("setter, reason", [("set_overload", "overload (status 0x04)"),
                                            ("set_sensor_error", "sensor error (status 0x02)")])
def test_status_bits_fault_quoting_the_status(make, emu, setter, reason):
    dev, _, _ = make(emu.port)
    read_until(dev, lambda s: s == Status.OK)
    getattr(emu, setter)(True)
    read_until(dev, lambda s: s == Status.FAULT)
    assert dev.fault_reason == f"port {emu.port}: {reason}"
    getattr(emu, setter)(False)
    read_until(dev, lambda s: s == Status.OK)


def test_unplugged_port_faults_naming_it(make):
    e = LeptrinoEmulator(FORCES).start()
    dev, _, _ = make(e.port)
    read_until(dev, lambda s: s == Status.OK)
    e.stop()
    read_until(dev, lambda s: s == Status.FAULT)
    assert dev.fault_reason.startswith(f"port {e.port}: I/O error")


# --------------------------------------------------------------------------- shutdown and info

def test_safe_stops_the_stream_and_close_stops_the_thread(make, emu):
    dev, _, _ = make(emu.port)
    thread = dev._thread
    dev.safe()
    wait_until(lambda: not emu.streaming, what="the emulator stopped")
    assert emu.commands[-1] == msg.STOP
    dev.deactivate()
    dev.close()
    dev.close()
    assert not thread.is_alive() and dev._ser is None
    dev.safe()                                    # on a closed device: nothing, no exception


def test_info_goes_into_the_summary(make, emu):
    dev, _, _ = make(emu.port)
    read_until(dev, lambda s: s == Status.OK)
    info = dev.info()
    assert info["serial"] == "EMU00001" and info["firmware"] == "1.20" and info["output_rate"] == "001000"
    assert info["rated"]["Fz"] == 400.0 and info["frames"] >= 1 and info["samples"] >= 1
    assert {"corrupt", "garbage", "naks"} <= set(info)


# --------------------------------------------------------------------------- the emulator

def test_emulator_single_read_and_filter():
    import serial

    from hilsplc_leptrino.protocol import Decoder, command
    with LeptrinoEmulator(FORCES) as e, serial.Serial(e.port, timeout=0.05) as ser:
        d = Decoder()
        replies: list[bytes] = []

        def ask(cmd, payload=b""):
            replies.clear()
            ser.write(command(cmd, payload))
            wait_until(lambda: replies.extend(d.feed(ser.read(64))) or replies, what=f"a reply to 0x{cmd:02X}")
            return replies[0]
        body = ask(msg.SINGLE)
        assert msg.is_measurement(body) and body[2] == msg.SINGLE
        assert msg.counts_of(body)[0] == round(4.33 / 200 * 10000)
        assert ask(msg.SET_FILTER, b"\x02\x00\x00\x00")[2] == msg.SET_FILTER and e.filter == 2
        assert ask(msg.GET_FILTER)[4] == 2
        assert ask(0x7E)[3] == 2                  # an undefined command: result 2


def test_emulator_command_line(make):
    proc = subprocess.Popen([sys.executable, "-m", "hilsplc_leptrino.emulator", "--fx", "12.5", "--v113",
                             "--rated", "100 100 200 4 4 4", "--rate", "500"], stdout=subprocess.PIPE, text=True)
    try:
        port = proc.stdout.readline().strip()
        assert port.startswith("/dev/")
        dev, image, slots = make(port)
        assert dev.info()["output_rate"] == "" and dev.rated == (100.0, 100.0, 200.0, 4.0, 4.0, 4.0)
        read_until(dev, lambda s: s == Status.OK)
        assert image[slots["F_hat"]] == pytest.approx(12.5)
    finally:
        proc.terminate()
        assert proc.wait(timeout=5) == 0


@pytest.mark.parametrize("flags, expect", [
    (["--corrupt-every", "3"], "corrupt_frame"),
    (["--garbage"], "garbage"),
    (["--silent-after", "0.5"], "stale"),
    (["--overload-after", "0.5"], "overload"),
    (["--not-leptrino"], "not a leptrino"),
])
def test_emulator_command_line_fault_modes(make, flags, expect):
    proc = subprocess.Popen([sys.executable, "-m", "hilsplc_leptrino.emulator", *flags],
                            stdout=subprocess.PIPE, text=True)
    try:
        port = proc.stdout.readline().strip()
        if expect == "not a leptrino":
            with pytest.raises(DeviceError, match="is this a Leptrino sensor"):
                make(port, timeout=0.3)
            return
        dev, _, _ = make(port)
        if expect == "stale":
            read_until(dev, lambda s: s == Status.STALE, timeout=5.0)
        elif expect == "overload":
            read_until(dev, lambda s: s == Status.FAULT, timeout=5.0)
            assert "overload (status 0x04)" in dev.fault_reason
        else:
            read_until(dev, lambda s: dev.__dict__.get("warning_counts", {}).get(expect, 0) >= 2)
    finally:
        proc.terminate()
        assert proc.wait(timeout=5) == 0

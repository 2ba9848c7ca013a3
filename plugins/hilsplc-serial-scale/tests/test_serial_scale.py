"""Tests of the serial.scale device, through its installed entry point and the pty emulator."""
from __future__ import annotations

import importlib.metadata as md
import math
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

import hilsplc
from hilsplc import DeviceError, StationError, Status
from hilsplc.testing import wait_until
from hilsplc_serial_scale import DEFAULT_PATTERN, SerialScale
from hilsplc_serial_scale.emulator import ScaleEmulator

pytestmark = pytest.mark.skipif(not sys.platform.startswith(("linux", "darwin")), reason="needs a pty")


# --------------------------------------------------------------------------- helpers

@pytest.fixture
def make():
    """make(port, **params) -> (device, image); every device is closed at teardown."""
    made = []

    def _make(port, *, configure=True, **params):
        ctx = hilsplc.Context(name="scale", period=0.01, clock=hilsplc.RealtimeClock(), seed=0,
                              station_dir=Path("."), lookup=lambda n: None)
        p = SerialScale.schema().validate({"port": port, **params}, prefix="devices.scale")
        dev = SerialScale("scale", p, ctx)
        made.append(dev)
        image = [0.0]
        dev.bind(image, {"x": 0})
        if configure:
            dev.configure()
            dev.activate()
        return dev, image

    yield _make
    for dev in made:
        dev.close()


@pytest.fixture
def emu():
    with ScaleEmulator(12.5) as e:
        yield e


def read_until(dev, pred, timeout=1.0, period=0.005):
    """Scan dev.read() every ``period`` until pred(status) or timeout; return the list of statuses."""
    seen = []

    def scan():
        seen.append(dev.read(0.0))
        return pred(seen[-1])
    wait_until(scan, timeout, interval=period, what=lambda: f"statuses {seen[-10:]}, info {dev.info()}")
    return seen


def bytes_waiting(dev, n):
    """Wait until at least ``n`` bytes reached the device's port (the emulator writes from a thread)."""
    wait_until(lambda: dev._ser.in_waiting >= n, 2.0, what=f"{n} bytes on {dev._port}")


def fresh(dev, timeout=1.0):
    return read_until(dev, lambda s: s == Status.OK, timeout)


# --------------------------------------------------------------------------- discovery

def test_entry_point_is_installed():
    eps = {ep.name: ep for ep in md.entry_points(group="hilsplc")}
    assert "serial_scale" in eps
    ep = eps["serial_scale"]
    assert ep.value == "hilsplc_serial_scale.plugin"
    assert ep.dist is not None and ep.dist.name == "hilsplc-serial-scale" and ep.dist.version == "0.1.0"
    module = ep.load()
    assert module.hilsplc_device_types() == [SerialScale]


def test_registry_lists_the_type():
    plugins = pytest.importorskip("hilsplc.station.registry")
    if not hasattr(plugins, "load_registry"):
        pytest.skip("hilsplc.station.registry.load_registry not available")
    reg = plugins.load_registry()
    info = reg.devices["serial.scale"]
    assert info.cls is SerialScale
    assert info.plugin.distribution == "hilsplc-serial-scale"
    assert not [b for b in reg.broken if "serial_scale" in str(b)]


def test_schema_defaults_and_checks():
    p = SerialScale.schema().validate({"port": "/dev/ttyUSB1"}, prefix="devices.scale")
    assert p["baudrate"] == 9600 and p["request"] == "?\r" and p["terminator"] == "\r"
    assert p["unit"] == "mm" and p["signal_unit"] == "m" and p["stale_timeout"] == 0.5
    assert SerialScale.schema().validate({"port": "x", "offset": "5 mm", "stale_timeout": "200 ms"},
                                         prefix="d")["offset"] == pytest.approx(0.005)
    with pytest.raises(StationError, match="port"):
        SerialScale.schema().validate({}, prefix="devices.scale")
    with pytest.raises(StationError, match="unit"):
        SerialScale.schema().validate({"port": "x", "unit": "inch"}, prefix="devices.scale")
    with pytest.raises(StationError, match="stale_timeout"):
        SerialScale.schema().validate({"port": "x", "stale_timeout": 0}, prefix="devices.scale")
    assert SerialScale.WRITES == {"x": "m"}


@pytest.mark.parametrize("line,value", [
    ("+0012.345", 12.345), ("-12.5", -12.5), ("12", 12.0), ("X=12.345 mm", 12.345),
    ("X: -0.5", -0.5), ("01A+000012.345", 12.345), ("12.345mm", 12.345), ("  +.5  ", 0.5),
    ("Z1 = 3.25 um", 3.25),
])
def test_default_pattern_accepts(line, value):
    m = re.compile(DEFAULT_PATTERN.encode()).search(line.encode())
    assert m is not None and float(m.group(1)) == value


@pytest.mark.parametrize("line", ["1.2.3", "garbage", "X=", "12 34", "~\x15%garbage%"])
def test_default_pattern_rejects(line):
    assert re.compile(DEFAULT_PATTERN.encode()).search(line.encode()) is None


def test_bad_pattern_or_terminator_is_rejected_at_construction(make):
    # a ValueError from the constructor becomes a StationError at the instance's location
    with pytest.raises(ValueError, match="pattern"):
        make("/dev/null", configure=False, pattern="([0-9")
    with pytest.raises(ValueError, match="group"):
        make("/dev/null", configure=False, pattern=r"\d+")
    with pytest.raises(ValueError, match="terminator"):
        make("/dev/null", configure=False, terminator="")


# --------------------------------------------------------------------------- reading

@pytest.mark.parametrize("position,params,expected", [
    (12.5, {}, 0.0125),
    (12.5, {"scale": 2.0, "offset": 0.001}, 0.026),
    (12.5, {"scale": -1.0}, -0.0125),
    (12500.0, {"unit": "um"}, 0.0125),
    (0.25, {"unit": "m"}, 0.25),
])
def test_reads_metres(make, position, params, expected):
    with ScaleEmulator(position) as e:
        dev, image = make(e.port, **params)
        assert image[0] == pytest.approx(expected)     # the configure-time reading, written by activate
        e.position = position * 2
        offset = params.get("offset", 0.0)
        read_until(dev, lambda s: image[0] == pytest.approx(2 * (expected - offset) + offset))


def test_zero_on_start_and_preset(make, emu):
    dev, image = make(emu.port, zero_on_start=True, offset=0.001)
    assert image[0] == pytest.approx(0.001)
    emu.position = 13.5
    read_until(dev, lambda s: image[0] == pytest.approx(0.002))
    emu.position = 12.0
    read_until(dev, lambda s: image[0] == pytest.approx(0.0005))


def test_custom_format_with_default_pattern(make):
    with ScaleEmulator(-3.25, fmt="X={:.3f} mm") as e:
        dev, image = make(e.port)
        assert image[0] == pytest.approx(-0.00325)
        assert dev.info()["last_line"] == "X=-3.250 mm"


def test_request_response_is_pipelined(make):
    with ScaleEmulator(12.5, latency=0.1) as e:       # a slow device: 100 ms per answer
        dev, image = make(e.port, stale_timeout=2.0)  # activate() sent the first request
        sent = dev.info()["requests"]
        assert dev.read(0.0) == Status.STALE          # its reply is not there yet...
        assert dev.info()["requests"] == sent         # ...and one request is in flight only
        assert image[0] == pytest.approx(0.0125)      # a STALE read holds the configure-time reading
        bytes_waiting(dev, 1)                         # the reply (the emulator writes a line at once)
        e.position = 15.0
        assert dev.read(0.0) == Status.OK             # the reply, read in a later scan
        assert image[0] == pytest.approx(0.0125)      # (taken when the device answered)
        assert dev.info()["requests"] == sent + 1     # and the next request sent in the same scan
        assert dev.read(0.0) == Status.STALE
        read_until(dev, lambda s: s == Status.OK)
        assert image[0] == pytest.approx(0.015)


def test_one_request_in_flight(make, emu):
    dev, image = make(emu.port)
    fresh(dev)
    for _ in range(300):                                # hammering read() does not flood the device
        dev.read(0.0)
        info = dev.info()
        assert info["requests"] - (info["lines_ok"] + info["malformed"] + info["errors"]) <= 1
    wait_until(lambda: emu.requests >= dev.info()["requests"] - 1, 2.0, what="the requests to reach the emulator")
    assert dev.info()["requests"] - 1 <= emu.requests <= dev.info()["requests"]


def test_reply_terminated_by_crlf(make):
    with ScaleEmulator(1.0, terminator="\r\n") as e:
        dev, image = make(e.port, terminator="\r")     # the LF starts the next line; stripped
        for _ in range(3):
            fresh(dev)
        assert dev.info()["malformed"] == 0 and image[0] == pytest.approx(0.001)


def test_free_running(make):
    with ScaleEmulator(10.0, velocity=100.0, free_running=True, rate=200.0) as e:
        dev, image = make(e.port, request=None)      # null (like "") = free-running
        first = image[0]
        statuses = []
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            statuses.append(dev.read(0.0))
            time.sleep(0.01)  # the scan period while the scale moves (behaviour under test, not a wait)
        assert Status.FAULT not in statuses
        assert statuses.count(Status.OK) > len(statuses) // 2
        assert image[0] > first + 0.01           # moved by ~30 mm in 0.3 s
        assert dev.info()["requests"] == 0 and e.requests == 0


def drained_free_running(make, e):
    """A free-running device whose emulator has stopped streaming, input drained."""
    dev, image = make(e.port, request="", stale_timeout=5.0)
    e.free_running = False
    quiet = []  # the stream has stopped when two reads 20 ms apart find nothing new

    def stopped():
        quiet.append(dev.read(0.0) == Status.STALE)
        return quiet[-2:] == [True, True]
    wait_until(stopped, 2.0, interval=0.02, what="the emulator to stop streaming")
    return dev, image


def test_partial_lines_across_reads(make):
    with ScaleEmulator(1.0, free_running=True, rate=100.0) as e:
        dev, image = drained_free_running(make, e)
        before = image[0]
        for piece in (b"+00", b"17.2"):
            e.send_raw(piece)
            bytes_waiting(dev, len(piece))
            assert dev.read(0.0) == Status.STALE
            assert image[0] == before
        e.send_raw(b"50\r+0018.0")
        fresh(dev)
        assert image[0] == pytest.approx(0.01725)
        e.send_raw(b"00\r")
        fresh(dev)
        assert image[0] == pytest.approx(0.018)
        assert dev.info()["malformed"] == 0


def test_newest_of_several_lines_wins(make):
    with ScaleEmulator(1.0, free_running=True, rate=100.0) as e:
        dev, image = drained_free_running(make, e)
        ok = dev.info()["lines_ok"]
        e.send_raw(b"+1.0\r+2.0\r+3.0\r")
        fresh(dev)
        assert image[0] == pytest.approx(0.003)
        assert dev.info()["lines_ok"] == ok + 3


def test_garbage_without_terminator_is_capped(make):
    with ScaleEmulator(1.0, free_running=True, rate=100.0) as e:
        dev, image = drained_free_running(make, e)
        for _ in range(5):
            e.send_raw(b"x" * 1000)
            bytes_waiting(dev, 1000)
            assert dev.read(0.0) != Status.FAULT
        info = dev.info()
        assert info["overflows"] >= 1 and info["malformed"] >= 1
        assert len(dev._buf) <= 1024 + 1000
        e.send_raw(b"\r+0005.000\r")
        fresh(dev)
        assert image[0] == pytest.approx(0.005)


def test_corrupt_lines_are_counted_and_ignored(make, emu):
    dev, image = make(emu.port)
    emu.corrupt_next(3)
    statuses = read_until(dev, lambda s: dev.info()["malformed"] == 3, timeout=2.0)
    assert Status.FAULT not in statuses
    emu.position = 20.0
    read_until(dev, lambda s: s == Status.OK and image[0] == pytest.approx(0.02))
    info = dev.info()
    assert info["malformed"] == 3 and info["errors"] == 0 and info["lines_ok"] >= 2


@pytest.mark.parametrize("pattern,non_finite", [
    (DEFAULT_PATTERN, 1),        # only "+1e999" looks like a number to the default pattern
    (r"^\s*(\S+)\s*$", 3),       # a permissive pattern lets "nan" and "inf" through to float()
])
def test_non_finite_numbers_are_corrupt_lines_never_positions(make, emu, pattern, non_finite):
    dev, image = make(emu.port, pattern=pattern)
    fresh(dev)
    emu.non_finite_next(3)       # "+1e999", "nan", "inf"
    seen = []

    def scan_until_all_counted(status):
        seen.append((status, image[0]))
        return dev.info()["malformed"] == 3
    read_until(dev, scan_until_all_counted, timeout=2.0)
    assert all(status != Status.FAULT and math.isfinite(x) for status, x in seen), seen
    assert image[0] == pytest.approx(0.0125)
    info = dev.info()
    assert info["non_finite"] == non_finite and info["last_line"] in ("+1e999", "nan", "inf")
    fresh(dev)                   # the scale answers again with a finite number
    assert image[0] == pytest.approx(0.0125)


def test_a_position_that_overflows_is_a_corrupt_line(make, emu):
    dev, image = make(emu.port, unit="m", scale=1e10)   # 1e300 m * 1e10 = inf
    fresh(dev)
    value = image[0]
    emu.silent = True
    dev._ser.reset_input_buffer()
    emu.send_raw(b"+1e300\r")
    read_until(dev, lambda s: dev.info()["non_finite"] == 1)
    assert image[0] == value and dev.info()["malformed"] == 1


def test_error_line_faults_with_reason(make, emu):
    dev, image = make(emu.port)
    fresh(dev)
    value = image[0]
    emu.error_next(1)
    read_until(dev, lambda s: s == Status.FAULT)
    assert "#E01" in dev.fault_reason and emu.port in dev.fault_reason
    assert dev.info()["errors"] == 1 and dev.info()["last_line"] == "#E01"
    assert image[0] == value
    fresh(dev)                 # the device answers again: the executive decides what a fault means


def test_silence_beyond_stale_timeout_faults_naming_the_port(make, emu):
    dev, image = make(emu.port, stale_timeout=0.2)
    fresh(dev)
    emu.silent = True
    t_silent = time.monotonic()
    statuses = read_until(dev, lambda s: s == Status.FAULT, timeout=2.0)  # (test_read_never_blocks: no blocking)
    assert time.monotonic() - t_silent >= 0.15
    assert statuses.count(Status.STALE) >= 10 and Status.OK not in statuses[2:]
    assert emu.port in dev.fault_reason and "no valid reading" in dev.fault_reason
    assert re.search(r"for 0\.2\d\d s", dev.fault_reason)


@pytest.mark.timing
def test_read_never_blocks(make, emu):
    dev, _ = make(emu.port)
    emu.silent = True
    for _ in range(50):
        t0 = time.monotonic()
        dev.read(0.0)
        assert time.monotonic() - t0 < 0.05


def test_emulator_gone_gives_fault_not_exception(make):
    e = ScaleEmulator(1.0).start()
    dev, _ = make(e.port, stale_timeout=0.1)
    e.stop()
    read_until(dev, lambda s: s == Status.FAULT)
    assert dev.fault_reason


# --------------------------------------------------------------------------- lifecycle

def test_missing_port_raises_device_error_naming_it(make):
    with pytest.raises(DeviceError, match="/dev/does-not-exist-hilsplc does not exist") as err:
        make("/dev/does-not-exist-hilsplc")
    assert err.value.device == "scale"
    with pytest.raises(DeviceError, match="cannot open port nosuchscheme://x"):
        make("nosuchscheme://x")


def test_busy_port_raises_device_error(make, emu):
    make(emu.port)
    with pytest.raises(DeviceError, match="is in use by device 'scale' of this process") as err:  # hilsplc's lock
        make(emu.port)
    assert emu.port in str(err.value)


def test_a_port_another_program_holds_is_busy(make, emu):
    import serial
    with serial.Serial(emu.port, exclusive=True):  # a program that locks the tty, not through hilsplc.ports
        with pytest.raises(DeviceError, match="busy") as err:
            make(emu.port)
    assert emu.port in str(err.value)


def test_no_first_reading_within_open_timeout(make, emu):
    emu.silent = True
    t0 = time.monotonic()
    with pytest.raises(DeviceError, match=re.escape(emu.port)) as err:
        make(emu.port, open_timeout=0.3)
    assert 0.25 < time.monotonic() - t0 < 1.5
    assert "within 0.3 s" in str(err.value)


def test_error_at_configure_raises(make, emu):
    emu.error_next(1)
    with pytest.raises(DeviceError, match="#E01"):
        make(emu.port, open_timeout=0.5)


def test_pyserial_url(make, emu, tmp_path):
    log = tmp_path / "spy.txt"
    dev, image = make(f"spy://{emu.port}?file={log}")
    assert image[0] == pytest.approx(0.0125)
    fresh(dev)
    dev.close()
    assert "+00012.500" in log.read_text()


def test_io_error_at_configure_is_a_device_error(make):
    # loop:// emulates the baud rate and refuses a non-blocking write: a clean DeviceError
    with pytest.raises(DeviceError, match="loop://"):
        make("loop://")


def test_close_is_idempotent_and_safe_is_a_no_op(make, emu):
    dev, _ = make(emu.port)
    dev.safe()
    dev.close()
    dev.close()
    dev.safe()
    assert dev.read(0.0) == Status.FAULT and "not open" in dev.fault_reason
    never_opened, _ = make(emu.port, configure=False)
    never_opened.close()


def test_info(make, emu):
    dev, _ = make(emu.port)
    fresh(dev)
    info = dev.info()
    assert info["port"] == emu.port and info["last_line"] == "+00012.500"
    assert info["lines_ok"] >= 2 and {"malformed", "errors", "requests"} <= set(info)


# --------------------------------------------------------------------------- emulator as a process

def test_emulator_command_line(make):
    proc = subprocess.Popen([sys.executable, "-m", "hilsplc_serial_scale.emulator",
                             "--position", "12.5", "--velocity", "1.0"],
                            stdout=subprocess.PIPE, text=True)
    try:
        port = proc.stdout.readline().strip()
        assert port.startswith("/dev/")
        dev, image = make(port)
        assert 0.0125 <= image[0] < 0.0135
        fresh(dev)
    finally:
        proc.terminate()
        assert proc.wait(timeout=5) == 0

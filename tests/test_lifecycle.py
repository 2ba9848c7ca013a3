"""The device lifecycle: the base class's public steps and the plugin's hooks, the order across devices, and failures.

See :mod:`hilsplc.contract.component` (the contract of one device) and :mod:`hilsplc.scan.lifecycle` (the
order across the station's devices).
"""
from __future__ import annotations

import gc
import json
import subprocess
import sys
import warnings

import fakes
import pytest
from conftest import FAKE_STATION, open_fakes

from hilsplc import Device, Status
from hilsplc.contract.clock import VirtualClock
from hilsplc.scan.executive import EXIT_FAULT, EXIT_OK
from hilsplc.scan.lifecycle import apply_safe_outputs, shutdown
from hilsplc.station.assembly import build
from hilsplc.testing import standalone

ORDER = ["sensor", "actuator", "drive2"]
"""The devices of :func:`line`, in station order."""


def line(station_from, *overrides):
    """The fake station (tests/conftest.py) with a second actuator, ``drive2``, at its end."""
    return station_from(FAKE_STATION, ["devices.drive2={type: fake.actuator, safe_value: -2.0}", *overrides])


def calls(step):
    """The devices that got ``step``, in the order they got it."""
    return [name for name, s in fakes.EVENTS if s == step]


# ---- one device: what the base class guarantees --------------------------------------------------

class Conn:
    """Stands in for a connection that fails when used after it was closed."""

    def __init__(self):
        self.open = True

    def close(self):
        if not self.open:
            raise OSError("bad file descriptor")
        self.open = False


class Drive(Device):
    """A device written the simple way: no guard against being closed twice or stopped unopened."""

    TYPE = "test.drive"
    SIMULATED = True

    def __init__(self, name, params, ctx):
        super().__init__(name, params, ctx)
        self.conn = None
        self.log = []

    def on_configure(self):
        self.conn = Conn()
        self.log.append("configure")

    def on_activate(self):
        self.log.append("activate")

    def write(self, t):
        return Status.OK

    def on_safe(self):
        assert self.conn.open, "safe() without a connection"  # fails unless configured and not closed
        self.log.append("safe")

    def on_deactivate(self):
        self.log.append("deactivate")

    def on_close(self):
        self.conn.close()  # AttributeError when never configured, OSError the second time
        self.log.append("close")


def drive(cls=Drive):
    dev, _, _ = standalone(cls, name="drive")
    return dev


def test_states_follow_the_steps():
    dev = drive()
    seen = [dev.state]
    for step in ("configure", "activate", "safe", "deactivate", "close"):
        getattr(dev, step)()
        seen.append(dev.state)
    assert seen == ["built", "configured", "active", "active", "configured", "closed"]
    assert dev.log == ["configure", "activate", "safe", "deactivate", "close"]


def test_close_is_idempotent_even_when_the_subclass_close_is_not():
    dev = drive()
    dev.configure()
    dev.close()
    dev.close()  # Drive.close would raise OSError now
    assert dev.log == ["configure", "close"] and dev.state == "closed"
    dev = drive()
    with pytest.raises(AttributeError):
        dev.close()  # never configured: the subclass's close fails, once
    dev.close()
    assert dev.state == "closed"


def test_safe_is_harmless_before_configure_and_after_close():
    dev = drive()
    dev.safe()  # never configured: Drive.safe would fail
    dev.deactivate()  # never activated: nothing to disable
    dev.configure()
    dev.safe()  # configured, never activated: the safe outputs are applied (hilsplc safe does this)
    dev.close()
    dev.safe()
    dev.deactivate()
    assert dev.log == ["configure", "safe", "close"]


def test_steps_out_of_order_are_refused():
    dev = drive()
    with pytest.raises(RuntimeError, match="device 'drive': activate\\(\\) in state 'built'"):
        dev.activate()
    dev.configure()
    with pytest.raises(RuntimeError, match="configure\\(\\) in state 'configured'"):
        dev.configure()
    dev.close()


def test_a_failed_step_still_counts():
    class Flaky(Drive):
        def on_activate(self):
            raise OSError("drive did not enable")

    dev = drive(Flaky)
    dev.configure()
    with pytest.raises(OSError):
        dev.activate()
    assert dev.state == "active"  # it may have enabled the drive half-way: it gets deactivate()
    dev.deactivate()
    dev.close()
    assert dev.log == ["configure", "deactivate", "close"]


def test_a_failed_configure_still_gets_safe_and_close():
    class NoPort(Drive):
        def on_configure(self):
            self.log.append("configure")
            raise OSError("no such port")

        def on_safe(self):
            self.log.append("safe")

        def on_close(self):
            self.log.append("close")

    dev = drive(NoPort)
    with pytest.raises(OSError, match="no such port"):
        dev.configure()
    assert dev.state == "configured"  # it may have opened something half-way
    dev.safe()
    dev.close()
    dev.close()
    assert dev.log == ["configure", "safe", "close"] and dev.state == "closed"


def test_super_calls_and_patched_hooks_keep_the_state_logic(monkeypatch):
    class Geared(Drive):
        def on_close(self):
            self.log.append("gearbox released")
            super().on_close()  # reaches Drive.on_close, once

    dev = drive(Geared)
    dev.configure()
    dev.close()
    dev.close()
    assert dev.log == ["configure", "gearbox released", "close"]
    monkeypatch.setattr(Geared, "on_close", lambda self: self.log.append("patched"))
    dev = drive(Geared)
    dev.configure()
    dev.close()
    dev.close()
    assert dev.log == ["configure", "patched"] and dev.state == "closed"


def test_a_hook_may_call_other_steps():
    class Brake(Drive):
        def on_close(self):
            self.safe()  # still configured while closing: the safe outputs apply
            self.deactivate()  # not active: nothing
            super().on_close()

        def on_deactivate(self):
            self.log.append("deactivate")
            self.safe()  # configured again: the safe outputs apply

    dev = drive(Brake)
    dev.configure()
    dev.activate()
    dev.deactivate()
    assert dev.state == "configured"
    dev.close()
    assert dev.log == ["configure", "activate", "deactivate", "safe", "safe", "close"]
    dev.safe()  # closed: nothing
    assert dev.log[-1] == "close" and dev.state == "closed"


def test_the_default_safe_open_is_the_configure_hook():
    dev = drive()
    dev.safe_open()
    assert dev.state == "configured" and dev.log == ["configure"]
    with pytest.raises(RuntimeError, match="device 'drive': safe_open\\(\\) in state 'configured'"):
        dev.safe_open()
    dev.close()


@pytest.mark.parametrize("step", ["configure", "safe_open", "activate", "safe", "deactivate", "close"])
def test_an_old_style_override_is_refused(step):
    old = type("Old", (Drive,), {step: lambda self: None})
    message = f"overrides {step}(): implement on_{step}() instead (the base class owns {step}())"
    assert old.contract_problems() == [message]
    with pytest.raises(TypeError) as info:
        drive(old)
    assert str(info.value) == f"Old {message}"
    assert Drive.contract_problems() == []


def test_an_old_style_override_is_refused_by_the_registry(tmp_path):
    from test_plugins import write_dist
    write_dist(tmp_path, "hilsplc-oldstyle", "hilsplc_oldstyle", """
        from hilsplc import Device, Status, hookimpl

        class Sensor(Device):
            '''Written against the old lifecycle.'''
            TYPE = "oldstyle.sensor"
            WRITES = {"y": "1"}

            def read(self, t):
                return Status.OK

            def close(self):
                pass

        @hookimpl
        def hilsplc_device_types():
            return [Sensor]
    """, "oldstyle")
    code = "from hilsplc.station.registry import load_registry; print(*load_registry().broken, sep='\\n')"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                       env={"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"})
    assert ("plugin 'oldstyle' from hilsplc-oldstyle 0.3: device class hilsplc_oldstyle.Sensor breaks the Device "
            "contract: overrides close(): implement on_close() instead (the base class owns close())"
            in r.stdout.splitlines()), r.stdout


def test_a_device_with_neither_read_nor_write_cannot_be_instantiated():
    class Mute(Device):
        TYPE = "test.mute"

    class Resource(Device):
        TYPE = "test.resource"
        SHARED_RESOURCE = True

    with pytest.raises(TypeError, match="Can't instantiate abstract class Mute .*read, write"):
        standalone(Mute)
    with pytest.raises(TypeError, match="abstract class Device"):
        standalone(Device)
    assert Mute.contract_problems() == ["implements neither read() nor write() (a device that only serves other "
                                        "devices declares SHARED_RESOURCE = True)"]
    assert Resource.contract_problems() == [] and standalone(Resource)[0].state == "built"
    assert Drive.__abstractmethods__ == frozenset()  # write() is enough


def test_a_device_left_open_says_so_when_collected():
    dev = drive()
    dev.configure()
    with pytest.warns(ResourceWarning, match="device 'drive' \\(.*Drive\\) was left configured"):
        del dev
        gc.collect()
    with warnings.catch_warnings():
        warnings.simplefilter("error", ResourceWarning)
        closed, built = drive(), drive()
        closed.configure()
        closed.close()
        del closed, built
        gc.collect()


def test_the_autouse_check_finds_an_open_fake_device(station_from):
    assembly = build(line(station_from), VirtualClock())
    sensor = assembly.devices[0]
    assert open_fakes() == []
    sensor.configure()
    assert open_fakes() == ["'sensor' (fake.sensor, configured)"]
    sensor.close()
    assert open_fakes() == []


# ---- the station: order and the steps each device gets -------------------------------------------

def test_order_of_a_normal_run(station_from, run_station):
    result, _, _ = run_station(line(station_from), duration=0.5, record=False)
    assert result.exit_code == EXIT_OK
    assert calls("configure") == ORDER and calls("activate") == ORDER
    for step in ("safe", "deactivate", "close"):
        assert calls(step) == ORDER[::-1], step
    # every device: all its safe outputs before any deactivate, and those before any close
    steps = [s for _, s in fakes.EVENTS if s in ("safe", "deactivate", "close")]
    assert steps == sorted(steps, key=["safe", "deactivate", "close"].index)


def test_deactivate_only_what_activated(station_from, run_station):
    st = line(station_from, "devices.actuator.fails_in=activate")
    result, assembly, _ = run_station(st, duration=0.5, record=False)
    assert result.exit_code == EXIT_FAULT and result.fault["component"] == "devices.actuator"
    assert calls("activate") == ["sensor", "actuator"]
    assert calls("safe") == ORDER[::-1]  # every configured device
    assert calls("deactivate") == ["actuator", "sensor"]  # drive2 never activated
    assert calls("close") == ORDER[::-1]
    assert [d.state for d in assembly.devices] == ["closed"] * 3


def test_configure_failure_safes_only_what_was_configured(station_from, run_station):
    result, _, _ = run_station(line(station_from, "devices.sensor.configure_fails=true"), duration=0.5,
                               record=False)
    assert result.exit_code == EXIT_FAULT
    assert calls("configure") == ["sensor"] and calls("activate") == []
    assert calls("safe") == ["sensor"] and calls("deactivate") == []
    assert calls("close") == ORDER[::-1]


def test_write_fault_faults_the_run_naming_the_device(station_from, run_station):
    result, assembly, out = run_station(line(station_from, "devices.drive2.write_fault_at=3"), duration=2.0)
    assert result.exit_code == EXIT_FAULT == 3
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ended"] == "fault" and summary["exit_code"] == 3
    assert summary["fault"]["component"] == "devices.drive2" and "drive tripped" in summary["fault"]["reason"]
    assert summary["scans"] == 3
    assert assembly.devices[2].output == -2.0  # the safe value
    assert calls("close") == ORDER[::-1]


@pytest.mark.parametrize("step", ["safe", "deactivate", "close"])
def test_a_step_that_raises_during_shutdown_stops_no_other_device(station_from, run_station, step):
    result, assembly, out = run_station(line(station_from, f"devices.actuator.fails_in={step}"), duration=0.5)
    if step == "safe":  # outputs that were not confirmed safe are a fault of the run (exit 3)
        assert result.exit_code == EXIT_FAULT and result.fault["component"] == "devices.actuator"
        assert "safe outputs NOT confirmed on actuator" in result.reason
    else:  # the outputs are safe: a failed deactivate or close is a warning
        assert result.exit_code == EXIT_OK and result.ended == "duration"
    for s in ("safe", "deactivate", "close"):
        assert calls(s) == ORDER[::-1], s  # actuator got its turn (and failed), the others theirs
    summary = json.loads((out / "summary.json").read_text())
    assert f"device 'actuator': {step}() failed: RuntimeError: {step} went wrong" in summary["warnings"]
    assert assembly.devices[2].output == -2.0 and assembly.devices[1].output == -1.0
    assert [d.state for d in assembly.devices] == ["closed"] * 3
    assert summary["safe_state"]["actuator"][step] == f"failed: RuntimeError: {step} went wrong"
    assert summary["safe_state"]["sensor"] == {"safe": "done", "deactivate": "done", "close": "done"}


def test_shutdown_sequence_on_its_own():
    """shutdown() itself (not only the base class) leaves out devices that never activated."""
    log = []

    class Stub:
        def __init__(self, name, state):
            self.name, self.state = name, state

        def __getattr__(self, step):
            return lambda: log.append((self.name, step))

    a, b, c = Stub("a", "active"), Stub("b", "configured"), Stub("c", "built")
    assert shutdown([a, b], [a, b, c], {}).problems == []
    assert log == [("b", "safe"), ("a", "safe"), ("a", "deactivate"), ("c", "close"), ("b", "close"), ("a", "close")]


def test_apply_safe_outputs_order(station_from):
    assembly = build(line(station_from, "devices.drive2.fails_in=safe"), VirtualClock())
    problems = apply_safe_outputs(assembly).problems
    assert problems == ["device 'drive2': safe() failed: RuntimeError: safe went wrong"]
    assert calls("configure") == ORDER
    assert calls("safe") == ORDER[::-1] and calls("close") == ORDER[::-1]
    assert calls("activate") == calls("deactivate") == []  # nothing ran, nothing to disable


def test_safe_command_exits_3_when_a_safe_output_fails(tmp_path):
    from test_plugins import write_dist
    write_dist(tmp_path, "hilsplc-stuck", "hilsplc_stuck", """
        from hilsplc import Device, Status, hookimpl

        class Stuck(Device):
            '''A drive whose brake does not engage.'''
            TYPE = "stuck.drive"
            SIMULATED = True
            WRITES = {"y": "m"}

            def read(self, t):
                return Status.OK

            def on_safe(self):
                raise OSError("brake did not engage")

        @hookimpl
        def hilsplc_device_types():
            return [Stuck]
    """, "stuck")
    station = tmp_path / "s.yaml"
    station.write_text("station: {name: s}\nscan: {period: 0.1}\ndevices:\n  d: {type: stuck.drive}\n")
    env = {"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"}
    r = subprocess.run([sys.executable, "-m", "hilsplc", "safe", str(station)], capture_output=True, text=True,
                       env=env, timeout=60)
    assert r.returncode == EXIT_FAULT == 3, r.stderr
    assert "device 'd': safe() failed: OSError: brake did not engage" in r.stderr
    assert "safe outputs applied to 0 of 1 devices" in r.stdout

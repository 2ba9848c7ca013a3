"""Plugin discovery through installed entry points, and plugins that fail."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import types

import pytest

from hilsplc import Block, hookimpl
from hilsplc.plugins import load_registry


def test_builtins_come_through_the_entry_point_group():
    from importlib.metadata import entry_points
    eps = {ep.name: ep for ep in entry_points(group="hilsplc")}
    assert eps["blocks"].value == "hilsplc.blocks.plugin" and eps["blocks"].dist.name == "hilsplc"
    assert eps["sim"].value == "hilsplc.sim.plugin"
    reg = load_registry()
    assert reg.blocks["hils.dynamics"].plugin.name == "blocks"
    assert reg.devices["sim.force_sensor"].plugin.distribution == "hilsplc"
    assert reg.devices["serial.scale"].plugin.distribution == "hilsplc-serial-scale"
    # with entry points off, nothing is there: the built-ins are not special-cased
    assert not load_registry(entry_points=False).blocks


def write_dist(root, dist, module, body, ep_name):
    (root / f"{module}.py").write_text(textwrap.dedent(body))
    info = root / f"{dist.replace('-', '_')}-0.3.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.3\n")
    (info / "entry_points.txt").write_text(f"[hilsplc]\n{ep_name} = {module}\n")


@pytest.mark.slow
def test_a_plugin_that_fails_to_import_breaks_only_itself(tmp_path):
    write_dist(tmp_path, "hilsplc-broken", "hilsplc_broken", "import a_vendor_sdk_that_is_missing\n", "broken")
    write_dist(tmp_path, "hilsplc-raises", "hilsplc_raises", """
        from hilsplc import hookimpl
        @hookimpl
        def hilsplc_device_types():
            raise RuntimeError("license check failed")
    """, "raises")
    env = {"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"}
    r = subprocess.run([sys.executable, "-m", "hilsplc", "plugins", "--json"], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    types = {row["type"] for row in json.loads(r.stdout)}
    assert {"hils.dynamics", "sim.testbed"} <= types
    assert "plugin 'broken' from hilsplc-broken 0.3: failed to import 'hilsplc_broken': ModuleNotFoundError" in r.stderr
    assert ("plugin 'raises' from hilsplc-raises 0.3: hilsplc_device_types() raised RuntimeError: "
            "license check failed") in r.stderr
    # a station that uses only healthy plugins still checks fine
    from conftest import ROOT
    r = subprocess.run([sys.executable, "-m", "hilsplc", "check", str(ROOT / "stations/sim-exp1-hils.yaml")],
                       capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr


@pytest.mark.slow
def test_unknown_type_mentions_broken_plugins(tmp_path):
    write_dist(tmp_path, "hilsplc-broken", "hilsplc_broken", "raise ImportError('no libusb')\n", "broken")
    station = tmp_path / "s.yaml"
    station.write_text("station: {name: s}\nscan: {period: 0.1}\ndevices:\n  d: {type: broken.drive}\n")
    r = subprocess.run([sys.executable, "-m", "hilsplc", "check", str(station)], capture_output=True, text=True,
                       env={"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"})
    assert r.returncode == 2
    assert f"{station}:4:13: devices.d.type: unknown device type 'broken.drive'" in r.stderr
    assert "plugins that failed to load: plugin 'broken' from hilsplc-broken 0.3" in r.stderr


class Dup(Block):
    """Duplicate of a built-in type name."""
    TYPE = "hils.dynamics"

    def update(self, t):  # pragma: no cover
        pass


class NotADevice:
    TYPE = "x.y"


def test_duplicate_type_and_bad_classes_are_plugin_errors():
    class P1:
        @hookimpl
        def hilsplc_block_types(self):
            return [Dup]

    class P2:
        @hookimpl
        def hilsplc_device_types(self):
            return [NotADevice]

    class P3:
        @hookimpl
        def hilsplc_no_such_hook(self):
            return []

    reg = load_registry({"dup": P1(), "bad": P2(), "typo": P3()})
    msgs = [str(e) for e in reg.broken]
    assert any("plugin 'dup'" in m and "block type 'hils.dynamics' is already provided by plugin 'blocks'" in m
               for m in msgs), msgs
    assert any("plugin 'bad'" in m and "not a subclass of hilsplc.Device" in m for m in msgs), msgs
    assert any("plugin 'typo'" in m and "invalid hook implementation" in m for m in msgs), msgs
    assert reg.blocks["hils.dynamics"].plugin.name == "blocks"  # the built-in is intact


@pytest.mark.slow
def test_disable_plugins_by_name():
    import os
    env = dict(os.environ, HILSPLC_DISABLE_PLUGINS="serial_scale")
    r = subprocess.run([sys.executable, "-m", "hilsplc", "plugins", "--json"], capture_output=True, text=True, env=env)
    types = {row["type"] for row in json.loads(r.stdout)}
    assert "serial.scale" not in types and "hils.dynamics" in types


def test_a_hook_not_marked_hookimpl_is_never_called():
    calls = []

    class Unmarked:
        """Has the hook's name but no @hookimpl: pluggy does not see it, so neither do we."""

        def hilsplc_device_types(self):
            calls.append("device")
            return [NotADevice]

        def hilsplc_block_types(self):
            calls.append("block")
            return [Dup]

    module = types.ModuleType("hilsplc_unmarked")
    module.hilsplc_device_types = Unmarked().hilsplc_device_types
    reg = load_registry({"unmarked": module, "unmarked_obj": Unmarked()})
    assert calls == [] and not reg.broken, reg.broken
    assert {p.name for p in reg.plugins} >= {"unmarked", "unmarked_obj"}
    infos = list(reg.devices.values()) + list(reg.blocks.values())
    assert not [t for t in infos if t.plugin.name.startswith("unmarked")]


@pytest.mark.slow
def test_a_class_that_breaks_its_contract_is_refused_naming_plugin_and_class(tmp_path):
    write_dist(tmp_path, "hilsplc-halfdone", "hilsplc_halfdone", """
        from hilsplc import Block, Device, hookimpl

        class Filter(Block):
            '''Forgot update().'''
            TYPE = "half.filter"

        @hookimpl
        def hilsplc_block_types():
            return [Filter]
    """, "halfdone")
    write_dist(tmp_path, "hilsplc-mute", "hilsplc_mute", """
        from hilsplc import Device, hookimpl

        class Mute(Device):
            '''Neither read nor write.'''
            TYPE = "mute.device"

        class Rig(Device):
            '''Used by other devices only.'''
            TYPE = "mute.rig"
            SHARED_RESOURCE = True

        @hookimpl
        def hilsplc_device_types():
            return [Rig, Mute]
    """, "mute")
    code = ("import json; from hilsplc.plugins import load_registry; r = load_registry(); "
            "print(json.dumps({'broken': [str(e) for e in r.broken], 'types': sorted(r.devices) + sorted(r.blocks)}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"})
    got = json.loads(out.stdout)
    assert any(m.startswith("plugin 'halfdone' from hilsplc-halfdone 0.3:") and "hilsplc_halfdone.Filter" in m
               and "abstract method update() is not implemented" in m for m in got["broken"]), got["broken"]
    assert any(m.startswith("plugin 'mute' from hilsplc-mute 0.3:") and "hilsplc_mute.Mute" in m
               and "implements neither read() nor write()" in m for m in got["broken"]), got["broken"]
    # the plugin is refused as a whole (its shared resource too); the built-in testbed is a shared resource
    assert "mute.rig" not in got["types"] and "sim.testbed" in got["types"] and "hils.dynamics" in got["types"]


def test_python_refuses_a_block_without_update():
    class NoUpdate(Block):
        TYPE = "x.no_update"

    from hilsplc.testing import standalone
    with pytest.raises(TypeError, match="abstract"):
        standalone(NoUpdate)

"""Plugin discovery through installed entry points, and plugins that fail."""
from __future__ import annotations

import importlib
import json
import subprocess
import sys
import textwrap
import types
from importlib.metadata import version

import pytest

from hilsplc import Block, hookimpl
from hilsplc.station.registry import load_registry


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


def write_dist(root, dist, module, body, ep_name, version="0.3"):
    """An installed distribution ``dist`` in folder ``root`` (a sys.path entry): module ``module``
    with ``body``, registered as the ``hilsplc`` entry point ``ep_name``."""
    (root / f"{module}.py").write_text(textwrap.dedent(body))
    info = root / f"{dist.replace('-', '_')}-{version}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: {version}\n")
    (info / "entry_points.txt").write_text(f"[hilsplc]\n{ep_name} = {module}\n")


@pytest.fixture
def installed(tmp_path, monkeypatch):
    """``installed(dist, module, body, ep_name, version)``: a distribution on this process's sys.path
    (gone after the test). Give each module a name no other test uses: a module stays imported."""
    monkeypatch.syspath_prepend(str(tmp_path))

    def install(*args, **kwargs):
        write_dist(tmp_path, *args, **kwargs)
        importlib.invalidate_caches()
    return install


def plugin_body(*classes, contract='">=1.0,<2"'):
    """A plugin module's text: ``classes`` are (class name, "device" or "block", TYPE); ``contract``
    the HILSPLC_CONTRACT expression (None: none declared)."""
    lines = ["from hilsplc import Block, Device, Status, hookimpl"]
    if contract is not None:
        lines.append(f"HILSPLC_CONTRACT = {contract}")
    for name, kind, type_name in classes:
        if kind == "device":
            lines += [f"class {name}(Device):", f"    '{name}.'", f"    TYPE = {type_name!r}",
                      "    WRITES = {'x': 'm'}", "    def read(self, t):", "        return Status.OK"]
        else:
            lines += [f"class {name}(Block):", f"    '{name}.'", f"    TYPE = {type_name!r}",
                      "    def update(self, t):", "        pass"]
    for kind in ("device", "block"):
        names = [n for n, k, _ in classes if k == kind]
        if names:
            lines += ["@hookimpl", f"def hilsplc_{kind}_types():", f"    return [{', '.join(names)}]"]
    return "\n".join(lines) + "\n"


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


def test_a_builtin_type_provided_again_and_bad_classes_are_plugin_errors():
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
    assert any("plugin 'bad'" in m and "not a subclass of hilsplc.Device" in m for m in msgs), msgs
    assert any("plugin 'typo'" in m and "invalid hook implementation" in m for m in msgs), msgs
    # a built-in is no exception: provided twice, it is unusable (which one runs must not be an accident)
    assert [str(c) for c in reg.conflicts] == [
        f"block type 'hils.dynamics' is provided by plugin 'blocks' (hilsplc {version('hilsplc')}) and plugin 'dup' "
        "(<local> 0): "
        "the type is unusable until all but one of them are uninstalled or disabled (HILSPLC_DISABLE_PLUGINS, "
        "entry-point names: blocks, dup)"]
    assert "hils.dynamics" not in reg.blocks and "hils.slip" in reg.blocks  # the built-ins' other types stay
    assert {"dup", "blocks"} <= {p.name for p in reg.plugins}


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
    code = ("import json; from hilsplc.station.registry import load_registry; r = load_registry(); "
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


# --- the TYPE naming rule --------------------------------------------------------------------------------------

def test_every_type_of_the_builtins_plugins_and_test_plugins_follows_the_naming_rule(registry):
    from hilsplc.station.registry import TYPE_NAME
    names = list(registry.devices) + list(registry.blocks)
    assert {"sim.testbed", "hils.dynamics", "cia402.drive", "can.bus", "dbc.device", "fake.sensor"} <= set(names)
    assert [n for n in names if not TYPE_NAME.fullmatch(n)] == []


@pytest.mark.parametrize("name", ["a.b", "myrig.drive", "my_rig.drive2", "odrive.axis_0", "lab.rig.drive"])
def test_a_type_name_of_lowercase_identifiers_joined_by_dots_is_accepted(name):
    cls = type("Ok", (Block,), {"TYPE": name, "update": lambda self, t: None, "__module__": "lab"})

    class P:
        HILSPLC_CONTRACT = ">=1.0,<2"

        @hookimpl
        def hilsplc_block_types(self):
            return [cls]
    reg = load_registry({"lab": P()}, entry_points=False)
    assert not reg.broken and reg.blocks[name].cls is cls


@pytest.mark.parametrize("name", ["drive", "MyRig.drive", "myrig.Drive", "my-rig.drive", "myrig..drive", "myrig.",
                                  ".drive", "1rig.drive", "myrig.2drive", "my rig.drive", "myrig.drive\n", "_rig.x"])
def test_a_type_name_that_breaks_the_rule_refuses_its_plugin_naming_plugin_distribution_and_class(installed, name):
    module = f"hilsplc_badname_{abs(hash(name))}"
    installed("hilsplc-badname", module, plugin_body(("Good", "device", "badname.good"), ("Drive", "device", name)),
              "badname", version="1.4")
    installed("hilsplc-fine", "hilsplc_fine_naming", plugin_body(("Fine", "block", "fine.block")), "fine")
    reg = load_registry()
    assert [str(e) for e in reg.broken] == [
        f"plugin 'badname' from hilsplc-badname 1.4: device class {module}.Drive: TYPE {name!r} is not a type "
        "name: lowercase identifiers joined by dots, at least two, '<plugin>.<thing>' (e.g. 'myrig.drive')"]
    # the plugin is refused as a whole, and only it
    assert "badname.good" not in reg.devices and "fine.block" in reg.blocks and "sim.testbed" in reg.devices


# --- one type, two plugins ----------------------------------------------------------------------------------------

def vendors(installed, first="vendor_a", second="vendor_b"):
    """Two distributions that both provide device type vendor.drive (and one type of their own each)."""
    installed("hilsplc-vendor-a", "hilsplc_vendor_a", plugin_body(("Drive", "device", "vendor.drive"),
                                                                  ("Own", "device", "vendor_a.sensor")), first,
              version="1.2")
    installed("hilsplc-vendor-b", "hilsplc_vendor_b", plugin_body(("Drive", "device", "vendor.drive"),
                                                                  ("Own", "block", "vendor_b.filter")), second,
              version="2.0.1")


@pytest.mark.parametrize("first,second", [("vendor_a", "vendor_b"), ("z_vendor_a", "a_vendor_b")])
def test_two_plugins_providing_one_type_make_it_unusable_whichever_sorts_first(installed, first, second):
    vendors(installed, first, second)
    reg = load_registry()
    assert "vendor.drive" not in reg.devices, "a station must not get whichever plugin loaded first"
    assert not reg.broken
    (conflict,) = reg.conflicts
    a, b = f"plugin {first!r} (hilsplc-vendor-a 1.2)", f"plugin {second!r} (hilsplc-vendor-b 2.0.1)"
    assert str(conflict).startswith("device type 'vendor.drive' is provided by ")
    assert a in str(conflict) and b in str(conflict)
    assert "the type is unusable until all but one of them are uninstalled or disabled (HILSPLC_DISABLE_PLUGINS" \
        in str(conflict)
    assert conflict.kind == "device" and conflict.type_name == "vendor.drive"
    assert {p for p, _, _ in conflict.providers} == {first, second}
    assert reg.conflict("device", "vendor.drive") is conflict and reg.conflict("block", "vendor.drive") is None
    # both plugins are loaded, with their other types
    assert reg.devices["vendor_a.sensor"].plugin.name == first and reg.blocks["vendor_b.filter"].plugin.name == second


def test_a_station_using_a_type_two_plugins_provide_is_refused_saying_so(installed, tmp_path):
    from hilsplc.errors import StationError
    from hilsplc.station.spec import parse_station
    vendors(installed)
    reg = load_registry()
    text = "station: {name: s}\nscan: {period: 0.1}\ndevices:\n  d: {type: vendor.drive}\n"
    with pytest.raises(StationError) as err:
        parse_station(text, reg, source="s.yaml")
    assert str(err.value) == f"s.yaml:4:13: devices.d.type: {reg.conflicts[0]}"
    # a station of the plugins' other types is fine
    parse_station("station: {name: s}\nscan: {period: 0.1}\ndevices:\n  d: {type: vendor_a.sensor}\n", reg)


def test_disabling_one_of_two_providers_makes_the_type_usable(installed, monkeypatch):
    vendors(installed)
    monkeypatch.setenv("HILSPLC_DISABLE_PLUGINS", "vendor_b")
    reg = load_registry()
    assert not reg.conflicts and reg.devices["vendor.drive"].plugin.distribution == "hilsplc-vendor-a"


def test_three_providers_and_every_source_conflict_alike(installed, monkeypatch, tmp_path):
    vendors(installed)
    (tmp_path / "lab_vendor_drive.py").write_text(plugin_body(("Drive", "device", "vendor.drive")))
    monkeypatch.setenv("HILSPLC_PLUGINS", "lab_vendor_drive")
    reg = load_registry()
    (conflict,) = reg.conflicts
    assert [p for p, _, _ in conflict.providers] == ["vendor_a", "vendor_b", "lab_vendor_drive"]
    assert "plugin 'lab_vendor_drive' (<HILSPLC_PLUGINS> 0)" in str(conflict)


def test_a_plugin_providing_one_type_twice_is_broken():
    class One(Block):
        TYPE = "twice.block"

        def update(self, t):  # pragma: no cover
            pass

    class Other(One):
        pass

    class P:
        HILSPLC_CONTRACT = ">=1.0"

        @hookimpl
        def hilsplc_block_types(self):
            return [One, Other]
    reg = load_registry({"twice": P()}, entry_points=False)
    assert [str(e) for e in reg.broken] == [
        "plugin 'twice' from <local> 0: block type 'twice.block' is provided twice by this plugin: by "
        f"{__name__}.{One.__qualname__} and {__name__}.{Other.__qualname__}"]
    assert not reg.conflicts and not reg.blocks


# --- the contract version -------------------------------------------------------------------------------------

def test_the_core_exports_its_contract_version():
    import re

    import hilsplc
    from hilsplc.contract.hookspecs import CONTRACT_VERSION
    assert hilsplc.CONTRACT_VERSION == CONTRACT_VERSION and re.fullmatch(r"\d+\.\d+", CONTRACT_VERSION)
    assert "CONTRACT_VERSION" in hilsplc.__all__ and "CONTRACT_VERSION" in dir(hilsplc)


@pytest.mark.parametrize("spec,clauses", [
    (">=1.0,<2", ((">=", (1, 0)), ("<", (2, 0)))),
    (" >= 1.2 , < 2 ", ((">=", (1, 2)), ("<", (2, 0)))),
    ("==1.0", (("==", (1, 0)),)),
    (">1,<=3.10,!=2.5", ((">", (1, 0)), ("<=", (3, 10)), ("!=", (2, 5)))),
])
def test_a_contract_range_parses(spec, clauses):
    from hilsplc.station.registry import parse_contract
    assert parse_contract(spec) == clauses


@pytest.mark.parametrize("spec", ["", "1.0", ">=1.0;<2", "~=1.0", ">=1.x", ">=1.0,", ">= 1 .0", "=>1.0", ">=1.0.0",
                                  1.0, None])
def test_a_contract_range_that_is_not_one_is_a_value_error(spec):
    from hilsplc.station.registry import parse_contract
    with pytest.raises(ValueError, match="not a clause|expected a string"):
        parse_contract(spec)


@pytest.mark.parametrize("spec,version,allowed", [
    (">=1.0,<2", "1.0", True), (">=1.0,<2", "1.7", True), (">=1.0,<2", "2.0", False), (">=1.0,<2", "0.9", False),
    (">=1.1,<2", "1.0", False), ("==1", "1.0", True), ("!=1.0", "1.0", False), (">1.0", "1.0", False),
    ("<=1.0", "1.0", True), (">=2.0,<3", "1.0", False), (">=1.2", "1.10", True),
])
def test_a_contract_range_allows_the_versions_it_says(spec, version, allowed):
    from hilsplc.station.registry import contract_allows
    assert contract_allows(spec, version) is allowed


def test_every_installed_plugin_and_builtin_declares_a_range_with_this_contract():
    from importlib.metadata import entry_points

    from hilsplc import CONTRACT_VERSION
    from hilsplc.station.registry import contract_allows
    eps = {ep.name: ep for ep in entry_points(group="hilsplc")}
    # the built-ins and every plugin under plugins/ (the test environment installs them all)
    assert {"blocks", "sim", "serial_scale", "leptrino", "can_bus", "can_dbc", "odrive", "cia402"} <= set(eps)
    for name, ep in eps.items():
        spec = getattr(ep.load(), "HILSPLC_CONTRACT", None)
        assert isinstance(spec, str) and contract_allows(spec, CONTRACT_VERSION), (name, spec)
    assert load_registry().warnings == []


def test_a_plugin_for_another_contract_major_is_refused_saying_so(installed):
    from hilsplc import CONTRACT_VERSION
    installed("foo-dist", "hilsplc_foo_contract", plugin_body(("Drive", "device", "foo.drive"),
                                                              contract='">=2.0,<3"'), "foo", version="1.2")
    reg = load_registry()
    assert [str(e) for e in reg.broken] == [
        f"plugin 'foo' from foo-dist 1.2: supports the hilsplc contract >=2.0,<3; this hilsplc provides "
        f"{CONTRACT_VERSION}"]
    assert "foo.drive" not in reg.devices and "foo" not in {p.name for p in reg.plugins}


def test_a_plugin_refused_for_its_contract_never_has_its_hooks_called():
    calls = []

    class Future:
        HILSPLC_CONTRACT = ">=9.0"

        @hookimpl
        def hilsplc_block_types(self):
            calls.append("called")
            return []
    reg = load_registry({"future": Future()}, entry_points=False)
    assert calls == [] and "supports the hilsplc contract >=9.0" in str(reg.broken[0])


def test_a_contract_the_core_no_longer_provides_refuses_the_builtins_too(monkeypatch):
    from hilsplc.contract import hookspecs
    monkeypatch.setattr(hookspecs, "CONTRACT_VERSION", "2.0")
    reg = load_registry()
    assert not reg.devices and not reg.blocks
    assert any(str(e) == f"plugin 'blocks' from hilsplc {version('hilsplc')}: supports the hilsplc contract "
               ">=1.0,<2; this hilsplc provides 2.0" for e in reg.broken), reg.broken


def test_an_invalid_contract_range_refuses_the_plugin(installed):
    installed("hilsplc-typo", "hilsplc_typo_contract", plugin_body(("Drive", "device", "typo.drive"),
                                                                   contract='"1.0+"'), "typo")
    reg = load_registry()
    assert [str(e) for e in reg.broken] == [
        "plugin 'typo' from hilsplc-typo 0.3: invalid HILSPLC_CONTRACT: '1.0+' in '1.0+' is not a clause such as "
        "'>=1.0' or '<2' (>=, >, <=, <, ==, != and MAJOR or MAJOR.MINOR)"]


def test_a_plugin_that_declares_no_contract_is_loaded_with_a_warning(installed):
    from hilsplc import CONTRACT_VERSION
    installed("hilsplc-old", "hilsplc_old_contract", plugin_body(("Drive", "device", "old.drive"), contract=None),
              "old", version="0.9")
    reg = load_registry()
    assert not reg.broken and reg.devices["old.drive"].plugin.name == "old"
    major = int(CONTRACT_VERSION.split(".")[0])
    assert [str(w) for w in reg.warnings] == [
        f"plugin 'old' from hilsplc-old 0.9: declares no HILSPLC_CONTRACT (the hilsplc contract versions it "
        f"supports): loaded unchecked against contract {CONTRACT_VERSION}; add HILSPLC_CONTRACT = "
        f"\">={CONTRACT_VERSION},<{major + 1}\" to its module (docs/plugins.md)"]


# --- loading only what a station needs -----------------------------------------------------------------------------

def test_a_station_command_never_imports_a_plugin_whose_types_the_station_does_not_name(tmp_path):
    """hilsplc check of a built-in station: a plugin named after none of its type prefixes is not imported
    (it would hang), and the check says nothing about it."""
    mark = tmp_path / "imported"
    write_dist(tmp_path, "hilsplc-sleepy", "hilsplc_sleepy",
               f"import pathlib, time\npathlib.Path({str(mark)!r}).write_text('x')\ntime.sleep(3600)\n", "sleepy")
    from conftest import ROOT
    r = subprocess.run([sys.executable, "-m", "hilsplc", "check", str(ROOT / "stations/sim-exp1-hils.yaml")],
                       capture_output=True, text=True, env={"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"},
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert not mark.exists() and "sleepy" not in r.stderr


def test_a_lazy_registry_sees_a_conflict_whichever_type_made_it_load_the_second_provider(installed):
    """vendor.drive is found in the plugin named 'vendor'; the block type lab.filter, in a plugin named
    after no prefix, makes the registry load every plugin, also 'zz_other' which provides vendor.drive
    again: the station is refused for the conflict, whichever section the types are in."""
    from hilsplc.errors import StationError
    from hilsplc.station.spec import parse_station
    installed("hilsplc-lazy-vendor", "hilsplc_lazy_vendor", plugin_body(("Drive", "device", "lzvendor.drive")),
              "lzvendor")
    installed("hilsplc-lazy-other", "hilsplc_lazy_other", plugin_body(("Drive", "device", "lzvendor.drive"),
                                                                      ("Filter", "block", "lzlab.filter")), "zz_other")
    text = ("station: {name: s}\nscan: {period: 0.1}\ndevices:\n  d: {type: lzvendor.drive}\n"
            "blocks:\n  f: {type: lzlab.filter}\n")
    reg = load_registry(lazy=True)
    assert "lzvendor.drive" not in reg.devices and not reg.conflicts  # nothing but the core loaded yet
    with pytest.raises(StationError, match="device type 'lzvendor.drive' is provided by "):
        parse_station(text, reg, source="s.yaml")
    # the prefix alone: the device type is found in its own plugin, the other one is never loaded
    reg = load_registry(lazy=True)
    st = parse_station("station: {name: s}\nscan: {period: 0.1}\ndevices:\n  d: {type: lzvendor.drive}\n", reg)
    assert st.devices[0].type.plugin.name == "lzvendor" and "zz_other" not in {p.name for p in reg.plugins}
    # an eager registry loads both: the conflict is there from the start
    assert load_registry().conflict("device", "lzvendor.drive") is not None

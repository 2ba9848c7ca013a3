"""Documentation that matches the code: every station key and every hook is documented."""
from __future__ import annotations

import inspect
from pathlib import Path

import pytest
from conftest import ROOT

from hilsplc import Device
from hilsplc.contract import hookspecs
from hilsplc.station.registry import load_registry
from hilsplc.station.spec import OVERRUN_SCHEMA, REALTIME_SCHEMA, RECORD_SCHEMA, SCAN_SCHEMA, SECTIONS, STATION_SCHEMA


def test_every_station_key_is_documented():
    text = (ROOT / "docs/stations.md").read_text()
    for section in SECTIONS:
        assert f"## `{section}`" in text or f"`{section}`" in text
    for schema in (STATION_SCHEMA, SCAN_SCHEMA, OVERRUN_SCHEMA, REALTIME_SCHEMA, RECORD_SCHEMA):
        for name in schema.names():
            assert f"| `{name}` |" in text, name


def test_every_hook_is_documented_for_plugin_authors():
    text = (ROOT / "docs/plugins.md").read_text()
    hooks = [n for n, f in inspect.getmembers(hookspecs, inspect.isfunction) if n.startswith("hilsplc_")]
    assert hooks
    for name in hooks:
        assert f"`{name}(" in text, name
        assert inspect.getdoc(getattr(hookspecs, name)), name


def test_every_lifecycle_step_and_hook_is_documented_for_plugin_authors():
    from hilsplc.contract.component import LIFECYCLE_STEPS, Device
    text = (ROOT / "docs/plugins.md").read_text()
    for step in LIFECYCLE_STEPS:
        assert f"`{step}()`" in text and f"`on_{step}()`" in text, step
        assert callable(getattr(Device, f"on_{step}")), step


def builtin_types(reg):
    """The types of hilsplc's own distribution: the core's docs cover these, not third parties'."""
    return [t for t in list(reg.devices.values()) + list(reg.blocks.values()) if t.plugin.distribution == "hilsplc"]


def test_every_builtin_type_is_documented():
    text = "\n".join(p.read_text() for p in sorted((ROOT / "docs").glob("*.md")))
    infos = builtin_types(load_registry())
    assert {"sim.testbed", "hils.dynamics"} <= {t.name for t in infos}
    for info in infos:
        assert f"`{info.name}`" in text, info.name
        assert info.summary, f"{info.name} has no docstring"


def test_readme_table_is_what_the_first_command_prints(registry, run_station):
    """The README quotes the Table 2 rows of `hilsplc experiment exp1`: they must be today's numbers."""
    from hilsplc.analysis.compare import compare
    from hilsplc.analysis.runs import load_run
    from hilsplc.station.spec import load_station
    runs = []
    for name in ("sim-exp1-hils", "sim-exp1-actual"):
        st = load_station(ROOT / "stations" / f"{name}.yaml", registry)
        _, _, out = run_station(st, duration=st.scan.duration)
        runs.append(load_run(out))
    table = compare(*runs).table().splitlines()
    readme = (ROOT / "README.md").read_text()
    for line in table[:4]:
        assert line in readme, line


def test_the_readme_layout_lists_every_module():
    text = (ROOT / "README.md").read_text()
    layout = text[text.index("## Layout"):]
    missing = []
    for path in sorted((ROOT / "hilsplc").rglob("*.py")):
        rel = path.relative_to(ROOT / "hilsplc")
        if rel.name == "__init__.py" and rel.parent != Path("."):
            continue  # a subpackage's __init__ is listed as its folder
        if rel.name == "plugin.py":
            folder = f"hilsplc/{rel.parent}/"
            if folder in layout and "registered by plugin.py" in layout:
                continue
        if f"  {rel.name} " not in layout or (rel.parent != Path(".") and f"hilsplc/{rel.parent}/" not in layout):
            missing.append(str(rel))
    assert not missing, f"README 'Layout' does not list: {missing}"



def test_the_cli_docstring_and_the_readme_name_every_subcommand():
    import argparse
    import re

    from hilsplc.cli import command as cli
    parser = cli.make_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    commands = list(sub.choices)
    assert {"run", "check", "plugins", "metrics", "experiment", "plot"} <= set(commands)
    readme = (ROOT / "README.md").read_text()
    layout = readme[readme.index("\nhilsplc/cli/ "):]
    layout = layout[:layout.index("\nhilsplc/analysis/ ")]  # the hilsplc/cli/ entries of 'Layout'
    block = readme[readme.index("## Commands"):readme.index("## Station files")]
    words = {"hilsplc/cli/command.py's docstring": (cli.__doc__ or "").split("\n\n")[0],
             "README 'Layout' (hilsplc/cli/)": layout}
    for command in commands:
        for where, text in words.items():
            assert command in re.findall(r"[a-z]+", text), f"{where} does not name {command!r}"
        assert re.search(rf"^hilsplc (\[-v\] )?{command} ", block, re.M), f"README 'Commands' lacks 'hilsplc {command}'"
        assert f"- `{command}` " in block, f"README 'Commands' does not describe {command!r}"


def doc_blocks(path: Path, heading: str, lang: str) -> list[str]:
    """The ```lang code blocks of the section ``heading`` (a '## ' line) of the Markdown file ``path``."""
    import re
    text = path.read_text()
    section = text[text.index(f"\n{heading}\n"):]
    section = section[:section.find("\n## ", 1)] if "\n## " in section[1:] else section
    return re.findall(rf"^```{lang}\n(.*?)^```$", section, re.M | re.S)


def minimal_device_module():
    """The plugin module of docs/plugins.md 'A minimal complete device', imported as a module."""
    import types
    (code,) = doc_blocks(ROOT / "docs/plugins.md", "## A minimal complete device", "python")
    assert code.startswith("# hilsplc_lab/plugin.py\n")
    module = types.ModuleType("hilsplc_lab_from_the_docs")
    exec(compile(code, "docs/plugins.md (A minimal complete device)", "exec"), module.__dict__)
    return module


def heater_files(tmp_path, celsius):
    (tmp_path / "temp1_input").write_text(f"{round(celsius * 1000)}\n")
    (tmp_path / "gpio17_value").write_text("1")  # as a crash could leave it: configure must switch it off
    return tmp_path / "gpio17_value", tmp_path / "temp1_input"


def test_the_minimal_device_declares_its_contract_and_its_entry_point():
    import tomllib

    from hilsplc.station.registry import contract_allows
    module = minimal_device_module()
    assert contract_allows(module.HILSPLC_CONTRACT)
    (toml,) = doc_blocks(ROOT / "docs/plugins.md", "## A minimal complete device", "toml")
    assert tomllib.loads(toml)["project"]["entry-points"]["hilsplc"] == {"lab": "hilsplc_lab.plugin"}
    reg = load_registry({"lab": module}, entry_points=False)
    assert not reg.problems and not reg.warnings, reg.problems + reg.warnings
    assert reg.devices["lab.heater"].describe()["writes"] == {"temperature": "degC"}
    assert reg.devices["lab.heater"].describe()["reads"] == {"heat": "1"}
    # the docs' station lines are a valid devices section (parsing opens nothing)
    from hilsplc.station.spec import parse_station
    (yaml,) = doc_blocks(ROOT / "docs/plugins.md", "## A minimal complete device", "yaml")
    station = parse_station("station: {name: s}\nscan: {period: 0.1}\n" + yaml, reg)
    assert [(d.name, d.type.name) for d in station.devices] == [("mat", "lab.heater")]


def test_the_minimal_device_constructor_touches_no_hardware(tmp_path):
    from hilsplc.testing import standalone
    module = minimal_device_module()
    dev, _, _ = standalone(module.Heater, name="mat", gpio=str(tmp_path / "none"), sensor=str(tmp_path / "none"))
    assert dev.params["max_temperature"] == 80.0 and dev.state == "built"
    assert list(tmp_path.iterdir()) == []


NEEDS_ON_HOOKS = pytest.mark.xfail(not hasattr(Device, "on_configure"), strict=False,
                                   reason="needs the on_* lifecycle hooks of branch contracts")


def heater_station(tmp_path, module, celsius):
    """A station of the docs' lab.heater, switched on by a constant, and a block that reads the relay's file."""
    from fakes import Const

    from hilsplc import Block, Param, hookimpl
    from hilsplc.station.spec import parse_station

    class GpioProbe(Block):
        """What the relay's GPIO file holds (the test's window on the device's writes)."""

        TYPE = "probe.gpio"
        PARAMS = (Param("path", "str"),)
        WRITES = {"relay": "1"}

        def update(self, t):
            self.image[self.slot["relay"]] = float(Path(self.params["path"]).read_text())

    class Test:
        HILSPLC_CONTRACT = ">=1.0,<2"

        @hookimpl
        def hilsplc_block_types(self):
            return [Const, GpioProbe]

    gpio, _ = heater_files(tmp_path, celsius)
    reg = load_registry({"lab": module, "test": Test()}, entry_points=False)
    assert not reg.problems, reg.problems
    path = tmp_path / "station.yaml"
    path.write_text("station: {name: doc_heater}\nscan: {period: 0.1}\n"
                    "devices:\n  mat: {type: lab.heater, gpio: gpio17_value, sensor: temp1_input}\n"
                    f"blocks:\n  on: {{type: fake.const, value: 1.0, signals: {{b: heat}}}}\n"
                    f"  probe: {{type: probe.gpio, path: {gpio}}}\n")
    return parse_station(path.read_text(), reg, source=str(path), path=path), gpio


@NEEDS_ON_HOOKS
def test_the_minimal_device_of_the_plugin_docs_runs_in_a_station(tmp_path, run_station):
    module = minimal_device_module()
    station, gpio = heater_station(tmp_path, module, 23.125)
    result, assembly, out = run_station(station, duration=1.0)
    assert result.ended == "duration" and result.exit_code == 0, result.reason
    rows = (out / "scan.csv").read_text().splitlines()
    head = rows[0].split(",")
    cols = [dict(zip(head, r.split(","))) for r in rows[1:]]
    assert len(cols) == 10
    assert {c["temperature[degC]"] for c in cols} == {"23.125"}  # read() wrote the image
    # configure switched the relay off; from the second scan on the probe sees the first write()'s "1"
    assert [float(c["relay[1]"]) for c in cols] == [0.0] + [1.0] * 9
    assert gpio.read_text() == "0"  # the stop switched it off again
    assert [d.state for d in assembly.devices] == ["closed"]


@NEEDS_ON_HOOKS
def test_the_minimal_device_faults_above_its_limit_and_is_left_safe(tmp_path, run_station):
    station, gpio = heater_station(tmp_path, minimal_device_module(), 95.0)
    result, _, _ = run_station(station, duration=1.0)
    assert result.ended == "fault" and result.exit_code == 3
    assert "temperature above max_temperature" in result.reason and "mat" in result.reason
    assert gpio.read_text() == "0"


@NEEDS_ON_HOOKS
def test_the_minimal_device_is_stale_with_its_reason_and_raises_device_errors(tmp_path):
    from hilsplc import DeviceError, Status
    from hilsplc.testing import standalone
    module = minimal_device_module()
    gpio, sensor = heater_files(tmp_path, 21.5)
    dev, image, slots = standalone(module.Heater, name="mat", gpio=str(gpio), sensor=str(sensor))
    dev.configure()
    try:
        assert gpio.read_text() == "0" and image[slots["temperature"]] == 21.5
        sensor.write_text("")  # a sensor that answers nothing this time
        assert dev.read(0.1) == Status.STALE and dev.stale_reason == "no temperature reading"
        assert image[slots["temperature"]] == 21.5  # the newest value stays
    finally:
        dev.safe()
        dev.close()
    sensor.unlink()
    dev, _, _ = standalone(module.Heater, name="mat", gpio=str(gpio), sensor=str(sensor))
    gpio.write_text("1")
    with pytest.raises(DeviceError) as err:
        dev.configure()
    assert err.value.device == "mat"
    assert str(err.value) == f"device 'mat': cannot open the sensor {sensor}: No such file or directory"
    dev.safe()  # the relay was opened before the sensor failed: it is switched off
    dev.close()
    assert gpio.read_text() == "0"

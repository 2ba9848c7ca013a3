"""Documentation that matches the code: every station key and every hook is documented."""
from __future__ import annotations

import inspect
from pathlib import Path

from conftest import ROOT

from hilsplc import hookspecs
from hilsplc.plugins import load_registry
from hilsplc.station import OVERRUN_SCHEMA, REALTIME_SCHEMA, RECORD_SCHEMA, SCAN_SCHEMA, SECTIONS, STATION_SCHEMA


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
    from hilsplc.analysis.compare import compare, load_run
    from hilsplc.station import load_station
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

    from hilsplc import cli
    parser = cli.make_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    commands = list(sub.choices)
    assert {"run", "check", "plugins", "metrics", "experiment", "plot"} <= set(commands)
    readme = (ROOT / "README.md").read_text()
    layout = readme[readme.index("  cli.py "):]
    layout = layout[:layout.index("\n  errors.py ")]  # the cli.py entry of 'Layout', with its continuation
    block = readme[readme.index("## Commands"):readme.index("## Station files")]
    words = {"hilsplc/cli.py's docstring": (cli.__doc__ or "").split("\n\n")[0], "README 'Layout' (cli.py)": layout}
    for command in commands:
        for where, text in words.items():
            assert command in re.findall(r"[a-z]+", text), f"{where} does not name {command!r}"
        assert re.search(rf"^hilsplc (\[-v\] )?{command} ", block, re.M), f"README 'Commands' lacks 'hilsplc {command}'"
        assert f"- `{command}` " in block, f"README 'Commands' does not describe {command!r}"

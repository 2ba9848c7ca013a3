"""Documentation that matches the code: every station key and every hook is documented."""
from __future__ import annotations

import inspect

from conftest import ROOT
from hilsplc import hookspecs
from hilsplc.plugins import load_registry
from hilsplc.station import (OVERRUN_SCHEMA, REALTIME_SCHEMA, RECORD_SCHEMA, SCAN_SCHEMA, SECTIONS,
                             STATION_SCHEMA)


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


def test_every_builtin_type_is_documented():
    text = "\n".join(p.read_text() for p in sorted((ROOT / "docs").glob("*.md")))
    reg = load_registry()
    for info in list(reg.devices.values()) + list(reg.blocks.values()):
        assert f"`{info.name}`" in text, info.name
        assert info.summary, f"{info.name} has no docstring"

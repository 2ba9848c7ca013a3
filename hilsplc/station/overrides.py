"""``--set KEY=VALUE`` overrides of a station file, applied to its raw tree before validation."""
from __future__ import annotations

from typing import Any

from hilsplc.contract.params import did_you_mean
from hilsplc.contract.text import bad_char, shown
from hilsplc.errors import Location, StationError
from hilsplc.station.yamlsrc import MAX_BYTES, LocMap, loads

SECTIONS = ("station", "scan", "tasks", "devices", "blocks", "record", "log", "live")
"""The top-level sections of a station file."""


def apply_override(tree: LocMap, assignment: str) -> None:
    """Apply ``KEY=VALUE`` (dotted KEY, YAML VALUE) to the raw tree, in place.

    The value is YAML within the limits of a station file; errors are located as
    ``--set KEY=VALUE`` (shortened and escaped when long or unprintable)."""
    key, eq, text = assignment.partition("=")
    short = assignment if len(assignment) <= 100 else assignment[:80] + f"... ({len(assignment)} characters)"
    where = Location("--set " + (repr(short)[1:-1] if bad_char(short, key=True) else short))
    if not eq:
        raise StationError("expected KEY=VALUE (e.g. blocks.dynamics.d=0.992)", location=where)
    problem = bad_char(key, key=True)
    if problem or len(key) > 200:
        raise StationError(f"{problem or 'too long'} in the key {shown(key)}", location=where)
    path = [p for p in key.strip().split(".")]
    if not path or any(not p for p in path):
        raise StationError("empty key in dotted path", location=where, key=key)
    if len(text.encode("utf-8", "surrogatepass")) > MAX_BYTES:
        raise StationError(f"value too large: at most {MAX_BYTES} bytes", location=where, key=key)
    try:
        problem = bad_char(text)
        if problem:
            raise StationError(problem)
        value = loads(text, where.source) if text.strip() else text  # KEY= gives "", KEY=null gives null
    except StationError as exc:
        raise StationError(exc.message, location=where, key=key) from None
    if isinstance(value, LocMap) and not value and text.strip() != "{}":
        value = None  # YAML "~" and comments-only parse to an empty document
    node = tree
    for i, part in enumerate(path[:-1]):
        child = node.get(part)
        if child is None:
            if i == 0 and part not in SECTIONS:
                raise StationError(f"unknown section{did_you_mean(part, SECTIONS)} (sections: {', '.join(SECTIONS)})",
                                   location=where, key=key)
            child = LocMap(loc=where)
            node[part] = child
            node.key_loc[part] = where
            node.value_loc[part] = where
        if not isinstance(child, LocMap):
            raise StationError(f"{'.'.join(path[:i + 1])} is not a mapping", location=where, key=key)
        node = child
    last = path[-1]
    if len(path) == 1 and last not in SECTIONS:
        raise StationError(f"unknown section{did_you_mean(last, SECTIONS)}", location=where, key=key)
    _relocate(value, where)
    node[last] = value
    node.key_loc[last] = where
    node.value_loc[last] = where


def _relocate(value: Any, where: Location) -> None:
    if isinstance(value, LocMap):
        value.loc = where
        for k in value:
            value.key_loc[k] = where
            value.value_loc[k] = where
            _relocate(value[k], where)

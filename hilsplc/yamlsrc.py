"""YAML loading that remembers where every key and value came from.

``loads(text, source)`` returns plain Python data in which every mapping is a :class:`LocMap`
(a ``dict`` that also knows the location of itself, of each key and of each value)
and every sequence a :class:`LocList`. Duplicate keys are an error (PyYAML would
silently keep the last one). Locations are 1-based line and column.
"""
from __future__ import annotations

from typing import Any

import yaml

from .errors import Location, StationError


class LocMap(dict):
    """A mapping from a YAML file, with ``loc`` (of the mapping), ``key_loc`` and ``value_loc``."""

    loc: Location

    def __init__(self, *args: Any, loc: Location | None = None, **kw: Any):
        super().__init__(*args, **kw)
        self.loc = loc or Location("<unknown>")
        self.key_loc: dict[str, Location] = {}
        self.value_loc: dict[str, Location] = {}

    def where(self, key: str) -> Location:
        """Location of the value under ``key``, else of the key, else of the mapping."""
        return self.value_loc.get(key) or self.key_loc.get(key) or self.loc


class LocList(list):
    """A sequence from a YAML file, with ``loc`` and ``item_loc``."""

    def __init__(self, *args: Any, loc: Location | None = None):
        super().__init__(*args)
        self.loc = loc or Location("<unknown>")
        self.item_loc: list[Location] = []


def _loc(source: str, node: yaml.Node) -> Location:
    return Location(source, node.start_mark.line + 1, node.start_mark.column + 1)


def _build(node: yaml.Node, loader: yaml.SafeLoader, source: str) -> Any:
    if isinstance(node, yaml.MappingNode):
        own = sum(1 for k, _ in node.value if k.tag != "tag:yaml.org,2002:merge")
        loader.flatten_mapping(node)  # merged pairs (<<: *anchor) first, then the mapping's own
        n_merged = len(node.value) - own
        out = LocMap(loc=_loc(source, node))
        merged: set[str] = set()
        for i, (key_node, value_node) in enumerate(node.value):
            key = _build(key_node, loader, source)
            if not isinstance(key, str):
                key = str(key)
            if key in out and key not in merged:
                raise StationError(f"duplicate key (first at {out.key_loc[key]})",
                                   location=_loc(source, key_node), key=key)
            if i < n_merged:
                merged.add(key)
            else:
                merged.discard(key)  # an explicit key overrides a merged one
            out[key] = _build(value_node, loader, source)
            out.key_loc[key] = _loc(source, key_node)
            out.value_loc[key] = _loc(source, value_node)
        return out
    if isinstance(node, yaml.SequenceNode):
        seq = LocList(loc=_loc(source, node))
        for item in node.value:
            seq.append(_build(item, loader, source))
            seq.item_loc.append(_loc(source, item))
        return seq
    return loader.construct_object(node, deep=True)


def loads(text: str, source: str = "<string>") -> Any:
    """Parse YAML ``text``; ``source`` names it in every location and error."""
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return LocMap(loc=Location(source, 1, 1))
        return _build(node, loader, source)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        loc = Location(source, mark.line + 1, mark.column + 1) if mark else Location(source)
        raise StationError(f"invalid YAML: {exc.problem or exc.context}", location=loc) from None
    except yaml.YAMLError as exc:
        raise StationError(f"invalid YAML: {exc}", location=Location(source)) from None
    finally:
        loader.dispose()

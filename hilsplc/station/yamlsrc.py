"""YAML loading that remembers where every key and value came from, within bounds.

``loads(text, source)`` returns plain Python data in which every mapping is a :class:`LocMap`
(a ``dict`` that also knows the location of itself, of each key and of each value)
and every sequence a :class:`LocList`. Locations are 1-based line and column.
``decode(data, source)`` turns a station file's bytes into that text.

Every problem is a :class:`~hilsplc.errors.StationError` at ``source:line:col`` (or
``source`` when there is no position), never another exception, and the work is bounded
whatever the input (the limits are documented in ``docs/stations.md``):

* at most :data:`MAX_BYTES` of text, checked before anything is parsed;
* UTF-8 only (a UTF-8 byte-order mark is allowed; UTF-16 and UTF-32 are refused);
* no control characters other than tab, line feed and carriage return, no surrogates and
  no non-characters, in the text or produced by an escape (``"\\x07"``); keys allow none
  at all, and must be scalars;
* at most :data:`MAX_NODES` nodes written, counted as they are composed, and at most
  :data:`MAX_ALIAS_NODES` more as aliases expand while the data is built, so aliases that expand
  exponentially ("billion laughs") are refused, and a recursive alias too;
* events from libyaml's parser when PyYAML has it (the composing and its checks stay in Python);
* at most :data:`MAX_DEPTH` levels of nesting (before Python's recursion limit is near);
* only the tags ``!!null``, ``!!bool``, ``!!int``, ``!!float``, ``!!str``, ``!!map`` and
  ``!!seq``; a value its tag cannot construct (``!!int '1e3'``) is refused; integers are
  at most 64-bit; dates stay strings (no implicit timestamps);
* duplicate keys are refused (PyYAML would silently keep the last one); merge keys
  (``<<: *anchor``) give defaults that the mapping's own keys override.
"""
from __future__ import annotations

import codecs
from typing import Any

import yaml
from yaml.composer import Composer
from yaml.constructor import SafeConstructor
from yaml.resolver import Resolver

from hilsplc.contract.text import BAD_CHAR, bad_char, shown
from hilsplc.errors import Location, StationError

MAX_BYTES = 8 * 1024 * 1024
"""Largest station text (8 MiB, UTF-8 bytes): a generated station of 10,000 components takes about 1 MiB."""
MAX_NODES = 150_000
"""Most YAML nodes written in a station (scalars, mappings, sequences): 10,000 components of a dozen each (120,000)."""
MAX_ALIAS_NODES = 20_000
"""Most nodes that aliases may add as they expand (each use counts its whole subtree): alias bombs."""
MAX_DEPTH = 32
"""Deepest nesting of mappings and sequences (a station needs about 6)."""
MAX_KEY = 200
"""Longest key [characters]."""
MAX_INT = 2**63
"""Integers must lie strictly within +-2**63."""

_TAG = "tag:yaml.org,2002:"
_SCALAR_TAGS = {_TAG + t for t in ("null", "bool", "int", "float", "str")}
_COLLECTION_TAGS = {_TAG + "map", _TAG + "seq"}
_MERGE = _TAG + "merge"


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



def copy_tree(value: Any) -> Any:
    """A copy of a loaded tree whose mappings and lists are new (a ``--set`` may change them), sharing the
    scalars and locations (immutable): ``copy.deepcopy``'s result, 10x faster."""
    if isinstance(value, LocMap):
        out = LocMap(loc=value.loc)
        for k, v in value.items():
            out[k] = copy_tree(v)
        out.key_loc = dict(value.key_loc)
        out.value_loc = dict(value.value_loc)
        return out
    if isinstance(value, LocList):
        lst = LocList([copy_tree(v) for v in value], loc=value.loc)
        lst.item_loc = list(value.item_loc)
        return lst
    if isinstance(value, (dict, list)):  # not made by the loader, but copied all the same
        import copy
        return copy.deepcopy(value)
    return value


def _position(text: str, index: int) -> tuple[int, int]:
    line_start = text.rfind("\n", 0, index) + 1
    return text.count("\n", 0, index) + 1, index - line_start + 1


def decode(data: bytes, source: str) -> str:
    """The text of a station file's bytes: at most MAX_BYTES, UTF-8 (a leading UTF-8 BOM is kept).

    Raises StationError naming ``source`` (and the line and column of a byte that is not UTF-8)."""
    if len(data) > MAX_BYTES:
        raise StationError(f"file too large: a station file is at most {MAX_BYTES} bytes (8 MiB)",
                           location=Location(source))
    for bom, name in ((codecs.BOM_UTF32_LE, "UTF-32"), (codecs.BOM_UTF32_BE, "UTF-32"),
                      (codecs.BOM_UTF16_LE, "UTF-16"), (codecs.BOM_UTF16_BE, "UTF-16")):
        if data.startswith(bom):
            raise StationError(f"{name} text (byte-order mark {bom.hex(' ').upper()}): save the station file as UTF-8",
                               location=Location(source, 1, 1))
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        line_start = data.rfind(b"\n", 0, exc.start) + 1
        col = len(data[line_start:exc.start].decode("utf-8", "replace")) + 1
        raise StationError(f"not UTF-8 text: {exc.reason} (byte 0x{data[exc.start]:02X})",
                           location=Location(source, line, col)) from None


_Base: Any = yaml.SafeLoader
"""The loader's parser: libyaml's (PyYAML's C extension) when it is there, 6x faster; the composer stays Python's."""
try:
    from yaml._yaml import CParser as _CParser

    class _LibyamlBase(Composer, SafeConstructor, Resolver, _CParser):
        """The events from libyaml's parser; composing (with the checks below) and resolving in Python."""

        def __init__(self, text: str) -> None:
            _CParser.__init__(self, text)
            SafeConstructor.__init__(self)
            Resolver.__init__(self)
            Composer.__init__(self)

    _Base = _LibyamlBase
except ImportError:  # pragma: no cover - PyYAML built without libyaml
    pass


class _Loader(_Base):
    """PyYAML's safe loader, with depth and node counts while composing, and no implicit timestamps."""

    yaml_implicit_resolvers = {first: [r for r in resolvers if r[0] != _TAG + "timestamp"]
                               for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}

    def __init__(self, text: str, source: str):
        super().__init__(text)
        self.source = source
        self.depth = 0
        self.nodes = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        self.nodes += 1
        self.depth += 1
        try:
            if self.depth > MAX_DEPTH or self.nodes > MAX_NODES:
                mark: Any = self.peek_event().start_mark
                what = (f"nested more than {MAX_DEPTH} levels deep" if self.depth > MAX_DEPTH
                        else f"more than {MAX_NODES} YAML nodes")
                raise StationError(f"{what}: a station file is not this large",
                                   location=Location(self.source, mark.line + 1, mark.column + 1))
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1


class _Builder:
    """Builds LocMap/LocList data from composed nodes, counting nodes and depth as aliases expand."""

    def __init__(self, loader: _Loader, source: str):
        self.loader = loader
        self.source = source
        self.nodes = 0
        self.active: set[int] = set()

    def loc(self, node: yaml.Node) -> Location:
        return Location(self.source, node.start_mark.line + 1, node.start_mark.column + 1)

    def fail(self, node: yaml.Node, message: str, key: str | None = None) -> StationError:
        return StationError(message, location=self.loc(node), key=key)

    def count(self, node: yaml.Node, n: int = 1) -> None:
        self.nodes += n
        if self.nodes - self.loader.nodes > MAX_ALIAS_NODES:
            raise self.fail(node, f"aliases expand to more than {MAX_ALIAS_NODES} YAML nodes (each use counts "
                                  "everything it stands for): a station file is not this large")

    def build(self, node: yaml.Node, depth: int = 1) -> Any:
        self.count(node)
        if depth > MAX_DEPTH:
            raise self.fail(node, f"nested more than {MAX_DEPTH} levels deep (counting what aliases expand to)")
        if isinstance(node, yaml.ScalarNode):
            return self.scalar(node)
        if node.tag not in _COLLECTION_TAGS:
            raise self.fail(node, f"tag {self.tag(node)} is not allowed in a station file")
        if id(node) in self.active:
            raise self.fail(node, "recursive alias: this anchor is used inside itself")
        self.active.add(id(node))
        try:
            if isinstance(node, yaml.MappingNode):
                return self.mapping(node, depth)
            seq = LocList(loc=self.loc(node))
            for item in node.value:
                seq.append(self.build(item, depth + 1))
                seq.item_loc.append(self.loc(item))
            return seq
        finally:
            self.active.discard(id(node))

    @staticmethod
    def tag(node: yaml.Node) -> str:
        """``!!int`` for a standard tag, else the tag as written (escaped and shortened)."""
        return "!!" + node.tag[len(_TAG):] if node.tag.startswith(_TAG) else shown(node.tag, 40)[1:-1]

    def key(self, node: yaml.Node) -> str:
        if not isinstance(node, yaml.ScalarNode):
            raise self.fail(node, "a key must be a plain name, not a mapping or a list")
        self.count(node)
        if node.tag not in _SCALAR_TAGS:
            raise self.fail(node, f"tag {self.tag(node)} is not allowed in a station file")
        key = str(node.value)
        if len(key) > MAX_KEY:
            raise self.fail(node, f"key of {len(key)} characters: a key is at most {MAX_KEY}")
        problem = bad_char(key, key=True)
        if problem:
            raise self.fail(node, f"{problem} in a key: {shown(key)}")
        return key

    def mapping(self, node: yaml.MappingNode, depth: int) -> LocMap:
        out = LocMap(loc=self.loc(node))
        merged: set[str] = set()
        own = []
        for key_node, value_node in node.value:
            if key_node.tag == _MERGE:
                merged |= self.merge(out, value_node, depth)
            else:
                own.append((key_node, value_node))
        for key_node, value_node in own:
            key = self.key(key_node)
            if key in out and key not in merged:
                raise self.fail(key_node, f"duplicate key (first at {out.key_loc[key]})", key=key)
            merged.discard(key)  # an explicit key overrides a merged one
            out[key] = self.build(value_node, depth + 1)
            out.key_loc[key] = self.loc(key_node)
            out.value_loc[key] = self.loc(value_node)
        return out

    def merge(self, out: LocMap, value_node: yaml.Node, depth: int) -> set[str]:
        """Fill ``out`` from ``<<: *a`` or ``<<: [*a, *b]`` (earlier mappings win); return the keys set."""
        sources = value_node.value if isinstance(value_node, yaml.SequenceNode) else [value_node]
        if not all(isinstance(s, yaml.MappingNode) for s in sources):
            raise self.fail(value_node, "a merge key (<<) takes a mapping or a list of mappings")
        keys: set[str] = set()
        for src in reversed(sources):
            built = self.build(src, depth)
            self.count(src, len(built))
            for k, v in built.items():
                out[k] = v
                out.key_loc[k] = built.key_loc[k]
                out.value_loc[k] = built.value_loc[k]
                keys.add(k)
        return keys

    def scalar(self, node: yaml.ScalarNode) -> Any:
        tag = node.tag
        if tag not in _SCALAR_TAGS:
            raise self.fail(node, f"tag {self.tag(node)} is not allowed in a station file "
                                  "(allowed: !!str, !!int, !!float, !!bool, !!null, !!map, !!seq)")
        short = self.tag(node)
        if tag == _TAG + "int" and len(node.value) > 40:
            raise self.fail(node, f"integer of {len(node.value)} characters: integers are at most 64-bit")
        try:
            value = self.loader.yaml_constructors[tag](self.loader, node)
        except (ValueError, TypeError, AttributeError, IndexError, KeyError, yaml.YAMLError):
            raise self.fail(node, f"invalid {short} value {shown(node.value)}") from None
        if isinstance(value, int) and not isinstance(value, bool) and not -MAX_INT < value < MAX_INT:
            raise self.fail(node, f"integer {shown(node.value)} out of range: integers are at most 64-bit "
                                  "(write a float, e.g. 1e30)")
        if isinstance(value, str):
            problem = bad_char(value)
            if problem:
                raise self.fail(node, f"{problem}: {shown(value)}")
        return value


def check_text(text: str, source: str) -> None:
    """Refuse text over MAX_BYTES or with a character :func:`bad_char` refuses, at its line and column."""
    if len(text) > MAX_BYTES or len(text.encode("utf-8", "surrogatepass")) > MAX_BYTES:
        raise StationError(f"too large: a station text is at most {MAX_BYTES} bytes (8 MiB)",
                           location=Location(source))
    m = BAD_CHAR.search(text)
    if m:
        line, col = _position(text, m.start())
        hint = " (is this file UTF-16, or binary?)" if m.group() == "\x00" and m.start() < 2 else ""
        raise StationError(f"{bad_char(m.group())}{hint}", location=Location(source, line, col))


def loads(text: str, source: str = "<string>") -> Any:
    """Parse YAML ``text`` within the module's limits; ``source`` names it in every location and error."""
    check_text(text, source)
    loader = _Loader(text, source)
    try:
        node = loader.get_single_node()
        if node is None:
            return LocMap(loc=Location(source, 1, 1))
        return _Builder(loader, source).build(node)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        loc = Location(source, mark.line + 1, mark.column + 1) if mark else Location(source)
        problem = " ".join(str(exc.problem or exc.context).split())
        raise StationError(f"invalid YAML: {problem}", location=loc) from None
    except yaml.YAMLError as exc:
        raise StationError(f"invalid YAML: {' '.join(str(exc).split())}", location=Location(source)) from None
    finally:
        loader.dispose()

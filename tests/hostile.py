"""Malformed station files, made from the real ones in ``stations/``: for tests and fault injection.

:func:`malformed_stations` yields ``(name, bytes)``: every mutation of :data:`MUTATIONS` applied
to every station file given, then the :data:`WHOLE_FILES` that need no base. Each one must be
refused by ``hilsplc check`` (exit 2, one line ``hilsplc: error: FILE[:LINE:COL]: ...``), and
is named ``<station>/<mutation>``. :func:`mutate` gives the same mutations for one base, and
:data:`HOSTILE_VALUES` the YAML snippets a value can be replaced with.
"""
from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
STATIONS = sorted((ROOT / "stations").glob("*.yaml"))
MIB = 8 * 1024 * 1024  # hilsplc.station.yamlsrc.MAX_BYTES

_PERIOD = re.compile(rb"^(  period:)[^\n]*$", re.M)
_NAME = re.compile(rb"^(  name:)[^\n]*$", re.M)
_FIRST_BLOCK = re.compile(rb"^(blocks:[^\n]*\n(?:[ \t]*#[^\n]*\n)*  )(\w+)(:)", re.M)


def _billion_laughs(levels: int = 9, width: int = 9) -> bytes:
    lines = [b"lol0: &lol0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    for i in range(1, levels + 1):
        refs = b", ".join([b"*lol%d" % (i - 1)] * width)
        lines.append(b"lol%d: &lol%d [%s]" % (i, i, refs))
    return b"\n".join(lines) + b"\n"


HOSTILE_VALUES: dict[str, bytes] = {
    "bigint": b"9" * 5000,
    "bigint-4000": b"9" * 4000,
    "int-65-bit": b"36893488147419103232",
    "inf-literal": b"1e999",
    "inf": b".inf",
    "minus-inf": b"-.inf",
    "nan": b".nan",
    "tag-int-1e3": b"!!int '1e3'",
    "tag-float-abc": b"!!float abc",
    "tag-bool-maybe": b"!!bool maybe",
    "tag-python-object": b"!!python/object:os.system {}",
    "tag-python-name": b"!!python/name:os.system",
    "tag-unknown": b"!foo 1",
    "tag-binary-junk": b"!!binary '@@@ not base64'",
    "tag-timestamp-junk": b"!!timestamp 'junk'",
    "tag-set": b"!!set {a, b}",
    "tag-omap": b"!!omap [a: 1]",
    "recursive-alias": b"&r [*r]",
    "recursive-map-alias": b"&m {x: *m}",
    "recursive-merge": b"&g {<<: *g}",
    "undefined-alias": b"*nowhere",
    "deep-flow-seq": b"[" * 2000 + b"]" * 2000,
    "deep-flow-map": b"{a: " * 500 + b"1" + b"}" * 500,
    "unclosed-flow": b"[1, 2",
    "control-escape": b'"a\\x07b"',
    "nul-escape": b'"a\\0b"',
    "surrogate-escape": b'"\\ud800"',
    "escape-esc": b'"\\e[31mred"',
    "list": b"[1, 2, 3]",
    "mapping": b"{a: 1}",
    "null": b"null",
    "empty-string": b"''",
    "bool": b"true",
    "period-1us": b"1 us",
    "long-quantity": b"'" + b"1" * 200 + b" s'",
}
"""YAML values that are wrong wherever a number (``scan.period``) is expected."""


def _replace(pattern: re.Pattern[bytes], repl: bytes) -> Callable[[bytes], bytes]:
    def mutate(data: bytes) -> bytes:
        return pattern.sub(lambda m: m.group(1) + b" " + repl, data, count=1)
    return mutate


def _append(extra: bytes) -> Callable[[bytes], bytes]:
    return lambda data: data + b"\n" + extra


def _fsync_1ms(data: bytes) -> bytes:
    """``record.fsync_interval: 1 ms`` (under 10 ms), in the file's record section or a new one."""
    line = re.compile(rb"^record:[^\n]*\n", re.M)
    if line.search(data):
        return line.sub(b"record:\n  fsync_interval: 1 ms\n", data, count=1)
    return data + b"\nrecord: {fsync_interval: 1 ms}\n"


MUTATIONS: dict[str, Callable[[bytes], bytes]] = {
    **{f"period-{k}": _replace(_PERIOD, v) for k, v in HOSTILE_VALUES.items()},
    "name-nul-raw": _replace(_NAME, b"a\x00b"),
    "name-esc-raw": _replace(_NAME, b"a\x1b[2Jb"),
    "name-del-raw": _replace(_NAME, b"a\x7fb"),
    "name-c1-raw": _replace(_NAME, "a\x9bb".encode()),
    "name-not-utf8": _replace(_NAME, b"caf\xe9"),
    "name-truncated-utf8": _replace(_NAME, b"\xe2\x82"),
    "name-slash": _replace(_NAME, b"../../etc"),
    "name-control-escape": _replace(_NAME, b'"a\\x1bb"'),
    "name-list": _replace(_NAME, b"[a]"),
    "key-control": _replace(_NAME, b'x\n  "k\\x07ey": 1'),
    "key-mapping": _replace(_NAME, b"x\n  ? {a: 1}\n  : 1"),
    "key-long": _replace(_NAME, b"x\n  " + b"k" * 300 + b": 1"),
    "instance-name-space": lambda data: _FIRST_BLOCK.sub(rb"\1'bad name'\3", data, count=1),
    "instance-name-dot": lambda data: _FIRST_BLOCK.sub(rb"\1'a.b'\3", data, count=1),
    "instance-name-digit": lambda data: _FIRST_BLOCK.sub(rb"\g<1>1st\3", data, count=1),
    "instance-name-int": lambda data: _FIRST_BLOCK.sub(rb"\g<1>12\3", data, count=1),
    "instance-name-control": lambda data: _FIRST_BLOCK.sub(rb'\1"c\\x1b"\3', data, count=1),
    "tab-indent": _replace(_PERIOD, b"0.1\n\tclock: virtual"),
    "cpus-missing": _replace(_PERIOD, b"0.1 s\n  realtime: {cpus: [4095]}"),
    "cpus-empty": _replace(_PERIOD, b"0.1 s\n  realtime: {cpus: []}"),
    "cpus-float": _replace(_PERIOD, b"0.1 s\n  realtime: {cpus: [0.5]}"),
    "fsync-1ms": _fsync_1ms,
    "billion-laughs": _append(_billion_laughs()),
    "duplicate-section": _append(b"station: {name: again}\n"),
    "unknown-section": _append(b"stations: {}\n"),
    "utf16-bom": lambda data: data.decode("utf-8", "replace").encode("utf-16"),
    "utf16-le-no-bom": lambda data: data.decode("utf-8", "replace").encode("utf-16-le"),
    "utf32-bom": lambda data: data.decode("utf-8", "replace").encode("utf-32"),
    "latin1-byte-in-comment": lambda data: b"# \xff\xfe caf\xe9\n" + data,
    "over-8-mib": lambda data: data + b"#" * (MIB + 1),
    "nul-at-end": lambda data: data + b"\x00",
}
"""Mutations of a station file's bytes; each makes any shipped station invalid."""

WHOLE_FILES: dict[str, bytes] = {
    "empty": b"",
    "only-comment": b"# nothing\n",
    "only-bom": b"\xef\xbb\xbf",
    "list": b"- station\n- scan\n",
    "scalar": b"hello\n",
    "number": b"42\n",
    "null": b"~\n",
    "binary-junk": bytes(range(256)) * 4,
    "deep-block-mapping": b"".join(b" " * i + b"k%d:\n" % i for i in range(300)) + b" " * 300 + b"x: 1\n",
    "deep-block-sequence": b"".join(b" " * i + b"- \n" for i in range(300)) + b" " * 300 + b"- 1\n",
    "billion-laughs-only": _billion_laughs(),
    "merge-bomb": b"a: &a {x: 1, y: 2}\n" + b"".join(
        b"b%d: &b%d {<<: [%s]}\n" % (i, i, b", ".join([b"*a" if i == 0 else b"*b%d" % (i - 1)] * 9)) for i in range(9)),
    "many-nodes": b"station: {name: x, description: [" + b"1, " * 160_000 + b"1]}\n",
    "two-documents": b"station: {name: x}\n---\nscan: {period: 1}\n",
}
"""Files that are malformed whatever the base."""


def mutate(base: bytes) -> Iterator[tuple[str, bytes]]:
    """Every mutation of :data:`MUTATIONS` applied to ``base``, as ``(mutation, bytes)``."""
    for name, fn in MUTATIONS.items():
        out = fn(base)
        assert out != base, f"mutation {name} changed nothing"
        yield name, out


def malformed_stations(stations: Iterable[Path] = STATIONS) -> Iterator[tuple[str, bytes]]:
    """``(name, bytes)`` of malformed station files: every mutation of every station, then WHOLE_FILES."""
    for path in stations:
        for name, data in mutate(path.read_bytes()):
            yield f"{path.stem}/{name}", data
    for name, data in WHOLE_FILES.items():
        yield name, data

"""The register map of a ``modbus.device``: its ``inputs``, ``outputs`` and ``status`` resolved once, at build time.

:func:`plan` checks every entry and raises a :class:`~hilsplc.StationError` keyed
``devices.<name>.<inputs|outputs|status>.<port>`` (so ``hilsplc check`` points at it):

* ``table`` is ``coil``, ``discrete``, ``input`` or ``holding``; an output on a read-only table
  (``input``, ``discrete``) is refused;
* ``type`` is ``bool`` (the bit tables, and only them), ``int16``, ``uint16``, ``int32``, ``uint32``,
  ``float32`` or ``float64`` (the register tables; default ``uint16``); ``byte_order`` (within a
  register) and ``word_order`` (of a value spanning several registers) are ``big`` (default, the
  Modbus order) or ``little``;
* ``address`` is 0..65535 and the value fits below 65536; no two entries of a device overlap in
  one table (inputs, outputs and status together);
* the port's value is ``raw * scale + offset`` in ``unit`` (a unit hilsplc knows; default ``1``);
  outputs take ``min``/``max`` (in the port unit; default the raw type's range) and ``safe``
  (default 0, which must lie within min/max).

:func:`read_blocks` merges the readable entries (inputs and status) into as few requests as the
map allows: contiguous ranges of one table, each at most :data:`MAX_REGISTERS` registers or
:data:`MAX_BITS` bits. :func:`write_blocks` does the same for the outputs (FC 15/16 limits).
Nothing here touches a link. Encoding and decoding (:func:`decode`, :func:`encode`) are pure.
"""
from __future__ import annotations

import math
import struct
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from hilsplc import StationError, UnitError, units

TABLES = ("coil", "discrete", "input", "holding")
READ_ONLY = ("discrete", "input")
BIT_TABLES = ("coil", "discrete")
READ_FC = {"coil": 1, "discrete": 2, "holding": 3, "input": 4}
"""The function code that reads each table."""
TYPES: dict[str, tuple[int, str]] = {"bool": (1, ""), "int16": (1, "h"), "uint16": (1, "H"), "int32": (2, "i"),
                                     "uint32": (2, "I"), "float32": (2, "f"), "float64": (4, "d")}
"""type -> (registers it spans (bits for bool), struct format of its big-endian bytes)."""
MAX_REGISTERS = 125
"""Registers per read request (FC 3/4)."""
MAX_BITS = 2000
"""Bits per read request (FC 1/2)."""
MAX_WRITE_REGISTERS = 123
"""Registers per write request (FC 16)."""
MAX_WRITE_BITS = 1968
"""Coils per write request (FC 15)."""
ENTRY_KEYS = frozenset({"table", "address", "type", "byte_order", "word_order", "scale", "offset", "unit",
                        "min", "max", "safe"})
STATUS_KEYS = frozenset({"table", "address", "type", "byte_order", "word_order", "fault_mask", "stale_mask"})


@dataclass(frozen=True)
class Field:
    """One entry of the map: a port (or the status word) and where it lives."""

    port: str
    table: str
    address: int
    type: str
    byte_order: str
    word_order: str
    scale: float
    offset: float
    unit: str
    lo: float = -math.inf
    hi: float = math.inf
    safe: float = 0.0

    @property
    def span(self) -> int:
        return TYPES[self.type][0]

    @property
    def where(self) -> str:
        """``input register 0`` / ``holding registers 100..101`` / ``coil 5``, for messages."""
        n = self.span
        kind = self.table if self.table in BIT_TABLES else f"{self.table} register"
        return f"{kind}{'s' if n > 1 else ''} {self.address}" + (f"..{self.address + n - 1}" if n > 1 else "")


@dataclass(frozen=True)
class Block:
    """One request: ``count`` registers (or bits) of ``table`` from ``start``, and the fields in it."""

    table: str
    start: int
    count: int
    fields: tuple[Field, ...]

    @property
    def where(self) -> str:
        kind = "coils" if self.table == "coil" else "discrete inputs" if self.table == "discrete" else \
            f"{self.table} registers"
        return f"{kind} {self.start}..{self.start + self.count - 1}"


@dataclass(frozen=True)
class Status:
    """The device's status word: bits that mean FAULT, bits that mean STALE."""

    field: Field
    fault_mask: int
    stale_mask: int


@dataclass(frozen=True)
class Plan:
    """A device's resolved map: ports by name, the status word, and the read and write requests."""

    inputs: tuple[Field, ...]
    outputs: tuple[Field, ...]
    status: Status | None
    reads: tuple[Block, ...]
    writes: tuple[Block, ...]


def _num(value: Any, key: str, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise StationError(f"{what} must be a finite number, got {value!r}", key=key)
    return float(value)


def _int(value: Any, key: str, what: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise StationError(f"{what} must be an integer {lo}..{hi}, got {value!r}", key=key)
    return value


def _choice(value: Any, key: str, what: str, choices: Sequence[str]) -> str:
    if value not in choices:
        raise StationError(f"{what} {value!r} is not one of {', '.join(choices)}", key=key)
    return str(value)


def raw_range(type_: str) -> tuple[float, float]:
    """The raw values a type holds."""
    if type_ == "bool":
        return 0.0, 1.0
    if type_.startswith("float"):
        return -math.inf, math.inf
    bits = 16 * TYPES[type_][0]
    return (-(2.0 ** (bits - 1)), 2.0 ** (bits - 1) - 1) if type_.startswith("int") else (0.0, 2.0 ** bits - 1)


def _check_keys(spec: Any, known: Collection[str], shape: str, key: str) -> None:
    """StationError at ``key`` unless ``spec`` is a mapping of ``known`` keys only (``shape``: what is expected)."""
    if not isinstance(spec, Mapping):
        raise StationError(f"expected a mapping {shape}, got {spec!r}", key=key)
    unknown = set(spec) - set(known)
    if unknown:
        raise StationError(f"unknown key(s) {', '.join(sorted(map(str, unknown)))} (known: "
                           f"{', '.join(sorted(known))})", key=key)


def _field(port: str, spec: Any, key: str, *, output: bool) -> Field:
    _check_keys(spec, ENTRY_KEYS, "{table: ..., address: ..., type: ...}", key)
    if "table" not in spec or "address" not in spec:
        raise StationError("needs table and address", key=key)
    table = _choice(spec["table"], f"{key}.table", "table", TABLES)
    if output and table in READ_ONLY:
        raise StationError(f"output {port!r} is on the read-only {table} table (outputs go to coil or holding)",
                           key=f"{key}.table")
    address = _int(spec["address"], f"{key}.address", "address", 0, 65535)
    type_ = _choice(spec.get("type", "bool" if table in BIT_TABLES else "uint16"), f"{key}.type", "type",
                    tuple(TYPES))
    if (type_ == "bool") != (table in BIT_TABLES):
        raise StationError(f"type {type_} does not fit the {table} table (bool on coil and discrete only, "
                           "numbers on input and holding registers)", key=f"{key}.type")
    if address + TYPES[type_][0] > 65536:
        raise StationError(f"a {type_} at address {address} runs past 65535", key=f"{key}.address")
    byte_order = _choice(spec.get("byte_order", "big"), f"{key}.byte_order", "byte_order", ("big", "little"))
    word_order = _choice(spec.get("word_order", "big"), f"{key}.word_order", "word_order", ("big", "little"))
    scale = _num(spec.get("scale", 1.0), f"{key}.scale", "scale")
    if scale == 0.0:
        raise StationError("scale must not be 0", key=f"{key}.scale")
    offset = _num(spec.get("offset", 0.0), f"{key}.offset", "offset")
    unit = str(spec.get("unit", "1"))
    if not units.is_known(unit):
        raise StationError(f"unit {unit!r} is not a unit hilsplc knows (hilsplc.contract.units)", key=f"{key}.unit")
    if not output:
        for k in ("min", "max", "safe"):
            if k in spec:
                raise StationError(f"{k} applies to outputs only", key=f"{key}.{k}")
        return Field(port, table, address, type_, byte_order, word_order, scale, offset, unit)
    r_lo, r_hi = raw_range(type_)
    lo, hi = sorted((r_lo * scale + offset, r_hi * scale + offset))
    vals = {}
    for k, default in (("min", lo), ("max", hi), ("safe", 0.0)):
        try:
            vals[k] = units.value_in(spec[k], unit) if k in spec else default
        except UnitError as exc:
            raise StationError(f"{k}: {exc}", key=f"{key}.{k}") from None
    if not lo <= vals["min"] <= vals["max"] <= hi:
        raise StationError(f"min {vals['min']:g} / max {vals['max']:g} must be ordered and within what a {type_} "
                           f"holds at this scale and offset ({lo:g}..{hi:g} {unit})", key=f"{key}.min")
    if not vals["min"] <= vals["safe"] <= vals["max"]:
        raise StationError(f"safe {vals['safe']:g} is outside min..max ({vals['min']:g}..{vals['max']:g} {unit})",
                           key=f"{key}.safe")
    return Field(port, table, address, type_, byte_order, word_order, scale, offset, unit, vals["min"],
                 vals["max"], vals["safe"])


def _status(spec: Any, key: str) -> Status:
    _check_keys(spec, STATUS_KEYS, "{table, address, fault_mask, stale_mask}", key)
    f = _field("status", {k: v for k, v in spec.items() if k not in ("fault_mask", "stale_mask")}, key,
               output=False)
    if f.type.startswith("float"):
        raise StationError("the status word must be an integer type (or bool)", key=f"{key}.type")
    bits = 1 if f.type == "bool" else 16 * f.span
    masks = [_int(spec.get(k, 0), f"{key}.{k}", k, 0, 2 ** bits - 1) for k in ("fault_mask", "stale_mask")]
    if not any(masks):
        raise StationError("a status word needs a fault_mask or a stale_mask", key=key)
    return Status(f, masks[0], masks[1])


def plan(params: Mapping[str, Any], prefix: str) -> Plan:
    """Resolve a ``modbus.device``'s validated ``params`` (see the module docstring)."""
    fields: dict[str, list[Field]] = {"inputs": [], "outputs": []}
    for kind in ("inputs", "outputs"):
        entries = params[kind]
        for port, spec in entries.items():
            if not isinstance(port, str) or not port.isidentifier():
                raise StationError(f"port {port!r} is not a signal name", key=f"{prefix}.{kind}")
            fields[kind].append(_field(port, spec, f"{prefix}.{kind}.{port}", output=kind == "outputs"))
    both = {f.port for f in fields["inputs"]} & {f.port for f in fields["outputs"]}
    if both:
        raise StationError(f"port {sorted(both)[0]!r} is both an input and an output", key=f"{prefix}.outputs")
    status = None if params["status"] is None else _status(params["status"], f"{prefix}.status")
    if not fields["inputs"] and not fields["outputs"]:
        raise StationError("the device has neither inputs nor outputs", key=f"{prefix}.inputs")
    every = [(k, f) for k in ("inputs", "outputs") for f in fields[k]]
    if status is not None:
        every.append(("status", status.field))
    _no_overlap(every, prefix)
    readable = fields["inputs"] + ([status.field] if status is not None else [])
    return Plan(tuple(fields["inputs"]), tuple(fields["outputs"]), status,
                read_blocks(readable), write_blocks(fields["outputs"]))


def _no_overlap(every: list[tuple[str, Field]], prefix: str) -> None:
    taken: dict[tuple[str, int], tuple[str, Field]] = {}
    for kind, f in every:
        for a in range(f.address, f.address + f.span):
            other = taken.get((f.table, a))
            if other is not None:
                okind, of = other
                name = "status" if kind == "status" else f"{kind}.{f.port}"
                oname = "status" if okind == "status" else f"{okind}.{of.port}"
                raise StationError(f"{name} ({f.where}) overlaps {oname} ({of.where})",
                                   key=f"{prefix}.{name}.address" if kind != "status" else f"{prefix}.status")
            taken[(f.table, a)] = (kind, f)


def _merge(entries: Sequence[Field], max_regs: int, max_bits: int) -> tuple[Block, ...]:
    out: list[Block] = []
    for table in TABLES:
        limit = max_bits if table in BIT_TABLES else max_regs
        group = sorted((f for f in entries if f.table == table), key=lambda f: f.address)
        start, end = -1, -1
        members: list[Field] = []
        for f in group:
            if members and f.address == end and f.address + f.span - start <= limit:
                members.append(f)
                end = f.address + f.span
                continue
            if members:
                out.append(Block(table, start, end - start, tuple(members)))
            start, end, members = f.address, f.address + f.span, [f]
        if members:
            out.append(Block(table, start, end - start, tuple(members)))
    return tuple(out)


def read_blocks(entries: Sequence[Field]) -> tuple[Block, ...]:
    """The fewest read requests covering ``entries``: contiguous runs of one table within the read limits."""
    return _merge(entries, MAX_REGISTERS, MAX_BITS)


def write_blocks(entries: Sequence[Field]) -> tuple[Block, ...]:
    """The fewest write requests covering ``entries`` (FC 15/16 limits)."""
    return _merge(entries, MAX_WRITE_REGISTERS, MAX_WRITE_BITS)


def decode_raw(f: Field, words: Sequence[int], at: int) -> float:
    """The raw value of ``f`` from registers (or bits) ``words`` starting at index ``at``."""
    if f.type == "bool":
        return 1.0 if words[at] else 0.0
    n, fmt = TYPES[f.type]
    regs = words[at:at + n]
    if f.word_order == "little":
        regs = regs[::-1]
    data = b"".join(int(w).to_bytes(2, "big" if f.byte_order == "big" else "little") for w in regs)
    return float(struct.unpack(">" + fmt, data)[0])


def decode(f: Field, words: Sequence[int], at: int) -> float:
    """The port value of ``f``: ``raw * scale + offset``."""
    return decode_raw(f, words, at) * f.scale + f.offset


def encode(f: Field, value: float) -> list[int]:
    """The registers (or the one bit) holding port value ``value`` of ``f`` (rounded for integers, clipped into
    the raw type's range)."""
    raw = (value - f.offset) / f.scale
    if f.type == "bool":
        return [1 if raw >= 0.5 else 0]
    n, fmt = TYPES[f.type]
    if not f.type.startswith("float"):
        lo, hi = raw_range(f.type)
        raw = int(min(max(round(raw), lo), hi))
    data = struct.pack(">" + fmt, raw)
    regs = [int.from_bytes(data[2 * k:2 * k + 2], "big" if f.byte_order == "big" else "little") for k in range(n)]
    return regs[::-1] if f.word_order == "little" else regs

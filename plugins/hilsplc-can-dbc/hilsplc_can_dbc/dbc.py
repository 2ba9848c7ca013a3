"""The plan of a ``dbc.device``: its DBC file and parameters resolved into ports, once, at build time.

:func:`plan` reads the DBC (``cantools``) and checks every parameter against it, raising a
:class:`~hilsplc.StationError` (so ``hilsplc check`` catches it) that names the DBC file, the
message and the signal:

* every ``inputs``/``outputs`` entry is ``MESSAGE.SIGNAL`` of a message in the file;
* a port's unit is the DBC signal's unit (an empty DBC unit is ``"1"``), which must be a unit
  hilsplc knows (:mod:`hilsplc.contract.units`), else a StationError naming the unit and the
  ``DBC_FILE:LINE:COL`` of its string in the signal's ``SG_`` line; ``units: {port: unit}`` gives the
  port another unit of the same dimension (a DBC ``deg/s`` signal as a ``rad/s`` port, a ``degC`` one
  as ``K``), converted by a factor and an offset resolved here, once; for a signal whose DBC unit is
  unknown or empty it names the unit of the DBC's values instead (``"Bar"`` as ``bar``, ``""`` as
  ``V``: no conversion);
* a received message needs a ``max_age``: the parameter, else 3 x the DBC cycle time;
* outputs are signals of plain (not multiplexed) messages; the other signals of a transmitted
  message take ``defaults`` (in the DBC's units), else the DBC's initial value, else 0; with
  ``send: cycle_time`` a transmitted message needs a DBC cycle time;
* ``safe_values`` (port units) default to the DBC initial value of the signal, else 0, and are
  clamped into the signal's DBC range.

Nothing here touches a bus. Values in a :class:`Plan` are in the DBC's units unless named ``port``.
"""
from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cantools
from cantools.database.can import Database, Message, Signal

from hilsplc import StationError, UnitError, units


@dataclass(frozen=True)
class Port:
    """One port of the device and the DBC signal behind it."""

    port: str
    message: Message
    signal: Signal
    unit: str
    """The port's unit (the DBC's, or the ``units`` override)."""
    to_port: float
    """Factor from the DBC unit to the port unit: port value = DBC value * to_port + port_offset."""
    lo: float
    hi: float
    """The signal's DBC range (DBC unit; +-inf when the DBC gives none)."""
    port_offset: float = 0.0
    """Offset of the port value (not 0 only between offset units: a DBC ``degC`` signal as a ``K`` port)."""

    def to_dbc(self, value: float) -> float:
        """A value in the port's unit, in the DBC's."""
        return (value - self.port_offset) / self.to_port

    @property
    def where(self) -> str:
        return f"{self.message.name}.{self.signal.name}"


@dataclass(frozen=True)
class RxMessage:
    """A received message and the input ports it feeds."""

    message: Message
    inputs: tuple[Port, ...]
    max_age: float
    """Age [s] after which its ports are STALE."""


@dataclass(frozen=True)
class TxMessage:
    """A transmitted message: the output ports in it and the values of its other signals."""

    message: Message
    outputs: tuple[Port, ...]
    defaults: Mapping[str, float]
    """Every signal of the message that is not an output -> its value (DBC unit)."""
    safe: Mapping[str, float]
    """Each output signal -> its safe value (DBC unit, inside its range)."""
    every: int
    """Send every ``every`` scans (1 with ``send: every_scan``)."""


@dataclass(frozen=True)
class Plan:
    """A device's DBC file, its received and transmitted messages, and its ports by name."""

    path: Path
    db: Database
    rx: tuple[RxMessage, ...]
    tx: tuple[TxMessage, ...]
    inputs: Mapping[str, Port] = field(default_factory=dict)
    outputs: Mapping[str, Port] = field(default_factory=dict)


def load(path: Path, key: str) -> Database:
    """The DBC database at ``path``; a StationError naming the file when it cannot be read."""
    try:
        db = cantools.database.load_file(str(path), database_format="dbc", strict=True)
    except FileNotFoundError:
        raise StationError(f"DBC file {path} not found", key=key) from None
    except Exception as exc:  # cantools raises many kinds for a bad file (ParseError, ValueError, UnicodeError ...)
        raise StationError(f"DBC file {path} cannot be read: {type(exc).__name__}: {exc}", key=key) from None
    if not isinstance(db, Database):
        raise StationError(f"DBC file {path} is not a CAN database", key=key)
    return db


def dbc_unit(signal: Signal) -> str:
    return signal.unit or "1"


DBC_ENCODING = "cp1252"
"""The encoding cantools reads a DBC file in (its default), so a unit string here is cantools' ``Signal.unit``."""
_BO = re.compile(r"[ \t]*BO_[ \t]+(\d+)[ \t]+[^\s:]+[ \t]*:")
_SG = re.compile(r'([ \t]*SG_[ \t]+([^\s:]+)[^:"\n]*:[^"\n]*)"')
_LONG = re.compile(r'BA_[ \t]+"SystemSignalLongSymbol"[ \t]+SG_[ \t]+(\d+)[ \t]+(\S+)[ \t]+"([^"]*)"')


def unit_location(path: Path, message: Message, signal: str) -> str:
    """``PATH:LINE:COL`` of the unit string (its opening quote) in the ``SG_`` line of ``signal`` (its name, or
    its long name of ``SystemSignalLongSymbol``) under the ``BO_`` of ``message`` (by its id) in the DBC file;
    ``PATH`` alone when it is not found there (a signal written over several lines)."""
    try:
        text = path.read_text(encoding=DBC_ENCODING, errors="replace")
    except OSError:
        return str(path)
    ext = 0x80000000 if message.is_extended_frame else 0
    longs = {(int(i), short): long for i, short, long in _LONG.findall(text)}
    current = None
    for number, line in enumerate(text.split("\n"), 1):
        if (bo := _BO.match(line)) is not None:
            current = int(bo.group(1))
        elif (sg := _SG.match(line)) is not None:
            if current is not None and current & 0x7FFFFFFF == message.frame_id and current & 0x80000000 == ext \
                    and signal in (sg.group(2), longs.get((current, sg.group(2)))):
                return f"{path}:{number}:{len(sg.group(1)) + 1}"
        elif line.strip():
            current = None  # the message's signals end at the next statement
    return str(path)


def port_unit(path: Path, message: Message, signal: Signal, port: str, wanted: str | None,
              key: str, units_key: str) -> tuple[str, float, float]:
    """The port's unit and ``(scale, offset)`` from the DBC's (see the module docstring). A StationError for an
    unknown DBC unit without an override, an unknown override, or one of another dimension."""
    raw = signal.unit or ""
    if wanted is not None and not units.is_known(wanted):
        raise StationError(f"{port}: {units.unknown(wanted)}", key=units_key)
    if not raw or not units.is_known(raw):
        if wanted is not None:
            return wanted, 1.0, 0.0   # the override names the unit of the DBC's values: nothing to convert
        if not raw:
            return "1", 1.0, 0.0
        where = unit_location(path, message, signal.name)
        raise StationError(f"{port}: DBC file {where}: message {message.name} signal {signal.name} has unit "
                           f"{raw!r}, which hilsplc cannot convert: {units.unknown(raw)}; give the port its unit "
                           f"with units: {{{port}: UNIT}}", key=key)
    if wanted is None or wanted == raw:
        return raw, 1.0, 0.0
    try:
        scale, offset = units.linear(raw, wanted)
    except UnitError as exc:
        where = unit_location(path, message, signal.name)
        raise StationError(f"{port}: DBC file {where}: message {message.name} signal {signal.name}: {exc}",
                           key=units_key) from None
    return wanted, scale, offset


def _range(signal: Signal) -> tuple[float, float]:
    lo = -math.inf if signal.minimum is None else float(signal.minimum)
    hi = math.inf if signal.maximum is None else float(signal.maximum)
    return lo, hi


def _initial(signal: Signal) -> float:
    init = signal.initial
    return float(init) if isinstance(init, int | float) else 0.0


def _port(path: Path, db: Database, port: str, ref: str, wanted: str | None, key: str, units_key: str) -> Port:
    msg_name, dot, sig_name = ref.partition(".")
    if not dot or not msg_name or not sig_name:
        raise StationError(f"{port}: {ref!r} is not MESSAGE.SIGNAL", key=key)
    try:
        message = db.get_message_by_name(msg_name)
    except KeyError:
        names = ", ".join(m.name for m in db.messages)
        raise StationError(f"{port}: DBC file {path} has no message {msg_name!r} (messages: {names})",
                           key=key) from None
    try:
        signal = message.get_signal_by_name(sig_name)
    except KeyError:
        names = ", ".join(s.name for s in message.signals)
        raise StationError(f"{port}: DBC file {path}: message {msg_name} has no signal {sig_name!r} "
                           f"(signals: {names})", key=key) from None
    unit, scale, offset = port_unit(path, message, signal, port, wanted, key, units_key)
    lo, hi = _range(signal)
    return Port(port, message, signal, unit, scale, lo, hi, offset)


def plan(params: Mapping[str, Any], station_dir: Path, period: float, prefix: str) -> Plan:
    """Resolve a ``dbc.device``'s validated ``params`` against its DBC file (see the module docstring)."""
    path = Path(params["dbc"])
    if not path.is_absolute():
        path = station_dir / path
    db = load(path, f"{prefix}.dbc")
    wanted: Mapping[str, str] = params["units"]
    inputs = {p: _port(path, db, p, str(ref), wanted.get(p), f"{prefix}.inputs", f"{prefix}.units")
              for p, ref in params["inputs"].items()}
    outputs = {p: _port(path, db, p, str(ref), wanted.get(p), f"{prefix}.outputs", f"{prefix}.units")
               for p, ref in params["outputs"].items()}
    if not inputs and not outputs:
        raise StationError("the device has neither inputs nor outputs", key=f"{prefix}.inputs")
    for p in set(inputs) & set(outputs):
        raise StationError(f"port {p!r} is both an input and an output", key=f"{prefix}.outputs")
    for name in wanted:
        if name not in inputs and name not in outputs:
            raise StationError(f"units: {name!r} is neither an input nor an output port", key=f"{prefix}.units")
    return Plan(path, db, _rx(path, inputs, params, prefix), _tx(path, outputs, params, period, prefix),
                inputs, outputs)


def _rx(path: Path, inputs: Mapping[str, Port], params: Mapping[str, Any], prefix: str) -> tuple[RxMessage, ...]:
    by_msg: dict[str, list[Port]] = {}
    for p in inputs.values():
        by_msg.setdefault(p.message.name, []).append(p)
    out = []
    for ports in by_msg.values():
        message = ports[0].message
        max_age = params["max_age"]
        if max_age is None:
            if not message.cycle_time:
                raise StationError(f"DBC file {path}: message {message.name} (0x{message.frame_id:X}) has no cycle "
                                   f"time (GenMsgCycleTime): give max_age", key=f"{prefix}.max_age")
            max_age = 3 * message.cycle_time / 1000.0
        out.append(RxMessage(message, tuple(ports), float(max_age)))
    return tuple(out)


def _tx(path: Path, outputs: Mapping[str, Port], params: Mapping[str, Any], period: float,
        prefix: str) -> tuple[TxMessage, ...]:
    defaults: Mapping[str, Any] = params["defaults"]
    safe_values: Mapping[str, Any] = params["safe_values"]
    for name in safe_values:
        if name not in outputs:
            raise StationError(f"safe_values: {name!r} is not an output port", key=f"{prefix}.safe_values")
    by_msg: dict[str, list[Port]] = {}
    for p in outputs.values():
        if p.message.is_multiplexed():
            raise StationError(f"{p.port}: DBC file {path}: message {p.message.name} is multiplexed: outputs into "
                               f"multiplexed messages are not supported", key=f"{prefix}.outputs")
        by_msg.setdefault(p.message.name, []).append(p)
    for ref in defaults:
        msg_name, _, sig_name = str(ref).partition(".")
        if msg_name not in by_msg or sig_name not in {s.name for s in by_msg[msg_name][0].message.signals}:
            raise StationError(f"defaults: {ref!r} is not MESSAGE.SIGNAL of a transmitted message of {path}",
                               key=f"{prefix}.defaults")
    out = []
    for name, ports in by_msg.items():
        message = ports[0].message
        taken = {p.signal.name for p in ports}
        values: dict[str, float] = {}
        for s in message.signals:
            if s.name in taken:
                continue
            v = defaults.get(f"{name}.{s.name}")
            try:
                values[s.name] = _initial(s) if v is None else units.value_in(v, dbc_unit(s))
            except UnitError as exc:
                raise StationError(f"defaults: {name}.{s.name}: {exc}", key=f"{prefix}.defaults") from None
        safe: dict[str, float] = {}
        for p in ports:
            v = safe_values.get(p.port)
            try:
                value = _initial(p.signal) if v is None else p.to_dbc(units.value_in(v, p.unit))
            except UnitError as exc:
                raise StationError(f"safe_values: {p.port}: {exc}", key=f"{prefix}.safe_values") from None
            safe[p.signal.name] = min(max(value, p.lo), p.hi)
        every = 1
        if params["send"] == "cycle_time":
            if not message.cycle_time:
                raise StationError(f"DBC file {path}: message {name} (0x{message.frame_id:X}) has no cycle time "
                                   f"(GenMsgCycleTime): use send: every_scan", key=f"{prefix}.send")
            every = max(1, round(message.cycle_time / 1000.0 / period))
        try:
            message.encode({**values, **safe}, scaling=True, strict=True)
        except Exception as exc:  # cantools: EncodeError, ValueError, KeyError for a value it cannot encode
            raise StationError(f"DBC file {path}: message {name} cannot be encoded with these defaults and safe "
                               f"values: {type(exc).__name__}: {exc}", key=f"{prefix}.defaults") from None
        out.append(TxMessage(message, tuple(ports), values, safe, every))
    return tuple(out)

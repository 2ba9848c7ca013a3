"""Units of the domain, and quantities written with them in station files, DBC files and data sheets.

The contract:

* A unit is a plain, case-sensitive string (``mV`` is not ``MV``, ``Pa`` not ``PA``), one of the
  table below; several spellings of one unit are aliases (``N*m``, ``N m``, ``Nm``, ``N·m``).
  Anything else is refused with a :class:`~hilsplc.errors.UnitError` reading
  ``unknown unit 'xyz' (known units: ...)``; callers add where the string came from (the
  station key and its file:line:col, the DBC file:line:col of a signal's unit).
* Each unit has a dimension and is an affine map to the SI unit of that dimension:
  ``SI value = value * factor + offset``. Only temperatures have an offset (``degC``: +273.15 K,
  ``degF``): these are the *offset units*, converted with the offset, never by a factor alone.
* ``"1"`` and ``"-"`` are dimensionless; ``%`` is a dimensionless fraction of 100 (``"50 %"`` in
  ``1`` is 0.5). An empty unit is not a unit here (the DBC plugin reads an empty DBC unit as ``1``).
* Only units of one dimension convert: :func:`convert` a value (with the offset), :func:`linear`
  the ``(scale, offset)`` pair resolved once for a per-scan path (``to = from * scale + offset``),
  :func:`factor` the scale for code that can only multiply (an offset unit is refused there).
* :func:`value_in` is the one parser of "a number or a quantity" (``"100 ms"``, ``"10 deg/s"``,
  ``"25 degC"``): every parameter, block and device that reads one calls it and adds its own key
  to the UnitError it raises.
* Signals of the process image carry one of these strings and are compared by string (``"m/s"``
  and ``"mm/s"`` are different signal units).

========================  ==========================================================================
dimension                 units (the SI unit first; factor to it)
========================  ==========================================================================
1 (dimensionless)         ``1``, ``-``, ``%`` (0.01)
time                      ``s``, ``ms``, ``us``, ``min``, ``h``
frequency / rate          ``Hz``, ``kHz`` / ``1/s``
length                    ``m``, ``km``, ``cm``, ``mm``, ``um``
velocity                  ``m/s``, ``mm/s``, ``cm/s``, ``km/h`` = ``kph`` (1/3.6), ``mph`` (0.44704)
acceleration              ``m/s^2``, ``mm/s^2``
force                     ``N``, ``kN``, ``mN``
torque                    ``N*m`` = ``N m`` = ``Nm`` = ``N·m``
mass                      ``kg``, ``g`` (gram: a DBC ``g`` of acceleration is not this one)
angle                     ``rad``, ``deg`` = ``°``, ``rev``
angular velocity          ``rad/s``, ``deg/s`` = ``°/s``, ``rpm`` (2 pi / 60), ``rev/s``
angular acceleration      ``rad/s^2``, ``deg/s^2``
pressure                  ``Pa``, ``kPa``, ``MPa``, ``bar`` (1e5), ``mbar`` (100)
voltage, current          ``V``, ``mV``; ``A``, ``mA``
power, resistance         ``W``, ``kW``; ``ohm``, ``kohm``
temperature               ``K``, ``degC`` = ``°C`` (offset 273.15 K), ``degF`` = ``°F`` (5/9, offset 459.67 x 5/9)
mechanics of the models   ``kg/m^3``, ``g/cm^3``; ``N/s``; ``N*s`` = ``N s``; ``N*s/m`` = ``N s/m`` =
                          ``N/(m/s)``; ``N/m``
========================  ==========================================================================
"""
from __future__ import annotations

import math
import re

from hilsplc.errors import UnitError

_C = 273.15            # 0 degC in K
_F = 5.0 / 9.0         # one degF in K

# unit -> (dimension, factor, offset): a value in this unit is value * factor + offset in the SI unit
_UNITS: dict[str, tuple[str, float, float]] = {
    "1": ("1", 1.0, 0.0), "-": ("1", 1.0, 0.0), "%": ("1", 0.01, 0.0),
    "s": ("time", 1.0, 0.0), "ms": ("time", 1e-3, 0.0), "us": ("time", 1e-6, 0.0),
    "min": ("time", 60.0, 0.0), "h": ("time", 3600.0, 0.0),
    "Hz": ("frequency", 1.0, 0.0), "kHz": ("frequency", 1e3, 0.0),
    "m": ("length", 1.0, 0.0), "km": ("length", 1e3, 0.0), "cm": ("length", 1e-2, 0.0),
    "mm": ("length", 1e-3, 0.0), "um": ("length", 1e-6, 0.0),
    "m/s": ("velocity", 1.0, 0.0), "mm/s": ("velocity", 1e-3, 0.0), "cm/s": ("velocity", 1e-2, 0.0),
    "km/h": ("velocity", 1 / 3.6, 0.0), "kph": ("velocity", 1 / 3.6, 0.0), "mph": ("velocity", 0.44704, 0.0),
    "m/s^2": ("acceleration", 1.0, 0.0), "mm/s^2": ("acceleration", 1e-3, 0.0),
    "N": ("force", 1.0, 0.0), "kN": ("force", 1e3, 0.0), "mN": ("force", 1e-3, 0.0),
    "N*m": ("torque", 1.0, 0.0), "N m": ("torque", 1.0, 0.0), "Nm": ("torque", 1.0, 0.0),
    "N\u00b7m": ("torque", 1.0, 0.0),
    "kg": ("mass", 1.0, 0.0), "g": ("mass", 1e-3, 0.0),
    "rad": ("angle", 1.0, 0.0), "deg": ("angle", math.pi / 180.0, 0.0), "\u00b0": ("angle", math.pi / 180.0, 0.0),
    "rev": ("angle", 2 * math.pi, 0.0),
    "rad/s": ("angular velocity", 1.0, 0.0), "deg/s": ("angular velocity", math.pi / 180.0, 0.0),
    "\u00b0/s": ("angular velocity", math.pi / 180.0, 0.0),
    "rpm": ("angular velocity", 2 * math.pi / 60.0, 0.0), "rev/s": ("angular velocity", 2 * math.pi, 0.0),
    "rad/s^2": ("angular acceleration", 1.0, 0.0), "deg/s^2": ("angular acceleration", math.pi / 180.0, 0.0),
    "Pa": ("pressure", 1.0, 0.0), "kPa": ("pressure", 1e3, 0.0), "MPa": ("pressure", 1e6, 0.0),
    "bar": ("pressure", 1e5, 0.0), "mbar": ("pressure", 1e2, 0.0),
    "V": ("voltage", 1.0, 0.0), "mV": ("voltage", 1e-3, 0.0),
    "A": ("current", 1.0, 0.0), "mA": ("current", 1e-3, 0.0),
    "W": ("power", 1.0, 0.0), "kW": ("power", 1e3, 0.0),
    "ohm": ("resistance", 1.0, 0.0), "kohm": ("resistance", 1e3, 0.0),
    "K": ("temperature", 1.0, 0.0),
    "degC": ("temperature", 1.0, _C), "\u00b0C": ("temperature", 1.0, _C),
    "degF": ("temperature", _F, _C - 32.0 * _F), "\u00b0F": ("temperature", _F, _C - 32.0 * _F),
    "kg/m^3": ("density", 1.0, 0.0), "g/cm^3": ("density", 1e3, 0.0),
    "N/s": ("force rate", 1.0, 0.0),
    "N*s": ("impulse", 1.0, 0.0), "N s": ("impulse", 1.0, 0.0),
    "N*s/m": ("damping", 1.0, 0.0), "N s/m": ("damping", 1.0, 0.0), "N/(m/s)": ("damping", 1.0, 0.0),
    "N/m": ("stiffness", 1.0, 0.0),
    "1/s": ("rate", 1.0, 0.0),
}

MAX_QUANTITY = 100
"""Longest quantity string [characters] (longer ones are refused before they are parsed)."""
_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*?)\s*$")
_SHOWN = 40
"""Characters of an unknown unit quoted in a message (a DBC or station string may be long)."""


def known() -> tuple[str, ...]:
    """Every unit this module knows, in the order of the table (grouped by dimension)."""
    return tuple(_UNITS)


def is_known(unit: str) -> bool:
    """True when ``unit`` is a unit this module knows."""
    return unit in _UNITS


def is_offset(unit: str) -> bool:
    """True for an offset unit (``degC``, ``degF``): one that converts with an offset, not a factor alone."""
    return _lookup(unit)[2] != 0.0


def unknown(unit: object, dim: str | None = None) -> str:
    """The message for a unit this module does not know: ``unknown unit 'xyz' (known units: ...)``, the
    units of ``dim`` only when it is given."""
    text = unit if isinstance(unit, str) else repr(unit)
    shown = repr(text) if len(text) <= _SHOWN else f"{text[:_SHOWN]!r}..."
    if dim is not None:
        return f"unknown unit {shown} (expected a unit of {dim}: {', '.join(u for u in _UNITS if _UNITS[u][0] == dim)})"
    return f"unknown unit {shown} (known units: {', '.join(_UNITS)})"


def check_unit(value: object) -> str | None:
    """A :class:`~hilsplc.contract.params.Param` check: None for a known unit, else the :func:`unknown` message."""
    return None if isinstance(value, str) and value in _UNITS else unknown(value)


def dimension(unit: str) -> str:
    """The dimension name of ``unit`` (raises UnitError if unknown)."""
    return _lookup(unit)[0]


def linear(from_unit: str, to_unit: str) -> tuple[float, float]:
    """``(scale, offset)`` with ``value_in_to = value_in_from * scale + offset`` (same dimension only; raises
    UnitError otherwise). Resolve it once (at build or bind time) for a path that runs every scan."""
    if from_unit == to_unit:
        return 1.0, 0.0
    d_from, f_from, o_from = _lookup(from_unit)
    d_to, f_to, o_to = _lookup(to_unit)
    if d_from != d_to:
        raise UnitError(f"cannot convert {from_unit!r} ({d_from}) to {to_unit!r} ({d_to})")
    return f_from / f_to, (o_from - o_to) / f_to


def factor(from_unit: str, to_unit: str) -> float:
    """The factor from ``from_unit`` to ``to_unit``, for code that can only multiply: a UnitError when the
    conversion needs an offset (``degC`` to ``K``, ``degF`` to ``degC``), never a factor that drops it."""
    scale, offset = linear(from_unit, to_unit)
    if offset != 0.0:
        raise UnitError(f"cannot convert {from_unit!r} to {to_unit!r} by a factor alone: an offset unit "
                        f"({to_unit} = {from_unit} * {scale:.6g} + {offset:.6g})")
    return scale


def convert(value: float, from_unit: str, to_unit: str) -> float:
    """Convert ``value`` from ``from_unit`` to ``to_unit`` (same dimension only; an offset unit's offset too)."""
    if from_unit == to_unit:
        return float(value)
    d_from, f_from, o_from = _lookup(from_unit)
    d_to, f_to, o_to = _lookup(to_unit)
    if d_from != d_to:
        raise UnitError(f"cannot convert {from_unit!r} ({d_from}) to {to_unit!r} ({d_to})")
    if o_from == o_to:
        return float(value) * f_from / f_to
    return (float(value) * f_from + o_from - o_to) / f_to


def value_in(value: object, unit: str, *, finite: bool = True) -> float:
    """A number, or a quantity string ``"<number> [<unit>]"``, as a float in ``unit``.

    An int or float is taken in ``unit``; a string without a unit too, one with a unit is
    converted (same dimension only; ``"77 degF"`` in ``degC`` is 25). Raises UnitError for a bool,
    any other type, a number too large for a float, an unknown or unconvertible unit, and, unless
    ``finite`` is False, NaN and infinities. The messages name the expected unit, not the key:
    callers add where the value came from.
    """
    if isinstance(value, str):
        num = _parse(value, unit)
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        try:
            num = float(value)
        except OverflowError:
            raise UnitError("number too large for a float") from None
    else:
        where = "" if unit in ("1", "-") else f" in {unit}"
        raise UnitError(f"expected a number{where}, got {repr(value)[:80]}")
    if finite and not math.isfinite(num):
        raise UnitError(f"expected a finite number, got {value!r}")
    return num


def _parse(text: str, unit: str) -> float:
    """Parse ``"<number> [<unit>]"``; a number without a unit is taken in ``unit``."""
    if len(text) > MAX_QUANTITY:
        raise UnitError(f"expected a number with an optional unit (e.g. '1.5 {unit}'), "
                        f"got a string of {len(text)} characters")
    m = _QUANTITY.match(text)
    if not m:
        raise UnitError(f"expected a number with an optional unit (e.g. '1.5 {unit}'), got {text!r}")
    number, given = float(m.group(1)), m.group(2)
    if not given:
        return number
    if given not in _UNITS:
        raise UnitError(unknown(given, _UNITS[unit][0] if unit in _UNITS else None))
    return convert(number, given, unit)


def _lookup(unit: str) -> tuple[str, float, float]:
    try:
        return _UNITS[unit]
    except KeyError:
        raise UnitError(unknown(unit)) from None

"""Units of the domain, and quantities written with them in station files.

A station value may be a bare number (taken in the parameter's declared unit) or a
string ``"<number> <unit>"`` such as ``"100 ms"`` or ``"10 deg/s"``, converted to the
declared unit. Only units of the same dimension convert; anything else is an error.
:func:`value_in` is the one parser of such values: every parameter, block and device that
reads "a number or a quantity" calls it and adds its own key to the UnitError it raises.

Units are plain strings. Each known unit maps to (dimension, factor to SI); ``"1"``
is dimensionless. Signals of the process image carry one of these strings and are
compared by string (``"m/s"`` and ``"mm/s"`` are different signal units).
"""
from __future__ import annotations

import math
import re

from hilsplc.errors import UnitError

# unit -> (dimension, factor that converts a value in this unit to the SI unit of its dimension)
_UNITS: dict[str, tuple[str, float]] = {
    "1": ("1", 1.0), "-": ("1", 1.0), "%": ("1", 0.01),
    "s": ("time", 1.0), "ms": ("time", 1e-3), "us": ("time", 1e-6), "min": ("time", 60.0), "h": ("time", 3600.0),
    "Hz": ("frequency", 1.0), "kHz": ("frequency", 1e3),
    "m": ("length", 1.0), "cm": ("length", 1e-2), "mm": ("length", 1e-3), "um": ("length", 1e-6),
    "m/s": ("velocity", 1.0), "mm/s": ("velocity", 1e-3), "cm/s": ("velocity", 1e-2),
    "m/s^2": ("acceleration", 1.0), "mm/s^2": ("acceleration", 1e-3),
    "N": ("force", 1.0), "kN": ("force", 1e3), "mN": ("force", 1e-3),
    "N*m": ("torque", 1.0), "N m": ("torque", 1.0),
    "kg": ("mass", 1.0), "g": ("mass", 1e-3),
    "rad": ("angle", 1.0), "deg": ("angle", math.pi / 180.0), "rev": ("angle", 2 * math.pi),
    "rad/s": ("angular velocity", 1.0), "deg/s": ("angular velocity", math.pi / 180.0),
    "rpm": ("angular velocity", 2 * math.pi / 60.0), "rev/s": ("angular velocity", 2 * math.pi),
    "rad/s^2": ("angular acceleration", 1.0), "deg/s^2": ("angular acceleration", math.pi / 180.0),
    "Pa": ("pressure", 1.0), "kPa": ("pressure", 1e3),
    "kg/m^3": ("density", 1.0), "g/cm^3": ("density", 1e3),
    "N/s": ("force rate", 1.0),
    "N*s": ("impulse", 1.0), "N s": ("impulse", 1.0),
    "N*s/m": ("damping", 1.0), "N s/m": ("damping", 1.0), "N/m": ("stiffness", 1.0),
    "N/(m/s)": ("damping", 1.0),
    "1/s": ("rate", 1.0),
    "degC": ("temperature", 1.0),
}

MAX_QUANTITY = 100
"""Longest quantity string [characters] (longer ones are refused before they are parsed)."""
_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*?)\s*$")


def is_known(unit: str) -> bool:
    """True when ``unit`` is a unit this module knows."""
    return unit in _UNITS


def dimension(unit: str) -> str:
    """The dimension name of ``unit`` (raises UnitError if unknown)."""
    try:
        return _UNITS[unit][0]
    except KeyError:
        raise UnitError(f"unknown unit {unit!r}") from None


def convert(value: float, from_unit: str, to_unit: str) -> float:
    """Convert ``value`` from ``from_unit`` to ``to_unit`` (same dimension only)."""
    if from_unit == to_unit:
        return float(value)
    d_from, f_from = _lookup(from_unit)
    d_to, f_to = _lookup(to_unit)
    if d_from != d_to:
        raise UnitError(f"cannot convert {from_unit!r} ({d_from}) to {to_unit!r} ({d_to})")
    return float(value) * f_from / f_to


def value_in(value: object, unit: str, *, finite: bool = True) -> float:
    """A number, or a quantity string ``"<number> [<unit>]"``, as a float in ``unit``.

    An int or float is taken in ``unit``; a string without a unit too, one with a unit is
    converted (same dimension only). Raises UnitError for a bool, any other type, a number
    too large for a float, an unknown or unconvertible unit, and, unless ``finite`` is
    False, NaN and infinities. The messages name the expected unit, not the key: callers
    add where the value came from.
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
        raise UnitError(f"unknown unit {given!r} (expected a unit of {dimension(unit)}, e.g. {unit!r})")
    return convert(number, given, unit)


def _lookup(unit: str) -> tuple[str, float]:
    try:
        return _UNITS[unit]
    except KeyError:
        raise UnitError(f"unknown unit {unit!r}") from None

"""Parameter schemas that device and block types declare, and their validation.

A type declares ``PARAMS = (Param(...), ...)``. The station loader validates an
instance's parameters against it before anything is built: unknown keys are
rejected (with a "did you mean" hint), required ones must be present, values are
converted to the declared unit and checked against bounds and choices.

The validated parameters reach the device or block as a read-only mapping of
plain Python values in the declared units.
"""
from __future__ import annotations

import difflib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from hilsplc.contract import units
from hilsplc.contract.text import bad_char, shown
from hilsplc.errors import Location, StationError


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()
"""Default of a parameter that the station must give."""

_KINDS = ("float", "int", "str", "bool", "choice", "list", "names", "mapping", "any")
TUNABLE_KINDS = ("float", "int", "bool", "choice")
"""The kinds of parameter that may be declared ``tunable``."""


@dataclass(frozen=True)
class Param:
    """One parameter of a device or block type.

    ``kind`` is one of float, int, str, bool, choice, list (of floats, with ``unit``
    applied to each), names (a list of strings, e.g. signal names), mapping (a nested
    mapping passed through) or any.
    ``unit`` applies to float and list kinds: values are returned in this unit.
    ``minimum``/``maximum`` bound numbers (inclusive unless ``exclusive_minimum``);
    ``choices`` lists the allowed values of a choice. ``nullable`` allows ``null``.
    ``finite`` (float and list kinds): NaN and infinities are refused unless it is False.
    A str (or each of names) may hold no control character but tab, LF and CR.
    ``check``, when given, is called with the converted value and returns an error
    message (reported with the value's file, line and column) or None.
    ``tunable``: the value may be changed while a run lasts (online mode: ``hilsplc set``, a
    Foxglove parameter), validated exactly as here and applied at a scan boundary through the
    component's ``on_tune`` (:meth:`hilsplc.contract.component.Component.tune`); only float, int,
    bool and choice parameters may be tunable.
    Messages show at most about 60 characters of an offending value.
    """

    name: str
    kind: str = "float"
    default: Any = REQUIRED
    unit: str | None = None
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    choices: tuple[Any, ...] = ()
    nullable: bool = False
    finite: bool = True
    doc: str = ""
    tunable: bool = False
    check: Callable[[Any], str | None] | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ValueError(f"Param {self.name!r}: unknown kind {self.kind!r}")
        if self.unit is not None and not units.is_known(self.unit):
            raise ValueError(f"Param {self.name!r}: unknown unit {self.unit!r}")
        if self.tunable and self.kind not in TUNABLE_KINDS:
            raise ValueError(f"Param {self.name!r}: a {self.kind} parameter cannot be tunable "
                             f"(only {', '.join(TUNABLE_KINDS)})")

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def describe(self) -> str:
        """A one-line description for ``hilsplc plugins --params``."""
        bits = [self.kind]
        if self.unit:
            bits.append(f"[{self.unit}]")
        if self.choices:
            bits.append("one of " + "|".join(map(str, self.choices)))
        if self.minimum is not None or self.maximum is not None:
            lo = "" if self.minimum is None else f"{self.minimum}{'<' if self.exclusive_minimum else '<='}"
            hi = "" if self.maximum is None else f"<={self.maximum}"
            bits.append(f"{lo}x{hi}")
        bits.append("required" if self.required else f"default {self.default!r}")
        if self.tunable:
            bits.append("tunable")
        return f"{self.name}: {' '.join(bits)}" + (f" -- {self.doc}" if self.doc else "")

    def coerce(self, value: Any, where: Location | None, key: str) -> Any:
        """Validate and convert one value; raise StationError naming ``where`` and ``key``."""
        out = self._coerce(value, where, key)
        if self.check is not None and out is not None:
            problem = self.check(out)
            if problem:
                raise StationError(problem, location=where, key=key)
        return out

    def _coerce(self, value: Any, where: Location | None, key: str) -> Any:
        def bad(msg: str) -> StationError:
            return StationError(msg, location=where, key=key)

        if value is None:
            if self.nullable:
                return None
            raise bad("a value is required here (got null)")
        kind = self.kind
        if kind == "float":
            out: Any = self._number(value, bad)  # float, int, str or bool, by kind
        elif kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise bad(f"expected an integer, got {shown(value)}")
            out = value
        elif kind == "str":
            if not isinstance(value, str):
                raise bad(f"expected a string, got {shown(value)}")
            if bad_char(value):
                raise bad(f"{bad_char(value)}: {shown(value)}")
            out = value
        elif kind == "bool":
            if not isinstance(value, bool):
                raise bad(f"expected true or false, got {shown(value)}")
            out = value
        elif kind == "choice":
            if value not in self.choices:
                hint = _hint(str(value)[:100], [str(c) for c in self.choices])
                raise bad(f"expected one of {', '.join(map(str, self.choices))}, got {shown(value)}{hint}")
            return value
        elif kind == "list":
            if not isinstance(value, (list, tuple)):
                raise bad(f"expected a list, got {shown(value)}")
            return tuple(self._number(v, bad) for v in value)
        elif kind == "names":
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) and v and not bad_char(v, key=True)
                                                               for v in value):
                raise bad(f"expected a list of names (no control characters), got {shown(value)}")
            return tuple(value)
        elif kind == "mapping":
            if not isinstance(value, Mapping):
                raise bad(f"expected a mapping, got {shown(value)}")
            return value
        else:
            return value
        if kind in ("float", "int"):
            self._bounds(out, bad)
        return out

    def _number(self, value: Any, bad: Any) -> float:
        try:
            num = units.value_in(value, self.unit or "1", finite=self.finite)
        except units.UnitError as exc:
            raise bad(str(exc)) from None
        self._bounds(num, bad)
        return num

    def _bounds(self, num: float, bad: Any) -> None:
        u = f" {self.unit}" if self.unit not in (None, "1", "-") else ""
        if self.minimum is not None:
            if self.exclusive_minimum and not num > self.minimum:
                raise bad(f"must be greater than {self.minimum}{u}, got {num}{u}")
            if not self.exclusive_minimum and not num >= self.minimum:
                raise bad(f"must be at least {self.minimum}{u}, got {num}{u}")
        if self.maximum is not None and not num <= self.maximum:
            raise bad(f"must be at most {self.maximum}{u}, got {num}{u}")


def _hint(word: str, options: Iterable[str]) -> str:
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def did_you_mean(word: str, options: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` when a close match exists, else an empty string."""
    return _hint(word, options)


@dataclass(frozen=True)
class Schema:
    """The parameters of one device or block type."""

    params: tuple[Param, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        names = [p.name for p in self.params]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"duplicate parameter names: {sorted(dup)}")

    def names(self) -> list[str]:
        return [p.name for p in self.params]

    def validate(self, raw: Mapping[str, Any], *, prefix: str, where: Any = None,
                 reserved: Sequence[str] = (), what: str = "parameters of this type") -> Mapping[str, Any]:
        """Validate ``raw`` (a LocMap or plain mapping) and return the resolved parameters.

        ``prefix`` is the dotted key path of the mapping (e.g. ``blocks.dynamics``), used
        in messages. Keys in ``reserved`` (``type``, ``signals``...) are skipped.
        """
        def loc(key: str | None = None) -> Location | None:
            if where is None:
                return None
            if key is None:
                return where.loc
            return where.where(key) if hasattr(where, "where") else None

        known = {p.name: p for p in self.params}
        for key in raw:
            if key in reserved:
                continue
            if key not in known:
                key_loc = where.key_loc.get(key) if hasattr(where, "key_loc") else None
                allowed = ", ".join(self.names()) or "none"
                raise StationError(f"unknown key{_hint(key, list(known) + list(reserved))} "
                                   f"({what}: {allowed})",
                                   location=key_loc or loc(), key=f"{prefix}.{key}")
        out: dict[str, Any] = {}
        for p in self.params:
            if p.name in raw:
                out[p.name] = p.coerce(raw[p.name], loc(p.name), f"{prefix}.{p.name}")
            elif p.required:
                raise StationError(f"missing required parameter {p.name!r} ({p.describe()})",
                                   location=loc(), key=prefix)
            else:
                out[p.name] = p.default
        return MappingProxyType(out)

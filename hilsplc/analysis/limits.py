"""Limits on measured figures and their verdicts, as OpenHTF's measurements: PASS or FAIL, never a shrug.

A limit is text (``--limit`` of ``compare``, ``metrics`` and ``experiment``; :func:`parse_limit`):

* ``KEY<=BOUND``, ``KEY<BOUND``, ``KEY>=BOUND``, ``KEY>BOUND``: a one-sided bound;
* ``KEY=NOMINAL+-TOL``: within ``TOL`` of ``NOMINAL``; ``TOL`` with ``%`` is relative to
  ``|NOMINAL|`` (``v_ss=1.56e-2+-10%``), except around a nominal of ``0``, where it is the
  fraction itself (``v_ss_difference=0+-5%``: a difference that is itself relative);
* ``KEY=VALUE``: equal (``diverged=no``; yes/no and true/false are flags).

A number with ``%`` elsewhere is a fraction (``relative_error<=5%`` is ``<= 0.05``: errors and
overshoots are fractions in every result). ``BOUND`` and ``NOMINAL`` may name another key of the
same result (``v_hils=v_actual+-5%``). Keys are the result's own (:func:`check_keys` lists them in
the error for one that is not there), with the aliases of :data:`ALIASES`.

:meth:`Limit.check` gives a :class:`Verdict`: **PASS** when the measured value meets the limit,
**FAIL** when it does not, and FAIL too when the value is not measured (None, not finite: a run
that never reached steady state passes no limit on its steady velocity). :func:`report` prints
the verdicts; :func:`verdict` is ``PASS`` only when every verdict is.
"""
from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from hilsplc.errors import UsageError

ALIASES = {"rel_error": "relative_error", "v_ss": "steady_velocity", "abs_error": "absolute_error",
           "sinkage": "final_sinkage", "t_settle": "settling_time", "t_peak": "peak_time"}
"""Short names a limit may use for a key."""

_OPS = ("<=", ">=", "<", ">", "=")
_PATTERN = re.compile(r"^\s*([A-Za-z_][\w.]*)\s*(<=|>=|<|>|=)\s*(.+?)\s*$")
_FLAGS = {"yes": True, "true": True, "no": False, "false": False}


@dataclass(frozen=True)
class Operand:
    """A number (a fraction when written with ``%``), a flag, or the name of another key of the result."""

    text: str
    number: float | None = None
    flag: bool | None = None
    key: str | None = None
    percent: bool = False

    def value(self, values: Mapping[str, Any]) -> Any:
        if self.key is not None:
            return values.get(self.key)
        return self.flag if self.flag is not None else self.number


def _operand(text: str, limit: str) -> Operand:
    t = text.strip()
    if t.lower() in _FLAGS:
        return Operand(t, flag=_FLAGS[t.lower()])
    percent = t.endswith("%")
    body = t[:-1].strip() if percent else t
    try:
        number = float(body)
    except ValueError:
        if percent or not re.fullmatch(r"[A-Za-z_][\w.]*", body):
            raise UsageError(f"{limit!r}: {text!r} is neither a number nor a key", option="--limit") from None
        return Operand(t, key=ALIASES.get(body, body))
    if not math.isfinite(number):
        raise UsageError(f"{limit!r}: {text!r} is not a finite number", option="--limit")
    return Operand(t, number=number / 100.0 if percent else number, percent=percent)


@dataclass(frozen=True)
class Verdict:
    """One limit's outcome: the limit, the value measured (None: not measured), PASS or FAIL, and why."""

    limit: str
    key: str
    value: Any
    passed: bool
    why: str

    @property
    def word(self) -> str:
        return "PASS" if self.passed else "FAIL"

    def as_dict(self) -> dict[str, Any]:
        return {"limit": self.limit, "key": self.key, "value": self.value, "verdict": self.word, "why": self.why}


@dataclass(frozen=True)
class Limit:
    """A parsed limit (module docstring): ``key op bound`` or ``key = nominal +- tolerance``."""

    text: str
    key: str
    op: str
    bound: Operand
    tolerance: Operand | None = None

    def keys(self) -> tuple[str, ...]:
        """The result keys this limit reads."""
        return (self.key,) + tuple(o.key for o in (self.bound, self.tolerance) if o is not None and o.key)

    def check(self, values: Mapping[str, Any]) -> Verdict:
        """The verdict of this limit on ``values`` (a result's keys and their values)."""
        value, bound = values.get(self.key), self.bound.value(values)
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            return Verdict(self.text, self.key, value, False, f"{self.key} is not measured")
        if bound is None or (isinstance(bound, float) and not math.isfinite(bound)):
            return Verdict(self.text, self.key, value, False, f"{self.bound.text} is not measured")
        if isinstance(bound, bool) or isinstance(value, bool) or not isinstance(value, (int, float)):
            ok = value == bound if self.op == "=" else False
            return Verdict(self.text, self.key, value, ok, f"{self.key} is {_show(value)}")
        if self.tolerance is not None:
            tol = float(self.tolerance.number or 0.0)
            relative = self.tolerance.percent and not (self.bound.number == 0.0 and self.bound.key is None)
            width = tol * abs(float(bound)) if relative else tol
            ok = abs(float(value) - float(bound)) <= width
            return Verdict(self.text, self.key, value, ok, f"{_show(value)} against {_show(bound)} +- {width:.4g}")
        v, b = float(value), float(bound)
        ok = {"<=": v <= b, "<": v < b, ">=": v >= b, ">": v > b, "=": v == b}[self.op]
        shown, against = _show(value, self.bound.percent), _show(bound, self.bound.percent)
        return Verdict(self.text, self.key, value, ok, f"{shown} {self.op} {against}"
                       if ok else f"{shown} is not {self.op} {against}")


def _show(x: Any, percent: bool = False) -> str:
    if isinstance(x, bool):
        return "yes" if x else "no"
    if percent and isinstance(x, (int, float)):
        return f"{x * 100:.4g} %"
    return f"{x:.4g}" if isinstance(x, float) else str(x)


def parse_limit(text: str) -> Limit:
    """A :class:`Limit` from its text (module docstring); UsageError naming ``--limit`` for bad text."""
    m = _PATTERN.match(text)
    if not m:
        raise UsageError(f"{text!r}: expected KEY<=BOUND, KEY>=BOUND, KEY<BOUND, KEY>BOUND, KEY=NOMINAL+-TOL or "
                         "KEY=VALUE (e.g. rel_error<=5%, v_ss=1.56e-2+-10%)", option="--limit")
    key, op, rest = ALIASES.get(m.group(1), m.group(1)), m.group(2), m.group(3)
    if op == "=" and "+-" in rest:
        nominal, _, tol = rest.partition("+-")
        tolerance = _operand(tol, text)
        if tolerance.number is None or tolerance.number < 0:
            raise UsageError(f"{text!r}: the tolerance {tol.strip()!r} must be a number >= 0", option="--limit")
        return Limit(text, key, op, _operand(nominal, text), tolerance)
    if any(rest.startswith(o) for o in _OPS):
        raise UsageError(f"{text!r}: one comparison only", option="--limit")
    bound = _operand(rest, text)
    if op != "=" and bound.flag is not None:
        raise UsageError(f"{text!r}: a flag (yes/no) compares with = only", option="--limit")
    return Limit(text, key, op, bound)


def parse_limits(texts: Iterable[str] | None) -> list[Limit]:
    return [parse_limit(t) for t in texts or ()]


def check_keys(limits: Sequence[Limit], known: Iterable[str], what: str) -> None:
    """UsageError naming the first limit that reads a key ``what`` has not (and the keys it has)."""
    names = sorted(set(known))
    for limit in limits:
        for key in limit.keys():
            if key not in names:
                raise UsageError(f"{limit.text!r}: {what} has no {key!r} (it has: {', '.join(names)}; aliases: "
                                 + ", ".join(f"{a}={k}" for a, k in ALIASES.items()) + ")", option="--limit")


def check_all(limits: Sequence[Limit], values: Mapping[str, Any]) -> list[Verdict]:
    return [limit.check(values) for limit in limits]


def verdict(verdicts: Iterable[Verdict]) -> str:
    """``PASS`` when every verdict passed (and there is at least one), ``FAIL`` when one did not, ``-`` for none."""
    vs = list(verdicts)
    return "-" if not vs else "PASS" if all(v.passed for v in vs) else "FAIL"


def report(verdicts: Sequence[Verdict], title: str = "limits") -> str:
    """The verdicts as text: a line per limit, then the overall verdict."""
    if not verdicts:
        return ""
    width = max(len(v.limit) for v in verdicts)
    lines = [f"{title}:"] + [f"  {v.word}  {v.limit:<{width}s}  {v.why}" for v in verdicts]
    failed = sum(not v.passed for v in verdicts)
    lines.append(f"verdict: {verdict(verdicts)}" + (f" ({failed} of {len(verdicts)} limits failed)" if failed else
                                                     f" ({len(verdicts)} limits)"))
    return "\n".join(lines)

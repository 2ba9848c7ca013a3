"""Virtual traction loads F_vir (paper Eq. 6): profiles over time or carriage position, and a constant-force spring.

``hils.load`` writes ``F_vir = P(u)`` with ``u`` the scan time ``t`` [s] or the carriage
position ``x`` [m] (``over``), and ``P`` one of::

    constant   P(u) = F
    step       P(u) = F0 for u < at,  F for u >= at
    ramp       P(u) = F0 for u <= at, F0 + (F - F0) (u - at) / span on (at, at + span), F after
    table      piecewise-linear through points [[u_1, F_1], ..., [u_n, F_n]], u strictly
               increasing, held at F_1 before u_1 and at F_n after u_n

``hils.spring_load`` is a constant-force spring hooked to the carriage at ``x_attach``::

    F_vir = F * b(e) * q(t)     while 0 <= e = x - x_attach <= travel, then 0 for good (released)
    F_vir = 0                   while e < 0: the carriage is behind the attach point and the
                                cable is slack (``slack: true``, the default; ``slack: false``
                                keeps pulling there, the former model)
    b(e)  = clamp(e / build_up, 0, 1)    (1 when build_up = 0)
    q(t)  = clamp((t - t_on) / ramp, 0, 1)   (1 when ramp = 0)

Both blocks are gated by start/end conditions, each latched: the load starts at the first
scan with ``t >= start`` (and ``x >= x_start`` when given; ``t_on``, ``x_on`` are that scan's
time and position) and ends for good at the first scan with ``t >= stop`` or ``x >= x_stop``.
Outside that window the output is 0. Positions assume the carriage travels towards +x.
Nothing depends on the scan period: every rule is in station time or position.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Mapping
from typing import Any, ClassVar

from hilsplc.contract import units
from hilsplc.contract.component import Block, Context, Ports
from hilsplc.contract.params import Param
from hilsplc.errors import StationError

_INF = math.inf

# --------------------------------------------------------------------------------------------
# helpers shared with disturbances.py: values whose unit depends on another parameter


def loose_value(value: Any) -> float:
    """A number, or a quantity string in seconds or in metres (whichever parses); ValueError if neither."""
    if isinstance(value, str):
        for unit in ("s", "m"):
            try:
                return units.value_in(value, unit)
            except units.UnitError:
                continue
    elif isinstance(value, (int, float)):
        try:
            return units.value_in(value, "1")
        except units.UnitError as exc:
            raise ValueError(str(exc)) from None
    raise ValueError(f"expected a time (e.g. '2 s') or a position (e.g. '0.5 m'), got {value!r}")


def check_abscissa(value: Any) -> str | None:
    """Param check: a number, or a time or length quantity."""
    try:
        loose_value(value)
    except ValueError as exc:
        return str(exc)
    return None


def check_positive_abscissa(value: Any) -> str | None:
    """Param check: a positive number, or a positive time or length quantity."""
    try:
        num = loose_value(value)
    except ValueError as exc:
        return str(exc)
    return None if num > 0.0 else f"must be greater than 0, got {value!r}"


def to_unit(value: Any, unit: str, key: str, what: str) -> float:
    """Convert a value checked by :func:`check_abscissa` to ``unit``; StationError naming ``key`` otherwise."""
    try:
        return units.value_in(value, unit)
    except units.UnitError as exc:
        raise StationError(f"{what} is in {unit}: {exc}", key=key) from None


def _force_value(value: Any) -> float:
    try:
        return units.value_in(value, "N")
    except units.UnitError as exc:
        raise ValueError(str(exc)) from None


_POINTS_HINT = "e.g. [[0 s, 0 N], [5 s, 9.8 N]] or [[0, 0], [0.2, 19.6]]"


def check_points(value: Any) -> str | None:
    """Param check of a table: at least two [u, F] pairs, u strictly increasing."""
    if not isinstance(value, (list, tuple)) or len(value) < 2:
        return f"expected a list of at least two [t_or_x, F] points ({_POINTS_HINT}), got {value!r}"
    prev = None
    for k, pt in enumerate(value, 1):
        if not isinstance(pt, (list, tuple)) or len(pt) != 2:
            return f"point {k}: expected a pair [t_or_x, F] ({_POINTS_HINT}), got {pt!r}"
        try:
            u = loose_value(pt[0])
            _force_value(pt[1])
        except ValueError as exc:
            return f"point {k}: {exc}"
        if prev is not None and not u > prev:
            return f"point {k}: the first values must increase strictly, got {u:g} after {prev:g}"
        prev = u
    return None


def _given(params: Mapping[str, Any], names: tuple[str, ...]) -> list[str]:
    return [n for n in names if params.get(n) is not None]


def chosen(params: Mapping[str, Any], name: str, selector: str, needs: Mapping[str, tuple[str, ...]],
           optional: Mapping[str, tuple[str, ...]]) -> tuple[str, str]:
    """``(key prefix, value)`` of block ``name``'s ``selector`` parameter, once
    :func:`require_and_forbid` has checked the parameters that value needs and forbids."""
    prefix, value = f"blocks.{name}", params[selector]
    require_and_forbid(params, prefix, selector, value, needs, optional)
    return prefix, value


def require_and_forbid(params: Mapping[str, Any], key_prefix: str, selector: str, value: str,
                       needs: Mapping[str, tuple[str, ...]], optional: Mapping[str, tuple[str, ...]]) -> None:
    """Raise StationError when a parameter the chosen ``selector: value`` needs is missing, or one it
    does not use is given (every such parameter defaults to None)."""
    used = needs[value] + optional.get(value, ())
    for name in needs[value]:
        if params.get(name) is None:
            raise StationError(f"{selector}: {value} needs {name!r} (it uses {', '.join(used)})",
                               key=f"{key_prefix}.{name}")
    every = tuple(dict.fromkeys(n for v in needs for n in needs[v] + optional.get(v, ())))
    for name in _given(params, every):
        if name not in used:
            raise StationError(f"{name!r} is not used by {selector}: {value} (it uses {', '.join(used) or 'none'})",
                               key=f"{key_prefix}.{name}")


def _gate_params() -> tuple[Param, ...]:
    return (
        Param("start", unit="s", default=0.0, minimum=0.0, doc="the load starts at the first scan with t >= start"),
        Param("stop", unit="s", default=None, nullable=True, minimum=0.0,
              doc="the load ends for good at the first scan with t >= stop (none: never)"),
    )


def _check_window(params: Mapping[str, Any], prefix: str) -> None:
    stop = params.get("stop")
    if stop is not None and not stop > params["start"]:
        raise StationError(f"stop ({stop:g} s) must be later than start ({params['start']:g} s)",
                           key=f"{prefix}.stop")
    xs, xe = params.get("x_start"), params.get("x_stop")
    if xs is not None and xe is not None and not xe > xs:
        raise StationError(f"x_stop ({xe:g} m) must be beyond x_start ({xs:g} m)", key=f"{prefix}.x_stop")


# --------------------------------------------------------------------------------------------

PROFILES = ("constant", "step", "ramp", "table")
_NEEDS = {"constant": ("F",), "step": ("F", "at"), "ramp": ("F", "at", "span"), "table": ("points",)}
_OPTIONAL = {"step": ("F0",), "ramp": ("F0",)}


class Load(Block):
    """Virtual traction load F_vir (Eq. 6): constant, step, ramp or table over time or carriage position.

    With start and end conditions."""

    TYPE = "hils.load"
    PARAMS: ClassVar[tuple[Param, ...]] = (
        Param("profile", "choice", default="constant", choices=PROFILES,
              doc="constant: F; step: F0 -> F at 'at'; ramp: F0 -> F over [at, at+span]; table: points"),
        Param("over", "choice", default="time", choices=("time", "position"),
              doc="abscissa u of the profile: scan time t [s] or carriage position x [m] (reads x)"),
        Param("origin", "choice", default="absolute", choices=("absolute", "start"),
              doc="absolute: u = t or x; start: u counted from the scan at which the load started"),
        Param("F", unit="N", default=None, nullable=True, doc="constant value; value after a step or ramp"),
        Param("F0", unit="N", default=None, nullable=True, doc="value before a step or ramp (default 0)"),
        Param("at", "any", default=None, nullable=True, check=check_abscissa,
              doc="u of the step / start of the ramp, in s (over: time) or m (over: position)"),
        Param("span", "any", default=None, nullable=True, check=check_positive_abscissa,
              doc="length of the ramp, s or m (> 0)"),
        Param("points", "any", default=None, nullable=True, check=check_points,
              doc="table: [[u, F], ...], piecewise linear, u strictly increasing (s or m), F in N"),
        *_gate_params(),
        Param("x_start", unit="m", default=None, nullable=True,
              doc="also wait for x >= x_start before starting (reads x)"),
        Param("x_stop", unit="m", default=None, nullable=True, doc="end for good at x >= x_stop (reads x)"),
    )

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Context):
        super().__init__(name, params, ctx)
        p = params
        prefix, profile = chosen(p, name, "profile", _NEEDS, _OPTIONAL)
        _check_window(p, prefix)
        unit = "s" if p["over"] == "time" else "m"
        self._kind = PROFILES.index(profile)
        self._f = p["F"] if p["F"] is not None else 0.0
        self._f0 = p["F0"] if p["F0"] is not None else 0.0
        self._at = to_unit(p["at"], unit, f"{prefix}.at", "at") if p["at"] is not None else 0.0
        span = to_unit(p["span"], unit, f"{prefix}.span", "span") if p["span"] is not None else 1.0
        if not span > 0.0:
            raise StationError("must be greater than 0", key=f"{prefix}.span")
        self._end = self._at + span
        self._slope = (self._f - self._f0) / span
        us: list[float] = []
        fs: list[float] = []
        if p["points"] is not None:
            for k, (u, f) in enumerate(p["points"], 1):
                us.append(to_unit(u, unit, f"{prefix}.points", f"point {k}"))
                fs.append(_force_value(f))
            for k in range(1, len(us)):
                if not us[k] > us[k - 1]:
                    raise StationError(f"point {k + 1}: the first values must increase strictly",
                                       key=f"{prefix}.points")
        self._us = tuple(us)
        self._fs = tuple(fs)
        self._ks = tuple((fs[k + 1] - fs[k]) / (us[k + 1] - us[k]) for k in range(len(us) - 1))
        self._n = len(us)

    def _needs_x(self) -> bool:
        p = self.params
        return p["over"] == "position" or p["x_start"] is not None or p["x_stop"] is not None

    def ports(self) -> Ports:
        return Ports(reads={"x": "m"} if self._needs_x() else {}, writes={"F_vir": "N"})

    def on_bind(self) -> None:
        p = self.params
        self._i = self.slot["F_vir"]
        self._ix = self.slot["x"] if self._needs_x() else -1
        self._by_x = p["over"] == "position"
        self._relative = p["origin"] == "start"
        self._start = p["start"]
        self._stop = _INF if p["stop"] is None else p["stop"]
        self._x_start = -_INF if p["x_start"] is None else p["x_start"]
        self._x_stop = _INF if p["x_stop"] is None else p["x_stop"]

    def reset(self) -> None:
        self._on = False
        self._ended = False
        self._u0 = 0.0
        self.image[self._i] = 0.0

    def update(self, t: float) -> None:
        img = self.image
        x = img[self._ix] if self._ix >= 0 else 0.0
        if self._ended or t >= self._stop or x >= self._x_stop:
            self._ended = True
            img[self._i] = 0.0
            return
        if not self._on:
            if t < self._start or x < self._x_start:
                img[self._i] = 0.0
                return
            self._on = True
            if self._relative:
                self._u0 = x if self._by_x else t
        u = (x if self._by_x else t) - self._u0
        kind = self._kind
        if kind == 0:
            f = self._f
        elif kind == 1:
            f = self._f if u >= self._at else self._f0
        elif kind == 2:
            if u <= self._at:
                f = self._f0
            elif u >= self._end:
                f = self._f
            else:
                f = self._f0 + self._slope * (u - self._at)
        else:
            i = bisect_right(self._us, u)
            if i == 0:
                f = self._fs[0]
            elif i >= self._n:
                f = self._fs[-1]
            else:
                i -= 1
                f = self._fs[i] + self._ks[i] * (u - self._us[i])
        img[self._i] = f


class SpringLoad(Block):
    """Constant-force spring on the carriage: F_vir = F while extended within its travel, 0 once released.

    The travel counts from the attach position."""

    TYPE = "hils.spring_load"
    PARAMS: ClassVar[tuple[Param, ...]] = (
        Param("F", unit="N", minimum=0.0, doc="rated force of the spring (a traction load, >= 0)"),
        Param("travel", unit="m", default=None, nullable=True, minimum=0.0, exclusive_minimum=True,
              doc="extension at which the spring is released for good (none: never)"),
        Param("x_attach", unit="m", default=None, nullable=True,
              doc="carriage position at which the spring is hooked on (none: x when the load starts)"),
        Param("build_up", unit="m", default=0.0, minimum=0.0,
              doc="extension over which the force builds up linearly from 0 to F (0: full force at once)"),
        Param("ramp", unit="s", default=0.0, minimum=0.0,
              doc="time from the start over which the force rises linearly from 0 to F (0: at once)"),
        Param("slack", "bool", default=True,
              doc="a cable: no force while the carriage is behind x_attach (false: F there too)"),
        *_gate_params(),
    )
    READS = {"x": "m"}
    WRITES = {"F_vir": "N"}

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Context):
        super().__init__(name, params, ctx)
        _check_window(params, f"blocks.{name}")

    def on_bind(self) -> None:
        p = self.params
        self._i = self.slot["F_vir"]
        self._ix = self.slot["x"]
        self._f = p["F"]
        self._travel = _INF if p["travel"] is None else p["travel"]
        self._attach_fixed = p["x_attach"]
        self._build = p["build_up"]
        self._ramp = p["ramp"]
        self._slack = bool(p["slack"])
        self._start = p["start"]
        self._stop = _INF if p["stop"] is None else p["stop"]

    def reset(self) -> None:
        self._on = False
        self._ended = False
        self._t_on = 0.0
        self._xa = 0.0 if self._attach_fixed is None else self._attach_fixed
        self.image[self._i] = 0.0

    def update(self, t: float) -> None:
        img = self.image
        if self._ended or t >= self._stop:
            self._ended = True
            img[self._i] = 0.0
            return
        x = img[self._ix]
        if not self._on:
            if t < self._start:
                img[self._i] = 0.0
                return
            self._on = True
            self._t_on = t
            if self._attach_fixed is None:
                self._xa = x
        e = x - self._xa
        if e > self._travel:
            self._ended = True  # released: the spring has run out of travel
            img[self._i] = 0.0
            return
        if e < 0.0 and self._slack:
            img[self._i] = 0.0  # behind the attach point: the cable is slack
            return
        f = self._f
        if self._build > 0.0:
            k = e / self._build
            if k <= 0.0:
                f = 0.0
            elif k < 1.0:
                f *= k
        if self._ramp > 0.0:
            k = (t - self._t_on) / self._ramp
            if k < 1.0:
                f *= k
        img[self._i] = f


BLOCKS = [Load, SpringLoad]

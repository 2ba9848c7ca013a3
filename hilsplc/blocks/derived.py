"""Derived signals: wheel slip, tared sinkage, tared drawbar pull.

Slip (``../shared/notes/physics.md`` section 3), with ``u = r omega`` the wheel's
circumferential velocity and ``v`` the travel velocity::

    driving   s = (u - v) / u
    braking   s = (u - v) / v
    unified   driving when |u| >= |v|, braking otherwise   (so s is in [0, 1] driving, [-1, 0) braking)

When the denominator's magnitude is below ``v_eps`` it is replaced by ``v_eps`` with the
denominator's sign (``+v_eps`` for an exact 0): at rest (u = v = 0) s = 0, and s stays
continuous as the wheel and carriage start from rest instead of jumping on sensor noise.
The result is clamped to [-1, 1] (a wheel locked while the carriage moves reads -1).

Tare (``hils.sinkage``, ``hils.drawbar_pull``): ``y = sign (raw - tare)``, where ``tare``
is the given value or, when it is null, the mean of ``raw`` over the first ``tare_scans``
scans; while that mean is being taken (scans 1 .. N-1) the output is 0, and scan N already
gives its tared value.
"""
from __future__ import annotations

import math
from typing import Any, ClassVar

from hilsplc.contract.component import Block, Ports
from hilsplc.contract.params import Param
from hilsplc.errors import StationError

DEFINITIONS = ("driving", "braking", "unified")


def check_signal_name(value: str) -> str | None:
    """Param check for a parameter naming a signal: a non-empty name without spaces."""
    if not value or value != value.strip() or any(c.isspace() for c in value):
        return "expected a signal name (no spaces)"
    return None


class Slip(Block):
    """Wheel slip s [1] from r [m], omega [rad/s] and a velocity [m/s]: driving, braking or unified definition."""

    TYPE = "hils.slip"
    PARAMS: ClassVar[tuple[Param, ...]] = (
        Param("r", unit="m", default=0.10, minimum=0.0, exclusive_minimum=True, doc="wheel radius"),
        Param("definition", "choice", default="unified", choices=DEFINITIONS,
              doc="driving: (r omega - v)/(r omega); braking: (r omega - v)/v; "
                  "unified: driving when |r omega| >= |v|, else braking"),
        Param("velocity", "str", default="v", check=check_signal_name,
              doc="the travel-velocity signal [m/s] (v in HILS from the dynamics, or v_c measured)"),
        Param("omega", "str", default="omega", check=check_signal_name,
              doc="the wheel angular-velocity signal [rad/s]"),
        Param("v_eps", unit="m/s", default=1e-4, minimum=0.0, exclusive_minimum=True,
              doc="denominators smaller than this are replaced by it (with their sign)"),
    )

    def __init__(self, name: str, params: Any, ctx: Any):
        super().__init__(name, params, ctx)
        if params["velocity"] == params["omega"]:
            raise StationError("velocity and omega must be different signals", key=f"blocks.{name}.omega")
        if "slip" in (params["velocity"], params["omega"]):
            raise StationError("the input signals cannot be named 'slip' (the output)", key=f"blocks.{name}.velocity")

    def ports(self) -> Ports:
        p = self.params
        return Ports(reads={p["velocity"]: "m/s", p["omega"]: "rad/s"}, writes={"slip": "1"})

    def on_bind(self) -> None:
        p = self.params
        self._i_v = self.slot[p["velocity"]]
        self._i_w = self.slot[p["omega"]]
        self._i_s = self.slot["slip"]
        self._r = p["r"]
        self._eps = p["v_eps"]
        self._mode = DEFINITIONS.index(p["definition"])  # 0 driving, 1 braking, 2 unified

    def reset(self) -> None:
        self.image[self._i_s] = 0.0

    def update(self, t: float) -> None:
        img = self.image
        v = img[self._i_v]
        u = self._r * img[self._i_w]
        mode = self._mode
        if mode == 2:
            mode = 0 if abs(u) >= abs(v) else 1
        den = u if mode == 0 else v
        eps = self._eps
        if -eps < den < eps:
            den = -eps if den < 0.0 else eps
        s = (u - v) / den
        img[self._i_s] = 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)


def _tare_params(unit: str, what: str) -> tuple[Param, ...]:
    return (
        Param("tare", unit=unit, default=None, nullable=True,
              doc=f"the raw {what} that reads 0 (null: the mean of the first tare_scans scans)"),
        Param("tare_scans", "int", default=10, minimum=1,
              doc="scans averaged for the tare when tare is null (the output is 0 until the last of them)"),
        Param("sign", "choice", default=1, choices=(1, -1), doc="+1 or -1: the output's sign relative to raw - tare"),
    )


class _Tared(Block):
    """Common part of the tared blocks: y = sign (raw - tare).

    A subclass names its output, unit, default raw input and what the raw signal is in the
    class statement: ``class Sinkage(_Tared, out="sinkage", unit="m", raw="z", what="position")``.
    """

    _OUT: ClassVar[str] = ""
    _UNIT: ClassVar[str] = ""

    def __init_subclass__(cls, *, out: str, unit: str, raw: str, what: str, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls._OUT, cls._UNIT = out, unit
        cls.PARAMS = (Param("input", "str", default=raw, check=check_signal_name,
                            doc=f"the raw {what} signal [{unit}]"),) + _tare_params(unit, what)

    def __init__(self, name: str, params: Any, ctx: Any):
        super().__init__(name, params, ctx)
        if params["input"] == self._OUT:
            raise StationError(f"the input signal cannot be {self._OUT!r} (the output)", key=f"blocks.{name}.input")

    def ports(self) -> Ports:
        return Ports(reads={self.params["input"]: self._UNIT}, writes={self._OUT: self._UNIT})

    def on_bind(self) -> None:
        p = self.params
        self._i = self.slot[p["input"]]
        self._o = self.slot[self._OUT]
        self._sign = float(p["sign"])
        self._n_tare = p["tare_scans"]

    def reset(self) -> None:
        tare = self.params["tare"]
        self._tare = math.nan if tare is None else float(tare)
        self._sum = 0.0
        self._k = 0
        self.image[self._o] = 0.0

    @property
    def tare_value(self) -> float:
        """The tare in use (nan while it is still being measured)."""
        return self._tare

    def update(self, t: float) -> None:
        img = self.image
        raw = img[self._i]
        tare = self._tare
        if tare != tare:  # still measuring the tare
            self._sum += raw
            self._k += 1
            if self._k < self._n_tare:
                img[self._o] = 0.0
                return
            tare = self._tare = self._sum / self._k
        img[self._o] = self._sign * (raw - tare)


class Sinkage(_Tared, out="sinkage", unit="m", raw="z", what="vertical-position"):
    """Wheel sinkage [m] from a raw vertical position [m]: sign (z - tare), tare given or mean of the first scans."""

    TYPE = "hils.sinkage"


class DrawbarPull(_Tared, out="DP", unit="N", raw="F_hat", what="force"):
    """Drawbar pull DP [N] from a raw force [N]: sign (F - tare), tare given or the mean of the first scans."""

    TYPE = "hils.drawbar_pull"


BLOCKS = [Slip, Sinkage, DrawbarPull]

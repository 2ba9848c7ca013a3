"""Blocks for crossing rates between tasks (``tasks:``, :mod:`hilsplc.scan.tasks`).

A slow task that reads a fast task's signal reads its latest sample: one raw sample per slow
scan, aliased. These blocks run in the fast task (``task: fast``) and give the slow one a
filtered signal instead; ``hils.hold`` goes the other way, for commands. With ``dt`` the period
of the block's own task:

``hils.mean`` (a moving average, the anti-aliasing filter of a sensor)::

    y_k = (x_k + x_{k-1} + ... + x_{k-N+1}) / N,   N = window / dt

  over the samples seen so far while fewer than ``N`` are (from the first scan on). With
  ``window`` the slow task's period, the slow task reads at each of its scans the mean of the
  fast samples of its last period, the sample at its own instant included (the fast task runs
  first within a tick). For white noise of standard deviation ``sigma`` the mean's is
  ``sigma / sqrt(N)``. The running sum is recomputed exactly (``math.fsum``) every ``N`` scans,
  so rounding never accumulates.

``hils.lowpass`` (first order, cut-off ``f_c``)::

    y_k = y_{k-1} + alpha (x_k - y_{k-1}),   alpha = 1 - exp(-2 pi f_c dt),   y_0 = x_0

``hils.hold`` (a command from a slow task to a fast one): ``zero`` copies the input every scan
(the zero-order hold the image already is, made explicit in the station); ``ramp`` moves the
output linearly to each new input value over ``window``, in ``N = window / dt`` equal steps
(a first-order hold that never steps a drive's setpoint), then holds it.

``window`` must be a whole number of the task's periods (to 1e-9): a StationError otherwise.
"""
from __future__ import annotations

import math
from typing import Any, ClassVar

from hilsplc.blocks.derived import check_signal_name
from hilsplc.contract.component import Block, Ports
from hilsplc.contract.params import Param
from hilsplc.contract.units import check_unit
from hilsplc.errors import StationError


def _unit(value: str) -> str | None:
    return check_unit(value)


def _samples(window: float, dt: float, where: str) -> int:
    n = round(window / dt)
    if n < 1 or abs(n * dt - window) > 1e-9 * window:
        raise StationError(f"window {window:g} s is not a whole number of this task's periods ({dt:g} s): "
                           f"{window / dt:.6g}", key=f"{where}.window")
    return n


_SIGNAL = Param("signal", "str", check=check_signal_name, doc="the input signal")
_UNIT = Param("unit", "str", check=_unit, doc="its unit (as the signal's writer declares it, e.g. N)")
_OUTPUT = Param("output", "str", check=check_signal_name, doc="the output signal")


class _OneInOneOut(Block):
    PARAMS: ClassVar[tuple[Param, ...]] = (_SIGNAL, _UNIT, _OUTPUT)

    def __init__(self, name: str, params: Any, ctx: Any):
        super().__init__(name, params, ctx)
        if params["output"] == params["signal"]:
            raise StationError("output must be another signal than the input", key=f"blocks.{name}.output")

    def ports(self) -> Ports:
        p = self.params
        return Ports(reads={p["signal"]: p["unit"]}, writes={p["output"]: p["unit"]})

    def on_bind(self) -> None:
        self._i = self.slot[self.params["signal"]]
        self._o = self.slot[self.params["output"]]


class Mean(_OneInOneOut):
    """The moving average of a signal over the last ``window`` (an anti-aliasing filter for a slower task)."""

    TYPE = "hils.mean"
    PARAMS = (*_OneInOneOut.PARAMS,
              Param("window", unit="s", minimum=0.0, exclusive_minimum=True,
                    doc="averaging window: the reading task's period (a whole number of this task's periods)"))

    def __init__(self, name: str, params: Any, ctx: Any):
        super().__init__(name, params, ctx)
        self._n = _samples(params["window"], ctx.period, f"blocks.{name}")

    def reset(self) -> None:
        self._buf = [0.0] * self._n
        self._k = 0       # next position in the ring
        self._seen = 0    # samples so far (at most n)
        self._sum = 0.0
        self.image[self._o] = 0.0

    def update(self, t: float) -> None:
        img, buf, k = self.image, self._buf, self._k
        x = img[self._i]
        self._sum += x - buf[k]
        buf[k] = x
        k += 1
        if k == self._n:
            k = 0
            self._sum = math.fsum(buf)  # exact again once per window
        self._k = k
        seen = self._seen
        if seen < self._n:
            self._seen = seen = seen + 1
        img[self._o] = self._sum / seen

    def info(self) -> dict[str, Any]:
        return {"samples": self._n}


class LowPass(_OneInOneOut):
    """A first-order low-pass filter of a signal, cut-off ``f_c``."""

    TYPE = "hils.lowpass"
    PARAMS = (*_OneInOneOut.PARAMS,
              Param("f_c", unit="Hz", minimum=0.0, exclusive_minimum=True, doc="cut-off frequency (-3 dB)"))

    def __init__(self, name: str, params: Any, ctx: Any):
        super().__init__(name, params, ctx)
        self._alpha = 1.0 - math.exp(-2.0 * math.pi * params["f_c"] * ctx.period)

    def reset(self) -> None:
        self._started = False
        self.image[self._o] = 0.0

    def update(self, t: float) -> None:
        img = self.image
        x = img[self._i]
        if not self._started:
            self._started = True
            img[self._o] = x
            return
        y = img[self._o]
        img[self._o] = y + self._alpha * (x - y)


class Hold(_OneInOneOut):
    """A command held (``zero``) or ramped to each new value over ``window`` (``ramp``), for a faster task."""

    TYPE = "hils.hold"
    PARAMS = (*_OneInOneOut.PARAMS,
              Param("mode", "choice", default="zero", choices=("zero", "ramp"),
                    doc="zero: copy the input; ramp: move to each new value linearly over window"),
              Param("window", unit="s", default=None, nullable=True, minimum=0.0, exclusive_minimum=True,
                    doc="ramp: its length, the writing task's period (a whole number of this task's periods)"))

    def __init__(self, name: str, params: Any, ctx: Any):
        super().__init__(name, params, ctx)
        where = f"blocks.{name}"
        if params["mode"] == "ramp":
            if params["window"] is None:
                raise StationError("mode ramp needs a window (the writing task's period)", key=f"{where}.window")
            self._n = _samples(params["window"], ctx.period, where)
        else:
            if params["window"] is not None:
                raise StationError("window is for mode ramp", key=f"{where}.window")
            self._n = 0

    def reset(self) -> None:
        self._target = math.nan
        self._left = 0
        self._step = 0.0
        self.image[self._o] = 0.0

    def update(self, t: float) -> None:
        img = self.image
        x = img[self._i]
        if not self._n:
            img[self._o] = x
            return
        if x != self._target:
            if self._target != self._target:  # the first scan: start at the input, no ramp from 0
                self._target = x
                img[self._o] = x
                return
            self._target = x
            self._left = self._n
            self._step = (x - img[self._o]) / self._n
        if self._left:
            self._left -= 1
            img[self._o] = x if not self._left else img[self._o] + self._step


BLOCKS = (Mean, LowPass, Hold)

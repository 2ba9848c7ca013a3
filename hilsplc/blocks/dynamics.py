"""The paper's vehicle dynamics (Eq. 1, 2, 3 and 6), as a block, with selectable damping.

Each scan, with ``dt`` the scan period::

    F_t = F_hat - F_D - F_vir - b v_{t-1}                  (Eq. 1, 6; b = 0 by default)
    a_t = F_t / m                                          (Eq. 2)

``F_vir`` generalises to the parameter ``loads``: the signals [N] subtracted from the net
force (default ``[F_vir]``; e.g. ``[F_vir, F_obs]`` with a virtual obstacle; ``[]`` for
Eq. 1 alone), and ``forces``: signals [N] added to it (external disturbances).
``b`` [N s/m] is a virtual viscous damper on the velocity of the previous scan; it
combines with every form (``form: viscous`` is the form that has no other damping).

then the velocity by the chosen ``form``:

``paper`` (Eq. 3, verbatim)::

    v_t = v_{t-1} + a_t dt - d (v_{t-1} - v_{t-2})

``effective_mass``::

    v_t = v_{t-1} + (1 - d) a_t dt          (a virtual mass of m / (1 - d))

``viscous`` (Newton's law with the damper ``b`` alone; ``d`` is not used)::

    v_t = v_{t-1} + a_t dt

``adaptive`` (the effective-mass form with ``d`` tuned while the run goes on)::

    v_t = v_{t-1} + (1 - d_t) a_t dt

where ``d_t`` holds the loop's pole near ``target``: an estimate ``c`` of the soil's
velocity stiffness (recursive least squares with forgetting on
``F_hat_t - F_hat_{t-1} = -c (v_{t-1} - v_{t-2})``, updated only when
``|v_{t-1} - v_{t-2}| > dv_min``, bounded to ``[c_min, c_max]``) gives
``G = (c + b) dt / m`` and ``d_goal = 1 - (1 - target) / G``, bounded to
``[d_min, d_max]``; ``d_t`` moves towards ``d_goal`` by at most ``d_rate * dt`` per scan.
``d_t`` and ``c`` are written every scan (signals ``d`` and ``c_s_est``).

With the soil's velocity stiffness ``c_s`` (-dF_hat/dv, N s/m) and ``g = c_s dt / m``,
the loop through the testbed (one scan of delay) is stable for the paper's form only
when ``0 < g < 2 (1 - d)`` and for the effective-mass form when ``(1 - d) g < 2``
(see ``docs/blocks-damping.md``, ``hilsplc stability`` and :mod:`hilsplc.analysis.stability`):
against Toyoura sand at 0.1 s, ``g`` is 15-25, so Eq. 3 read literally with d = 0.994
diverges, while the effective-mass form is overdamped. All forms are kept; the station
chooses.

Before the first scan ``v_{t-1} = v_{t-2} = v0``. A velocity that is not finite faults the run
(FaultError): when an input (``F_hat``, a load, a force) was not finite on the way in, naming that
port (the executive then names the signal and the component that wrote it), else "the loop
diverged" (every input was finite).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

from hilsplc.contract.component import Block, Context, Ports
from hilsplc.contract.params import Param
from hilsplc.errors import FaultError

FORMS = ("paper", "effective_mass", "viscous", "adaptive")

_PAPER, _EFFECTIVE_MASS, _VISCOUS, _ADAPTIVE = range(4)


def damped_velocity(form: int, v1: float, v2: float, a: float, dt: float, d: float) -> float:
    """One velocity step of a damping form (module docstring), shared by every block that integrates
    a velocity the paper's way (``hils.dynamics``, ``rover.body``).

    ``form`` is an index into :data:`FORMS` (:func:`form_index`); ``v1``, ``v2`` are ``v_{t-1}``,
    ``v_{t-2}``, ``a`` the acceleration of this scan, ``dt`` the period and ``d`` the damping
    coefficient. The adaptive form is the effective-mass step with its ``d_t``: pass
    ``form_index("effective_mass")`` and ``d_t``.
    """
    if form == _PAPER:
        return v1 + a * dt - d * (v1 - v2)
    if form == _VISCOUS:
        return v1 + a * dt
    return v1 + (1.0 - d) * a * dt


def net_force(image: Sequence[float], f: float, loads: Sequence[int], forces: Sequence[int]) -> float:
    """``f`` less the signals at the slots ``loads`` and plus those at ``forces`` (in that order), as
    every block that integrates a velocity takes its loads and forces."""
    for i in loads:
        f -= image[i]
    for i in forces:
        f += image[i]
    return f


def form_index(form: str) -> int:
    """The index of a damping form's name in :data:`FORMS` (ValueError for an unknown name)."""
    return FORMS.index(form)


def _distinct(names: tuple[str, ...]) -> str | None:
    return "names must not repeat" if len(set(names)) != len(names) else None


def _below_one(x: float) -> str | None:
    return None if x < 1.0 else f"must be below 1 (a pole inside the unit circle), got {x}"


class Dynamics(Block):
    """Vehicle dynamics of the paper: F_t = F_hat - F_D - F_vir, a = F_t/m, v by Eq. 3 or another damping form."""

    TYPE = "hils.dynamics"
    PARAMS: ClassVar[tuple[Param, ...]] = (
        Param("m", unit="kg", default=10.0, minimum=0.0, exclusive_minimum=True, tunable=True,
              doc="mass of the moving frame"),
        Param("F_D", unit="N", default=4.33, tunable=True, doc="constant resistance of the slide guide"),
        Param("d", unit="1", default=0.994, minimum=0.0, maximum=1.0, tunable=True,
              doc="damping coefficient (adaptive: its initial value; tuned online, the d it moves on from)"),
        # no default: Eq. 3 verbatim (form: paper) diverges against a stiff soil (hilsplc stability),
        # so a station must say which form it drives the rig with
        Param("form", "choice", choices=FORMS,
              doc="paper: Eq. 3 verbatim; effective_mass: v += (1-d) a dt; viscous: v += a dt with "
                  "the damper b alone; adaptive: effective_mass with d tuned online"),
        Param("v0", unit="m/s", default=0.0, doc="initial velocity (v_{t-1} = v_{t-2} = v0)"),
        Param("loads", "names", default=("F_vir",), check=_distinct,
              doc="signals [N] subtracted from F_t: virtual traction loads (Eq. 6), obstacles"),
        Param("forces", "names", default=(), check=_distinct,
              doc="signals [N] added to F_t: external disturbances"),
        Param("b", unit="N*s/m", default=0.0, tunable=True,
              doc="virtual viscous damper: F_t -= b v_{t-1} (every form; shifts the equilibrium by b v)"),
        Param("record_d", "bool", default=False,
              doc="also write the signal d for the non-adaptive forms (adaptive always writes d, c_s_est)"),
        # adaptive form
        Param("target", unit="1", default=0.0, minimum=0.0, check=_below_one,
              doc="adaptive: the loop pole to hold, in [0, 1) (0: deadbeat)"),
        Param("tau_target", unit="s", default=None, nullable=True, minimum=0.0, exclusive_minimum=True,
              doc="adaptive: closed-loop time constant instead of target (target = exp(-dt/tau_target))"),
        Param("d_min", unit="1", default=0.9, minimum=0.0, maximum=1.0,
              doc="adaptive: lowest d (0.9: a virtual mass of at least 10 m, see docs/blocks-damping.md)"),
        Param("d_max", unit="1", default=0.999, minimum=0.0, maximum=1.0, doc="adaptive: highest d"),
        Param("d_rate", unit="1/s", default=0.1, minimum=0.0, exclusive_minimum=True,
              doc="adaptive: largest change of d per second"),
        Param("c_min", unit="N*s/m", default=10.0, minimum=0.0, exclusive_minimum=True,
              doc="adaptive: lowest soil velocity stiffness estimate"),
        Param("c_max", unit="N*s/m", default=1e5, minimum=0.0, exclusive_minimum=True,
              doc="adaptive: highest soil velocity stiffness estimate"),
        Param("c_s0", unit="N*s/m", default=None, nullable=True, minimum=0.0, exclusive_minimum=True,
              doc="adaptive: initial estimate (default: the value for which d is already at target)"),
        Param("dv_min", unit="m/s", default=1e-4, minimum=0.0, exclusive_minimum=True,
              doc="adaptive: update the estimate only when |v_{t-1} - v_{t-2}| exceeds this"),
        Param("T_window", unit="s", default=0.1, minimum=0.0,
              doc="adaptive: span of the differences: over N = max(1, round(T_window/dt)) scans"),
        Param("adapt_after", unit="s", default=0.5, minimum=0.0,
              doc="adaptive: no estimator update before this scan time (the force step when the wheel starts)"),
        Param("T_forget", unit="s", default=5.0, minimum=0.0, exclusive_minimum=True,
              doc="adaptive: memory of the estimator (forgetting factor exp(-dt/T_forget) per update)"),
    )

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Context):
        super().__init__(name, params, ctx)
        written = {"F_hat", "F_t", "a", "v"}
        if self._writes_d():
            written.add("d")
        if params["form"] == "adaptive":
            written.add("c_s_est")
        both = set(params["loads"]) & set(params["forces"])
        if both or written & (set(params["loads"]) | set(params["forces"])):
            raise ValueError(f"loads and forces must be distinct signals other than {', '.join(sorted(written))} "
                             f"(got loads {list(params['loads'])}, forces {list(params['forces'])})")
        if params["form"] == "adaptive":
            if params["d_min"] > params["d_max"]:
                raise ValueError(f"d_min ({params['d_min']}) must not exceed d_max ({params['d_max']})")
            if params["c_min"] > params["c_max"]:
                raise ValueError(f"c_min ({params['c_min']}) must not exceed c_max ({params['c_max']})")

    def _writes_d(self) -> bool:
        return self.params["form"] == "adaptive" or bool(self.params["record_d"])

    def ports(self) -> Ports:
        reads = {"F_hat": "N"}
        reads.update({n: "N" for n in self.params["loads"]})
        reads.update({n: "N" for n in self.params["forces"]})
        writes = {"F_t": "N", "a": "m/s^2", "v": "m/s"}
        if self._writes_d():
            writes["d"] = "1"
        if self.params["form"] == "adaptive":
            writes["c_s_est"] = "N*s/m"
        return Ports(reads=reads, writes=writes)

    def on_bind(self) -> None:
        s = self.slot
        self._i_fhat = s["F_hat"]
        self._i_loads = tuple(s[n] for n in self.params["loads"])
        self._i_forces = tuple(s[n] for n in self.params["forces"])
        self._i_ft, self._i_a, self._i_v = s["F_t"], s["a"], s["v"]
        self._i_d = s.get("d", -1)
        self._i_c = s.get("c_s_est", -1)
        p = self.params
        self._m, self._fd, self._d, self._dt, self._b = p["m"], p["F_D"], p["d"], self.ctx.period, p["b"]
        self._form = FORMS.index(p["form"])
        dt = self._dt
        if self._form == _ADAPTIVE:
            target = p["target"] if p["tau_target"] is None else math.exp(-dt / p["tau_target"])
            self._one_minus_p = 1.0 - target
            self._d_min, self._d_max = p["d_min"], p["d_max"]
            self._step = p["d_rate"] * dt
            self._c_min, self._c_max = p["c_min"], p["c_max"]
            self._dv_min = p["dv_min"]
            self._t_adapt = p["adapt_after"]
            self._n_win = max(1, int(round(p["T_window"] / dt)))
            self._lam = math.exp(-dt / p["T_forget"])
            self._p0 = 1.0 / (p["dv_min"] * p["dv_min"])  # prior worth one sample at the threshold
            self._m_over_dt = p["m"] / dt

    def on_tune(self, name: str, value: float) -> None:
        """m, F_D, d and b take effect from the next scan on; the velocity history is kept. The
        adaptive form takes a tuned ``d`` (bounded to ``[d_min, d_max]``) as the d it moves on from."""
        if name == "m":
            self._m = value
            if self._form == _ADAPTIVE:
                self._m_over_dt = value / self._dt
        elif name == "F_D":
            self._fd = value
        elif name == "b":
            self._b = value
        elif name == "d":
            self._dd = min(max(value, self._d_min), self._d_max) if self._form == _ADAPTIVE else value

    def initial_estimate(self) -> float:
        """The adaptive form's initial c_s estimate [N s/m]: ``c_s0``, or the stiffness for which
        the initial ``d`` already puts the pole at the target: ``(1 - target) m / ((1 - d) dt) - b``,
        bounded to ``[c_min, c_max]``."""
        p = self.params
        if p["c_s0"] is not None:
            c = p["c_s0"]
        else:
            one_minus_d = 1.0 - min(max(p["d"], p["d_min"]), p["d_max"])
            c = (self._one_minus_p * self._m_over_dt / one_minus_d - self._b) if one_minus_d > 0.0 else p["c_max"]
        return min(max(c, p["c_min"]), p["c_max"])

    def reset(self) -> None:
        p = self.params
        self._v1 = self._v2 = p["v0"]
        self.image[self._i_v] = self._v1
        self.image[self._i_ft] = self.image[self._i_a] = 0.0
        if self._form == _ADAPTIVE:
            self._dd = min(max(p["d"], self._d_min), self._d_max)
            self._c = self.initial_estimate()
            self._P = self._p0
            # F_hat_{t-N..t-1} and v_{t-1-N..t-2} (ring buffers; NaN: not yet seen)
            self._f_ring = [math.nan] * self._n_win
            self._v_ring = [math.nan] * self._n_win
            self._k_ring = 0
            self.image[self._i_c] = self._c
        else:
            self._dd = p["d"]
        if self._i_d >= 0:
            self.image[self._i_d] = self._dd

    def update(self, t: float) -> None:
        img = self.image
        f_hat = img[self._i_fhat]
        v1 = self._v1
        f_t = f_hat - self._fd
        if self._b:
            f_t -= self._b * v1
        f_t = net_force(img, f_t, self._i_loads, self._i_forces)
        a = f_t / self._m
        form = self._form
        if form == _ADAPTIVE:
            v = damped_velocity(_EFFECTIVE_MASS, v1, self._v2, a, self._dt, self._adapt(t, f_hat, v1))
        else:
            v = damped_velocity(form, v1, self._v2, a, self._dt, self._dd)
        if v - v != 0.0:  # inf or NaN: an input that is not finite, or the loop diverged
            self._not_finite(v, f_hat)
        self._v2 = v1
        self._v1 = v
        img[self._i_ft] = f_t
        img[self._i_a] = a
        img[self._i_v] = v
        if self._i_d >= 0:
            img[self._i_d] = self._dd

    def _not_finite(self, v: float, f_hat: float) -> None:
        """The rare branch of a velocity that is not finite: an input that was not finite on the way in
        (named by its port; the executive names its writer), else the loop diverged."""
        img = self.image
        ports = [("F_hat", self._i_fhat), *zip(self.params["loads"], self._i_loads),
                 *zip(self.params["forces"], self._i_forces)]
        for port, i in ports:
            x = img[i]
            if x - x != 0.0:
                raise FaultError(f"input {port} is {x!r} (not finite on the way in); v = {v}",
                                 component=f"blocks.{self.name}")
        raise FaultError(f"velocity is not finite (v = {v}, F_hat = {f_hat}, every input finite): the loop "
                         "diverged; see 'hilsplc stability'", component=f"blocks.{self.name}")

    def _adapt(self, t: float, f_hat: float, v1: float) -> float:
        """One step of the estimator and of the d schedule; returns the d of this scan."""
        # over the window of N scans: df = F_t - F_{t-N}, dv = v_{t-1} - v_{t-1-N} (N = 1: the
        # brief's dF_t = -c (v_{t-1} - v_{t-2})); NaN until N scans were seen: no update
        k = self._k_ring
        fr, vr = self._f_ring, self._v_ring
        df = f_hat - fr[k]
        dv = v1 - vr[k]
        fr[k] = f_hat
        vr[k] = v1
        k += 1
        self._k_ring = 0 if k == self._n_win else k
        c = self._c
        ok = False
        if t >= self._t_adapt:
            # a sample counts when v moved enough and its own ratio -df/dv lies in [c_min, c_max]
            # (anything else is not the soil's answer to dv, e.g. the force step of a starting wheel)
            if dv > self._dv_min:
                ok = self._c_min * dv <= -df <= self._c_max * dv
            elif dv < -self._dv_min:
                ok = self._c_max * dv <= -df <= self._c_min * dv
        if ok:
            # scalar RLS on df = phi * c with phi = -dv, forgetting factor lam
            lam, P = self._lam, self._P
            phi = -dv
            k = P * phi / (lam + phi * P * phi)
            c += k * (df - phi * c)
            c = self._c_min if c < self._c_min else (self._c_max if c > self._c_max else c)
            P = (P - k * phi * P) / lam
            self._P = P if P < self._p0 else self._p0
            self._c = c
            self.image[self._i_c] = c
        stiff = c + self._b
        if stiff > 0.0:
            goal = 1.0 - self._one_minus_p * self._m_over_dt / stiff
        else:
            goal = self._d_max  # no restoring stiffness: hold the heaviest virtual mass allowed
        goal = self._d_min if goal < self._d_min else (self._d_max if goal > self._d_max else goal)
        d = self._dd
        step = self._step
        if goal > d + step:
            d += step
        elif goal < d - step:
            d -= step
        else:
            d = goal
        self._dd = d
        return d

    @property
    def damping(self) -> float:
        """The d in use (adaptive: of the last scan)."""
        return self._dd


BLOCKS = [Dynamics]

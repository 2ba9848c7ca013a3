"""The linear model of the HILS loop, one scan of delay, for each damping form of ``hils.dynamics``.

Contract: plain functions of the loop gain ``g``, the damper gain ``beta`` and the form's
setting; no station, no soil, no I/O. Poles, spectral radius, stable range and critical
damping of each form; :mod:`.lags` extends the model with the rig's lags.

The loop: at scan ``k`` the force sensor reads ``F_hat_k``, the dynamics block computes
``v_k``, the carriage follows ``v_k`` until the next scan, the soil answers. Linearised
around the operating point, ``F_hat ~ F* - c_s (v - v*)`` with the soil's *velocity
stiffness* ``c_s = -dF_hat/dv`` [N s/m]. The basic model has **one scan of delay** (the
force of scan ``k`` answers the velocity commanded at scan ``k-1``) and neglects the servo
and force lags. With ``g = c_s dt / m`` (loop gain) and ``beta = b dt / m`` (the virtual
damper's), ``G = g + beta``, the deviations obey

    paper:           v_k = v_{k-1} - G v_{k-1} - d (v_{k-1} - v_{k-2})
                     z^2 - (1 - d - G) z - d = 0
    effective_mass:  v_k = v_{k-1} - (1 - d) G v_{k-1}
                     z = 1 - (1 - d) G
    viscous:         v_k = v_{k-1} - G v_{k-1}           (Newton's law; b in G)
                     z = 1 - G
    adaptive:        the effective-mass form at the d it settles to,
                     d = clip(1 - (1 - target) / G_est, d_min, d_max)

Stability (all poles inside the unit circle; Jury's test for the quadratic):

    paper:           0 < G < 2 (1 - d), i.e. d < 1 - G/2 (needs G < 2 for some d in [0, 1])
    effective_mass:  0 < (1 - d) G < 2, i.e. 1 - 2/G < d < 1 (G > 0)
    viscous:         0 < G < 2, i.e. -c_s < b < 2 m / dt - c_s
    adaptive:        with an estimate c_est of c_s (b = 0): z = 1 - (1 - target) c_s / c_est,
                     stable iff c_est > (1 - target) c_s / 2

Critical damping:

    paper:           a repeated real pole needs (1 - d - G)^2 + 4 d = 0, i.e.
                     d = -(1 - sqrt G)^2 <= 0 (pole 1 - sqrt G): never inside d in (0, 1];
                     for d in [0, 1] the spectral radius is smallest at d = 0 (|1 - G|)
    effective_mass:  deadbeat (z = 0) at d = 1 - 1/G
    viscous:         deadbeat at G = 1, i.e. b = m / dt - c_s
    adaptive:        deadbeat when target = 0 and c_est = c_s (d = 1 - 1/G)

The derivations are in ``docs/blocks-damping.md``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FORMS = ("paper", "effective_mass", "viscous", "adaptive")
TUNED = {"paper": "d", "effective_mass": "d", "viscous": "b", "adaptive": "d"}
"""The parameter whose stable range and critical value are reported, per form."""


def loop_gain(c_s: float, dt: float, m: float) -> float:
    """``g = c_s dt / m``: the velocity change per scan, per unit velocity error, of Newton's law."""
    return c_s * dt / m


def damper_gain(b: float, dt: float, m: float) -> float:
    """``beta = b dt / m`` for the virtual damper ``b`` [N s/m]."""
    return b * dt / m


def adaptive_d(G_est: float, target: float = 0.0, d_min: float = 0.9, d_max: float = 0.999) -> float:
    """The d the adaptive form holds for an estimated total gain ``G_est = (c_est + b) dt / m``:
    ``1 - (1 - target) / G_est`` bounded to ``[d_min, d_max]`` (``d_max`` when ``G_est <= 0``)."""
    if G_est <= 0.0:
        return d_max
    return min(max(1.0 - (1.0 - target) / G_est, d_min), d_max)


def char_poly(form: str, g: float, d: float = 0.0, beta: float = 0.0, **adaptive: float) -> np.ndarray:
    """Coefficients (highest power first) of the closed-loop characteristic polynomial in z.

    Poles at z = 0 that only stand for the delay are left out: the paper form is of
    second order (state v_{k-1}, v_{k-2}), the others of first. For ``adaptive`` the
    keyword arguments ``target``, ``d_min``, ``d_max`` and ``g_est`` (the estimated loop
    gain, default ``g``: a converged estimate) give the d it holds.
    """
    G = g + beta
    if form == "paper":
        return np.array([1.0, -(1.0 - d - G), -d])
    if form == "effective_mass":
        return np.array([1.0, -(1.0 - (1.0 - d) * G)])
    if form == "viscous":
        return np.array([1.0, -(1.0 - G)])
    if form == "adaptive":
        g_est = adaptive.get("g_est", g)
        dd = adaptive_d(g_est + beta, adaptive.get("target", 0.0), adaptive.get("d_min", 0.9),
                        adaptive.get("d_max", 0.999))
        return char_poly("effective_mass", g, dd, beta)
    raise ValueError(f"unknown form {form!r} (forms: {', '.join(FORMS)})")


def poles(form: str, g: float, d: float = 0.0, beta: float = 0.0, **adaptive: float) -> np.ndarray:
    """Closed-loop poles (complex array) of ``form`` at loop gain ``g``, damping ``d`` and
    damper gain ``beta`` (see :func:`char_poly`)."""
    return np.roots(char_poly(form, g, d, beta, **adaptive)).astype(complex)


def spectral_radius(form: str, g: float, d: float = 0.0, beta: float = 0.0, **adaptive: float) -> float:
    """Largest pole magnitude; the loop is stable when it is below 1."""
    return float(max(abs(poles(form, g, d, beta, **adaptive))))


@dataclass(frozen=True)
class Interval:
    """An open interval ``(lo, hi)`` of a tuning parameter, clipped to its domain; ``empty`` when none."""

    lo: float
    hi: float
    lo_closed: bool = False
    hi_closed: bool = False

    @property
    def empty(self) -> bool:
        return not (self.lo < self.hi or (self.lo == self.hi and self.lo_closed and self.hi_closed))

    def __contains__(self, x: float) -> bool:
        if self.empty:
            return False
        above = x >= self.lo if self.lo_closed else x > self.lo
        below = x <= self.hi if self.hi_closed else x < self.hi
        return above and below

    def text(self, fmt: str = ".4g", scale: float = 1.0) -> str:
        if self.empty:
            return "none"
        lo, hi = self.lo * scale, self.hi * scale
        return (f"{'[' if self.lo_closed else '('}{format(lo, fmt)}, {format(hi, fmt)}"
                f"{']' if self.hi_closed else ')'}")

    def as_list(self, scale: float = 1.0) -> list[float] | None:
        return None if self.empty else [self.lo * scale, self.hi * scale]


EMPTY = Interval(0.0, 0.0)


def stable_range(form: str, g: float, d: float = 0.0, beta: float = 0.0) -> Interval:
    """The stable values of the form's tuning parameter, the others held.

    ``paper``, ``effective_mass``, ``adaptive``: d within its domain [0, 1] (for
    ``adaptive`` the d it would have to hold: the same as the effective-mass form);
    ``viscous``: ``beta`` (multiply by m / dt for b), unbounded domain.
    """
    G = g + beta
    if form == "paper":
        # Jury: |d| < 1, P(1) = G > 0, P(-1) = 2 (1 - d) - G > 0
        if G <= 0.0:
            return EMPTY
        hi = 1.0 - G / 2.0
        if hi <= 0.0:
            return EMPTY
        return Interval(0.0, hi, lo_closed=True)
    if form in ("effective_mass", "adaptive"):
        if G <= 0.0:
            return EMPTY
        return Interval(max(0.0, 1.0 - 2.0 / G), 1.0, lo_closed=1.0 - 2.0 / G < 0.0)
    if form == "viscous":
        return Interval(-g, 2.0 - g)
    raise ValueError(f"unknown form {form!r}")


@dataclass(frozen=True)
class Critical:
    """The critically damped setting of a form's tuning parameter.

    ``value``: the parameter (d, or beta for viscous; multiply by m/dt for b) giving the
    deadbeat / repeated real pole, or None if there is none; ``pole``: that pole;
    ``in_domain``: whether ``value`` is an allowed setting (d in [0, 1]);
    ``best``: the allowed setting with the smallest spectral radius, and ``best_radius``.
    """

    value: float | None
    pole: float | None
    in_domain: bool
    best: float
    best_radius: float
    kind: str


def critical(form: str, g: float, d: float = 0.0, beta: float = 0.0) -> Critical:
    """Critical damping of ``form`` at loop gain ``g`` (others held): see the module docstring."""
    G = g + beta
    if form == "paper":
        # repeated root of z^2 - (1 - d - G) z - d: (1 - d - G)^2 + 4 d = 0
        #   d^2 + 2 (1 + G) d + (1 - G)^2 = 0  ->  d = -(1 +- sqrt G)^2; the one nearer 0
        if G < 0.0:
            value = pole = None
            in_dom = False
        else:
            value = -(1.0 - math.sqrt(G)) ** 2
            pole = 1.0 - math.sqrt(G)
            in_dom = value >= 0.0  # only G = 1, d = 0
        # within d in [0, 1] the radius grows with d (module docstring): best at d = 0
        return Critical(value, pole, in_dom, 0.0, spectral_radius("paper", g, 0.0, beta), "repeated real pole")
    if form in ("effective_mass", "adaptive"):
        if G <= 0.0:
            return Critical(None, None, False, 1.0, 1.0, "deadbeat")
        value = 1.0 - 1.0 / G
        in_dom = 0.0 <= value <= 1.0
        best = min(max(value, 0.0), 1.0)
        return Critical(value, 0.0, in_dom, best, spectral_radius("effective_mass", g, best, beta), "deadbeat")
    if form == "viscous":
        value = 1.0 - g
        return Critical(value, 0.0, True, value, 0.0, "deadbeat")
    raise ValueError(f"unknown form {form!r}")


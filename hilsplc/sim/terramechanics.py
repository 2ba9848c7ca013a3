"""Rigid wheel on soft soil: the Wong-Reece / Bekker equations.

Contract: pure functions of a :class:`WheelGeometry`, :class:`SoilParams`, slip and sinkage
or load; no state, no tables, no scan. :func:`wheel_forces` evaluates the resultants at a
sinkage, :func:`steady_state` solves the sinkage that carries a load and returns the steady
(h, DP, T), vectorised over slips and loads. ValueError for arguments outside the model.
The tables the scan loop reads are built from :func:`steady_state` in :mod:`.soil`.

Model (see ``shared/notes/physics.md`` section 3). All quantities SI: m, N, N m, Pa, rad.

Angles are measured from the vertical below the axle, positive towards the direction of
travel. With sinkage ``h``:

* entry angle     ``theta_f = acos(1 - h/r)``
* exit angle      ``theta_r = -acos(1 - kappa(|s|) h / r)``,
  ``kappa(s) = k2 s^2 + k1 s + k0`` (Toyoura fit 2.1033, -1.9494, 0.8151; kappa = 0 is
  classic Wong-Reece with ``theta_r = 0``)
* max-stress angle ``theta_m = (a0 + a1 |s|) theta_f``

Normal stress (Wong-Reece front, Ishigami's rear region), clipped at 0:

* front ``theta_m..theta_f``: ``sigma = k_eq (cos theta - cos theta_f)^n``
* rear ``theta_r..theta_m``:
  ``sigma = k_eq [cos(theta_f - (theta - theta_r)(theta_f - theta_m)/(theta_m - theta_r)) - cos theta_f]^n``
* Reece form ``k_eq = (c k'_c + rho g b k'_phi) (r/b)^n``

Shear (Janosi-Hanamoto): ``j = r [(theta_f - theta) - lambda (sin theta_f - sin theta)]``,
``tau = (c + sigma tan phi)(1 - exp(-|j|/K)) sign(j)``, where ``lambda = v/(r omega)`` is
``1 - s`` when driving (s >= 0) and ``1/(1 + s)`` when braking (s < 0).

Resultants over ``theta_r..theta_f`` (Gauss-Legendre on each side of the kink at theta_m):

* ``W  = r b Int(sigma cos theta + tau sin theta)``  normal load carried [N]
* ``DP = r b Int(tau cos theta - sigma sin theta)``  drawbar pull [N], + along travel
* ``T  = r^2 b Int(tau)``                            driving torque [N m]

A direct solve costs about half a millisecond per point, far too slow for the scan loop:
:mod:`.soil` precomputes it over slip at the station's load.

Only numpy is used (no scipy): quadrature nodes come from ``numpy.polynomial.legendre``,
the sinkage root is found by vectorised bisection.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

__all__ = [
    "DEFAULT_NODES", "SINKAGE_MAX_FRACTION", "SoilParams", "WheelGeometry", "slip_ratio", "steady_state",
    "wheel_forces",
]

DEFAULT_NODES = 8
"""Gauss-Legendre nodes per segment (theta_r..theta_m and theta_m..theta_f); 8 matches 64 to ~5 digits."""

SINKAGE_MAX_FRACTION = 0.9
"""The sinkage solve brackets h in (0, SINKAGE_MAX_FRACTION * r)."""

_MIN_FORWARD = 1e-6
# Braking: lambda = 1/(1 + s) is infinite for a locked wheel (s = -1); 1 + s is floored at this
# value, i.e. lambda <= 1e6, which already saturates the shear (|j| >> K) everywhere but at theta_f.


@dataclass(frozen=True)
class SoilParams:
    """Terramechanics parameters of a soil. Defaults are Toyoura sand (Ishigami 2007 lineage).

    ``k_c`` and ``k_phi`` are the dimensionless moduli of Reece's form. ``K`` is the shear
    deformation modulus, better seen as a calibration parameter (0.0283 m here, 0.07 m in
    another version of the same data). ``kappa`` holds (k2, k1, k0) of the exit-angle fit
    ``kappa(|s|) = k2 s^2 + k1 s + k0``; ``(0, 0, 0)`` gives classic Wong-Reece (theta_r = 0).
    """

    c: float = 0.0            # cohesion [Pa]
    phi_deg: float = 38.0     # internal friction angle [deg]
    n: float = 1.703          # sinkage exponent [-]
    k_c: float = 0.0          # k'_c, Reece form [-]
    k_phi: float = 122.7      # k'_phi, Reece form [-]
    rho: float = 1490.0       # bulk density [kg/m^3]
    K: float = 0.0283         # shear deformation modulus [m]
    a0: float = 0.40          # theta_m / theta_f at s = 0 [-]
    a1: float = 0.15          # slope of theta_m / theta_f in |s| [-]
    kappa: tuple[float, float, float] = (2.1033, -1.9494, 0.8151)  # exit-angle fit in |s|: k2 s^2 + k1 s + k0
    g: float = 9.81           # gravity [m/s^2]

    def __post_init__(self) -> None:
        if not 0.0 <= self.phi_deg < 90.0:
            raise ValueError(f"SoilParams: phi_deg must be in [0, 90), got {self.phi_deg}")
        for name in ("n", "K"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"SoilParams: {name} must be > 0, got {getattr(self, name)}")
        for name in ("c", "k_c", "k_phi", "rho", "g"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"SoilParams: {name} must be >= 0, got {getattr(self, name)}")
        if len(self.kappa) != 3:
            raise ValueError(f"SoilParams: kappa must be (k2, k1, k0), got {self.kappa!r}")

    def kappa_at(self, s: float) -> float:
        """Exit-angle coefficient kappa(|s|) [-] (theta_r = -acos(1 - kappa h / r))."""
        a = abs(s)
        k2, k1, k0 = self.kappa
        return (k2 * a + k1) * a + k0


@dataclass(frozen=True)
class WheelGeometry:
    """Rigid cylindrical wheel: radius ``r`` [m] and width ``b`` [m], both > 0."""

    r: float
    b: float

    def __post_init__(self) -> None:
        if not (self.r > 0.0 and self.b > 0.0):
            raise ValueError(f"WheelGeometry: r and b must be > 0, got r={self.r}, b={self.b}")


def slip_ratio(v: float, r_omega: float, eps: float = 1e-9) -> float:
    """Unified slip ratio in [-1, 1] from travel velocity ``v`` and rim speed ``r_omega`` [m/s].

    * driving (``r_omega >= v``): ``s = (r_omega - v) / r_omega``, in [0, 1]
      (0 = pure rolling, 1 = spinning in place);
    * braking (``v > r_omega``): ``s = (r_omega - v) / v``, in [-1, 0) (-1 = locked, skidding);
    * both ``|v|`` and ``|r_omega|`` below ``eps`` -> 0.

    The result is clamped to [-1, 1], which covers a wheel turning against its travel
    (e.g. spinning forwards while pushed backwards gives 1).

    Negative travel: slip describes relative motion, so it is unchanged when both ``v`` and
    ``r_omega`` change sign; the frame is mirrored when ``v + r_omega < 0``. Forces from
    :func:`wheel_forces` are then along that mirrored direction: a caller reversing
    multiplies DP and T by -1. The slip jumps from 1 to -1 at ``v = -r_omega`` (a wheel turning
    against its travel is both "beyond spinning" and "beyond locked"); the soil's force there,
    continuous, is :func:`hilsplc.sim.soil.make_soil_at`'s.
    """
    if abs(v) < eps and abs(r_omega) < eps:
        return 0.0
    if v + r_omega < 0.0:
        v, r_omega = -v, -r_omega
    # Now r_omega >= |v| when driving and v >= |r_omega| when braking: no zero divisor.
    if r_omega >= v:
        s = (r_omega - v) / r_omega
    else:
        s = (r_omega - v) / v
    return max(-1.0, min(1.0, s))


@lru_cache(maxsize=16)
def _gauss_legendre(nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes mapped to [0, 1] and weights for [0, 1] (sum 1)."""
    if nodes < 1:
        raise ValueError(f"nodes must be >= 1, got {nodes}")
    x, w = np.polynomial.legendre.leggauss(nodes)
    u, wu = 0.5 * (x + 1.0), 0.5 * w
    u.flags.writeable = False
    wu.flags.writeable = False
    return u, wu


def _resultants(geom: WheelGeometry, soil: SoilParams, s: np.ndarray | float, h: np.ndarray | float,
                nodes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised (W, DP, T) for broadcastable arrays of slip ``s`` in [-1, 1] and sinkage ``h``.

    No argument checks: ``h`` is clipped to [0, r], ``s`` is trusted. Shapes broadcast;
    the quadrature adds a trailing node axis that is summed away.
    """
    s_arr, h_arr = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(h, dtype=float))
    r, b = geom.r, geom.b
    u, wu = _gauss_legendre(nodes)
    a = np.abs(s_arr)

    cos_f = 1.0 - np.clip(h_arr / r, 0.0, 1.0)
    theta_f = np.arccos(cos_f)
    k2, k1, k0 = soil.kappa
    kappa = (k2 * a + k1) * a + k0
    theta_r = -np.arccos(np.clip(1.0 - kappa * (1.0 - cos_f), -1.0, 1.0))
    theta_m = np.clip((soil.a0 + soil.a1 * a) * theta_f, theta_r, theta_f)
    lam = np.where(s_arr >= 0.0, 1.0 - s_arr, 1.0 / np.maximum(1.0 + s_arr, _MIN_FORWARD))

    # Trailing node axis. Rear nodes first (theta_r..theta_m), then front (theta_m..theta_f).
    tf, tr, tm, lm, cf = (x[..., None] for x in (theta_f, theta_r, theta_m, lam, cos_f))
    theta = np.concatenate((tr + (tm - tr) * u, tm + (tf - tm) * u), axis=-1)
    weight = np.concatenate(((tm - tr) * wu, (tf - tm) * wu), axis=-1)
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    # Rear region: Ishigami maps theta_r..theta_m onto theta_f..theta_m (zero stress at exit,
    # continuous at theta_m): (theta - theta_r)/(theta_m - theta_r) is the node position u.
    cos_equiv = np.concatenate((np.cos(tf - (tf - tm) * u), cos_t[..., nodes:]), axis=-1)

    k_eq = (soil.c * soil.k_c + soil.rho * soil.g * b * soil.k_phi) * (r / b) ** soil.n
    sigma = k_eq * np.maximum(cos_equiv - cf, 0.0) ** soil.n
    j = r * ((tf - theta) - lm * (np.sin(tf) - sin_t))
    tau = (soil.c + sigma * math.tan(math.radians(soil.phi_deg))) * -np.expm1(-np.abs(j) / soil.K) * np.sign(j)

    W = r * b * np.sum(weight * (sigma * cos_t + tau * sin_t), axis=-1)
    DP = r * b * np.sum(weight * (tau * cos_t - sigma * sin_t), axis=-1)
    T = r * r * b * np.sum(weight * tau, axis=-1)
    return W, DP, T


def _check_slip(s: float) -> None:
    if not -1.0 <= s <= 1.0:
        raise ValueError(f"slip must be in [-1, 1], got {s}")


def wheel_forces(geom: WheelGeometry, soil: SoilParams, s: float, h: float, *,
                 nodes: int = DEFAULT_NODES) -> tuple[float, float, float]:
    """Forces on the wheel at slip ``s`` [-] and sinkage ``h`` [m], evaluated directly.

    Returns ``(W, DP, T)``: the normal load the soil supports [N], drawbar pull [N]
    (positive along the travel direction) and the soil's resisting torque the motor must
    supply [N m] (positive for driving).

    ``s`` must be in [-1, 1] and ``h`` in [0, r]; ``h = 0`` gives zeros. The shear
    displacement uses ``lambda = v/(r omega)`` in
    ``j = r [(theta_f - theta) - lambda (sin theta_f - sin theta)]``: ``lambda = 1 - s``
    when driving (s >= 0) and ``lambda = 1/(1 + s)`` when braking (s < 0), both from the
    definition of :func:`slip_ratio`; for a locked wheel (s = -1) lambda is capped at 1e6.
    ``nodes`` is the Gauss-Legendre count on each of the two segments split at theta_m.
    """
    _check_slip(s)
    if not 0.0 <= h <= geom.r:
        raise ValueError(f"sinkage h must be in [0, r={geom.r}] m, got {h}")
    W, DP, T = _resultants(geom, soil, s, h, nodes)
    return float(W), float(DP), float(T)


def _cannot_carry(geom: WheelGeometry, W: float, s: float, W_max: float) -> ValueError:
    return ValueError(
        f"wheel r={geom.r} m, b={geom.b} m cannot carry W={W:g} N at slip {s:g}: the soil "
        f"supports at most {W_max:.4g} N at the sinkage limit h = {SINKAGE_MAX_FRACTION} r")




def steady_state(geom: WheelGeometry, soil: SoilParams, s: np.ndarray | float, W: np.ndarray | float, *,
                 nodes: int = DEFAULT_NODES, iterations: int = 44) -> tuple[Any, Any, Any]:
    """Steady state at slip ``s`` under load ``W`` [N]: ``(h [m], DP [N], T [N m])``.

    ``s`` and ``W`` broadcast (arrays of slips and loads give arrays of their shape; two
    scalars give three floats). The sinkage ``h`` is where the soil carries ``W``
    (``wheel_forces(...)[0] == W``), found by bisection on ``[0, 0.9 r]``: 44 halvings leave
    it within ``0.9 r / 2^44 ~ 5e-14 r`` of the root; DP and T are then evaluated at it.
    Raises ValueError if a slip is outside [-1, 1], a load is not finite and > 0, or the soil
    cannot carry a load before the sinkage reaches 0.9 r.
    """
    scalar = np.ndim(s) == 0 and np.ndim(W) == 0
    s, W = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(W, dtype=float))
    if not np.all((s >= -1.0) & (s <= 1.0)):
        raise ValueError(f"slip must be in [-1, 1], got {s[~((s >= -1.0) & (s <= 1.0))].ravel()[0]}")
    if not np.all(np.isfinite(W) & (W > 0.0)):
        raise ValueError(f"load W must be finite and > 0 N, got {W[~(np.isfinite(W) & (W > 0.0))].ravel()[0]}")
    h_max = SINKAGE_MAX_FRACTION * geom.r
    W_max = _resultants(geom, soil, s, h_max, nodes)[0]
    bad = ~(W_max >= W)
    if bad.any():
        i = np.flatnonzero(bad.ravel())[0]
        raise _cannot_carry(geom, float(W.ravel()[i]), float(s.ravel()[i]), float(W_max.ravel()[i]))
    lo = np.zeros(s.shape)
    hi = np.full(s.shape, h_max)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        below = _resultants(geom, soil, s, mid, nodes)[0] < W
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    h = 0.5 * (lo + hi)
    _, DP, T = _resultants(geom, soil, s, h, nodes)
    if scalar:
        return float(h), float(DP), float(T)
    return h, DP, T

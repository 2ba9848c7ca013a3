"""Rigid wheel on soft soil: Wong-Reece / Bekker terramechanics, and lookup tables for the scan.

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

A direct solve costs about half a millisecond, far too slow for the scan loop, so
:class:`SoilTable` precomputes (DP, h, T) over slip x load and interpolates in pure Python
(about a microsecond); :class:`SlipCurve` does the same at one fixed load.

Only numpy is used (no scipy): quadrature nodes come from ``numpy.polynomial.legendre``,
the scalar sinkage root is a Brent solver written here, the table uses vectorised bisection.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = [
    "DEFAULT_LOADS", "DEFAULT_NODES", "SlipCurve", "SoilParams", "SoilTable", "WheelGeometry",
    "default_slips", "slip_ratio", "solve", "static_sinkage", "wheel_forces",
]

DEFAULT_NODES = 8
"""Gauss-Legendre nodes per segment (theta_r..theta_m and theta_m..theta_f); 8 matches 64 to ~5 digits."""

DEFAULT_LOADS: tuple[float, ...] = tuple(float(w) for w in range(5, 155, 5))
"""Default load grid of a :class:`SoilTable` [N]: 5, 10, ..., 150 N."""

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
    multiplies DP and T by -1.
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


def _brent(f: Callable[[float], float], a: float, b: float, fa: float, fb: float,
           xtol: float, maxiter: int = 100) -> float:
    """Root of ``f`` in [a, b] given ``fa = f(a)``, ``fb = f(b)`` of opposite signs (Brent 1973).

    Inverse quadratic interpolation / secant steps, falling back to bisection, so it never
    leaves the bracket. Returns once the bracket is narrower than ~``2 xtol``.
    """
    if fa * fb > 0.0:
        raise ValueError("_brent: f(a) and f(b) must bracket a root")
    c, fc = b, fb
    d = e = b - a
    for _ in range(maxiter):
        if (fb > 0.0) == (fc > 0.0) and fb != 0.0 and fc != 0.0:
            c, fc = a, fa
            d = e = b - a
        if abs(fc) < abs(fb):
            a, b, c = b, c, b
            fa, fb, fc = fb, fc, fb
        tol = 2.0 * 2.2e-16 * abs(b) + 0.5 * xtol
        m = 0.5 * (c - b)
        if abs(m) <= tol or fb == 0.0:
            return b
        if abs(e) >= tol and abs(fa) > abs(fb):
            r_ba = fb / fa
            if a == c:                      # secant
                p, q = 2.0 * m * r_ba, 1.0 - r_ba
            else:                           # inverse quadratic interpolation
                q, r_bc = fa / fc, fb / fc
                p = r_ba * (2.0 * m * q * (q - r_bc) - (b - a) * (r_bc - 1.0))
                q = (q - 1.0) * (r_bc - 1.0) * (r_ba - 1.0)
            if p > 0.0:
                q = -q
            p = abs(p)
            if 2.0 * p < min(3.0 * m * q - abs(tol * q), abs(e * q)):
                e, d = d, p / q
            else:
                d = e = m
        else:
            d = e = m
        a, fa = b, fb
        b += d if abs(d) > tol else math.copysign(tol, m)
        fb = f(b)
    raise RuntimeError("_brent: no convergence")  # pragma: no cover - bisection fallback converges


def _check_load(W: float) -> None:
    if not (W >= 0.0 and math.isfinite(W)):
        raise ValueError(f"load W must be finite and >= 0 N, got {W}")


def _cannot_carry(geom: WheelGeometry, W: float, s: float, W_max: float) -> ValueError:
    return ValueError(
        f"wheel r={geom.r} m, b={geom.b} m cannot carry W={W:g} N at slip {s:g}: the soil "
        f"supports at most {W_max:.4g} N at the sinkage limit h = {SINKAGE_MAX_FRACTION} r")


def static_sinkage(geom: WheelGeometry, soil: SoilParams, s: float, W: float, *,
                   nodes: int = DEFAULT_NODES) -> float:
    """Sinkage ``h`` [m] at which the soil carries the load ``W`` [N] at slip ``s``.

    Solves ``wheel_forces(geom, soil, s, h)[0] == W`` for h in (0, 0.9 r] with Brent's
    method (bracket [0, 0.9 r], where W(0) = 0), to ~1e-10 r. ``W = 0`` gives 0.
    Raises ValueError if ``s`` is outside [-1, 1], ``W`` is negative, or the soil cannot
    carry ``W`` before the sinkage reaches 0.9 r.
    """
    _check_slip(s)
    _check_load(W)
    if W == 0.0:
        return 0.0
    h_max = SINKAGE_MAX_FRACTION * geom.r

    def residual(h: float) -> float:
        return float(_resultants(geom, soil, s, h, nodes)[0]) - W

    f_max = residual(h_max)
    if f_max < 0.0:
        raise _cannot_carry(geom, W, s, f_max + W)
    return _brent(residual, 0.0, h_max, -W, f_max, xtol=1e-10 * geom.r)


def solve(geom: WheelGeometry, soil: SoilParams, s: float, W: float, *,
          nodes: int = DEFAULT_NODES) -> tuple[float, float, float]:
    """Steady state at slip ``s`` under load ``W`` [N]: ``(h [m], DP [N], T [N m])``.

    ``h`` from :func:`static_sinkage`, then DP and T from :func:`wheel_forces` at that h.
    Raises ValueError as :func:`static_sinkage` does.
    """
    h = static_sinkage(geom, soil, s, W, nodes=nodes)
    _, DP, T = wheel_forces(geom, soil, s, h, nodes=nodes)
    return h, DP, T


def _solve_grid(geom: WheelGeometry, soil: SoilParams, s: np.ndarray, W: np.ndarray,
                nodes: int, iterations: int = 44) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised :func:`solve` for broadcastable ``s`` and ``W`` (W > 0) by bisection on h.

    44 halvings of [0, 0.9 r] leave h within 0.9 r / 2^44 ~ 5e-14 r of the root.
    """
    s, W = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(W, dtype=float))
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
    return h, DP, T


def default_slips() -> tuple[float, ...]:
    """Default slip grid: 125 points on [-1, 1], step 0.005 for |s| <= 0.1, 0.01 to 0.2, 0.025 beyond.

    Dense near 0 where DP(s) bends most (the shear saturates and kappa(|s|), theta_m(|s|)
    kink at s = 0, which is a node).
    """
    pos = ([0.005 * i for i in range(0, 21)] + [0.1 + 0.01 * i for i in range(1, 11)]
           + [0.2 + 0.025 * i for i in range(1, 33)])
    pos = [round(x, 10) for x in pos]
    return tuple([-x for x in reversed(pos[1:])] + pos)


def _axis(values: Sequence[float], name: str) -> tuple[float, ...]:
    axis = tuple(float(x) for x in values)
    if len(axis) < 2 or any(not b > a for a, b in zip(axis, axis[1:])):
        raise ValueError(f"{name} must hold at least 2 strictly increasing values, got {axis}")
    return axis


def _rows(a: np.ndarray) -> list[list[float]]:
    return [[float(x) for x in row] for row in a]


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


class SoilTable:
    """Precomputed steady (DP, h, T) over a grid of slip x load, for the scan loop.

    Lookups (:meth:`drawbar_pull`, :meth:`sinkage`, :meth:`torque`, :meth:`slope`) are
    bilinear interpolation in pure Python (``bisect`` on lists, no numpy): about a
    microsecond per call. Arguments outside the grid are clamped to it; they must not be
    NaN (NaN gives NaN). ``dp``, ``h``, ``t`` are read-only arrays of shape
    ``(len(slips), len(loads))`` for analysis. Build with :meth:`build`.
    """

    def __init__(self, slips: Sequence[float], loads: Sequence[float], dp: np.ndarray,
                 h: np.ndarray, t: np.ndarray, *, geom: WheelGeometry | None = None,
                 soil: SoilParams | None = None, nodes: int = DEFAULT_NODES) -> None:
        self._slips = _axis(slips, "slips")
        self._loads = _axis(loads, "loads")
        shape = (len(self._slips), len(self._loads))
        self._dp, self._h, self._t = (_frozen(x) for x in (dp, h, t))
        for name, arr in (("dp", self._dp), ("h", self._h), ("t", self._t)):
            if arr.shape != shape:
                raise ValueError(f"SoilTable: {name} has shape {arr.shape}, expected {shape}")
        self.geom, self.soil, self.nodes = geom, soil, nodes
        self._xs, self._ys = list(self._slips), list(self._loads)
        self._inv_dx = [1.0 / (b - a) for a, b in zip(self._xs, self._xs[1:])]
        self._inv_dy = [1.0 / (b - a) for a, b in zip(self._ys, self._ys[1:])]
        self._dp_rows, self._h_rows, self._t_rows = _rows(self._dp), _rows(self._h), _rows(self._t)

    @classmethod
    def build(cls, geom: WheelGeometry, soil: SoilParams = SoilParams(),
              slips: Sequence[float] | None = None, loads: Sequence[float] = DEFAULT_LOADS, *,
              nodes: int = DEFAULT_NODES) -> SoilTable:
        """Solve (h, DP, T) at every (slip, load) node; slips default to :func:`default_slips`.

        Slips must lie in [-1, 1] and loads be > 0 [N], both strictly increasing. Raises
        ValueError if some load cannot be carried (sinkage beyond 0.9 r). The default grid
        (125 x 30) builds in ~0.3 s.
        """
        slips = _axis(default_slips() if slips is None else slips, "slips")
        loads = _axis(loads, "loads")
        if slips[0] < -1.0 or slips[-1] > 1.0:
            raise ValueError(f"slips must lie in [-1, 1], got {slips[0]}..{slips[-1]}")
        if loads[0] <= 0.0:
            raise ValueError(f"loads must be > 0 N, got {loads[0]}")
        h, dp, t = _solve_grid(geom, soil, np.array(slips)[:, None], np.array(loads)[None, :], nodes)
        return cls(slips, loads, dp, h, t, geom=geom, soil=soil, nodes=nodes)

    @property
    def slips(self) -> tuple[float, ...]:
        """Slip grid [-], strictly increasing."""
        return self._slips

    @property
    def loads(self) -> tuple[float, ...]:
        """Load grid [N], strictly increasing."""
        return self._loads

    @property
    def dp(self) -> np.ndarray:
        """Drawbar pull [N] at (slip, load) nodes."""
        return self._dp

    @property
    def h(self) -> np.ndarray:
        """Sinkage [m] at (slip, load) nodes."""
        return self._h

    @property
    def t(self) -> np.ndarray:
        """Torque [N m] at (slip, load) nodes."""
        return self._t

    def _cell(self, s: float, W: float) -> tuple[int, float, int, float]:
        """Cell indices (i, k) and fractions (ts, tw) in [0, 1] for the clamped (s, W)."""
        xs, ys = self._xs, self._ys
        i = bisect_right(xs, s) - 1
        if i < 0:
            i, ts = 0, 0.0
        elif i >= len(xs) - 1:
            i, ts = len(xs) - 2, 1.0
        else:
            ts = (s - xs[i]) * self._inv_dx[i]
        k = bisect_right(ys, W) - 1
        if k < 0:
            k, tw = 0, 0.0
        elif k >= len(ys) - 1:
            k, tw = len(ys) - 2, 1.0
        else:
            tw = (W - ys[k]) * self._inv_dy[k]
        return i, ts, k, tw

    def _bilinear(self, rows: list[list[float]], s: float, W: float) -> float:
        if s != s or W != W:
            return math.nan
        i, ts, k, tw = self._cell(s, W)
        r0, r1 = rows[i], rows[i + 1]
        a = r0[k] + (r0[k + 1] - r0[k]) * tw
        return a + (r1[k] + (r1[k + 1] - r1[k]) * tw - a) * ts

    def drawbar_pull(self, s: float, W: float) -> float:
        """Drawbar pull DP [N] at slip ``s`` [-] and load ``W`` [N] (bilinear, clamped to the grid)."""
        return self._bilinear(self._dp_rows, s, W)

    def sinkage(self, s: float, W: float) -> float:
        """Steady sinkage h [m] at slip ``s`` [-] and load ``W`` [N] (bilinear, clamped to the grid)."""
        return self._bilinear(self._h_rows, s, W)

    def torque(self, s: float, W: float) -> float:
        """Torque T [N m] at slip ``s`` [-] and load ``W`` [N] (bilinear, clamped to the grid)."""
        return self._bilinear(self._t_rows, s, W)

    def slope(self, s: float, W: float) -> float:
        """dDP/ds [N] at (s, W): finite difference across the slip cell holding ``s``,
        interpolated linearly in W.

        At a slip node the cell to its right is used (at s = 0 the driving-side slope).
        """
        if s != s or W != W:
            return math.nan
        i, _, k, tw = self._cell(s, W)
        r0, r1 = self._dp_rows[i], self._dp_rows[i + 1]
        d0, d1 = r1[k] - r0[k], r1[k + 1] - r0[k + 1]
        return (d0 + (d1 - d0) * tw) * self._inv_dx[i]

    def at_load(self, W: float) -> SlipCurve:
        """Curve over this table's slips at the single load ``W`` [N], solved exactly at W
        (not interpolated between load rows), for stations whose vertical load is constant.

        Needs a table that was built (it holds ``geom`` and ``soil``).
        """
        if self.geom is None or self.soil is None:
            raise ValueError("SoilTable.at_load needs a table made by SoilTable.build (geom and soil)")
        return SlipCurve.build(self.geom, self.soil, W, self._slips, nodes=self.nodes)


class SlipCurve:
    """Steady (DP, h, T) versus slip at one load ``W`` [N]; 1-D pure-Python interpolation.

    About half a microsecond per lookup. Slips outside the grid are clamped; NaN gives NaN.
    """

    def __init__(self, load: float, slips: Sequence[float], dp: Sequence[float],
                 h: Sequence[float], t: Sequence[float]) -> None:
        self._load = float(load)
        self._slips = _axis(slips, "slips")
        self._xs = list(self._slips)
        self._dp_list, self._h_list, self._t_list = (
            [float(x) for x in np.asarray(v, dtype=float).ravel()] for v in (dp, h, t))
        n = len(self._xs)
        if not len(self._dp_list) == len(self._h_list) == len(self._t_list) == n:
            raise ValueError(f"SlipCurve: dp, h, t must each have {n} values")
        self._inv_dx = [1.0 / (b - a) for a, b in zip(self._xs, self._xs[1:])]

    @classmethod
    def build(cls, geom: WheelGeometry, soil: SoilParams, W: float,
              slips: Sequence[float] | None = None, *, nodes: int = DEFAULT_NODES) -> SlipCurve:
        """Solve (h, DP, T) at load ``W`` > 0 [N] on ``slips`` (default :func:`default_slips`).

        Raises ValueError if W cannot be carried at some slip.
        """
        slips = _axis(default_slips() if slips is None else slips, "slips")
        if slips[0] < -1.0 or slips[-1] > 1.0:
            raise ValueError(f"slips must lie in [-1, 1], got {slips[0]}..{slips[-1]}")
        if not (W > 0.0 and math.isfinite(W)):
            raise ValueError(f"load W must be finite and > 0 N, got {W}")
        h, dp, t = _solve_grid(geom, soil, np.array(slips), float(W), nodes)
        return cls(W, slips, dp, h, t)

    @property
    def load(self) -> float:
        """The vertical load W [N] of this curve."""
        return self._load

    @property
    def slips(self) -> tuple[float, ...]:
        """Slip grid [-], strictly increasing."""
        return self._slips

    @property
    def dp(self) -> np.ndarray:
        """Drawbar pull [N] at the slip nodes (a fresh array)."""
        return np.array(self._dp_list)

    @property
    def h(self) -> np.ndarray:
        """Sinkage [m] at the slip nodes (a fresh array)."""
        return np.array(self._h_list)

    @property
    def t(self) -> np.ndarray:
        """Torque [N m] at the slip nodes (a fresh array)."""
        return np.array(self._t_list)

    def _linear(self, values: list[float], s: float) -> float:
        if s != s:
            return math.nan
        xs = self._xs
        i = bisect_right(xs, s) - 1
        if i < 0:
            return values[0]
        if i >= len(xs) - 1:
            return values[-1]
        v0 = values[i]
        return v0 + (values[i + 1] - v0) * (s - xs[i]) * self._inv_dx[i]

    def drawbar_pull(self, s: float) -> float:
        """Drawbar pull DP [N] at slip ``s`` (linear, clamped to the grid)."""
        return self._linear(self._dp_list, s)

    def sinkage(self, s: float) -> float:
        """Steady sinkage h [m] at slip ``s`` (linear, clamped to the grid)."""
        return self._linear(self._h_list, s)

    def torque(self, s: float) -> float:
        """Torque T [N m] at slip ``s`` (linear, clamped to the grid)."""
        return self._linear(self._t_list, s)

    def slope(self, s: float) -> float:
        """dDP/ds [N]: finite difference across the slip cell holding ``s`` (right cell at a node)."""
        if s != s:
            return math.nan
        xs = self._xs
        i = min(max(bisect_right(xs, s) - 1, 0), len(xs) - 2)
        return (self._dp_list[i + 1] - self._dp_list[i]) * self._inv_dx[i]

    def slip_at(self, dp: float) -> float:
        """Smallest grid-interpolated slip where DP reaches ``dp`` [N] (e.g. the
        self-propelled slip, where DP equals the resisting force).

        Scans the nodes for the first crossing and interpolates linearly in it; raises
        ValueError if ``dp`` is outside the curve's range. Not for the scan loop (O(n)).
        """
        d = self._dp_list
        if d[0] >= dp:
            if d[0] == dp:
                return self._xs[0]
            raise ValueError(f"DP = {dp} N is below the curve (min at s={self._xs[0]}: {d[0]:.4g} N)")
        for i in range(len(d) - 1):
            if d[i] < dp <= d[i + 1]:
                return self._xs[i] + (dp - d[i]) / (d[i + 1] - d[i]) * (self._xs[i + 1] - self._xs[i])
        raise ValueError(f"DP = {dp} N is never reached at load {self._load} N (max {max(d):.4g} N)")

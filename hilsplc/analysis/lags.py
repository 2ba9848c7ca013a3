"""The HILS loop with the first-order servo and force lags of ``sim.testbed``.

Contract: extends :mod:`.linear` (same forms, same ``g``, ``beta`` and settings) with the
carriage servo lag and the force lag, discretised as the testbed integrates them (in
sub-steps of ``substep``) or exactly; returns transition matrices, poles, radii and the
stable interval of the tuning parameter found numerically, and the overshoot of the loop's
response from rest (:func:`overshoot_from_rest`). No station, no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hilsplc.analysis.linear import EMPTY, TUNED, Interval, adaptive_d


@dataclass(frozen=True)
class Lags:
    """First-order lags of the rig, for the extension of the model."""

    tau_servo: float
    tau_force: float
    substep: float | None = None  # the sim testbed's integration step (None: exact continuous lags)



def _lag_step(dt: float, tau_servo: float, tau_force: float, substep: float | None) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Gam) of the carriage and force lags over one scan with the command held:
    state ``x = [v_c, u]`` (carriage velocity, lagged velocity seen by the force), ``x+ = Phi x + Gam w``.

    With ``substep`` the sub-stepped update of ``sim.testbed`` (per sub-step ``h``:
    ``v_c += (w - v_c) a_s``, then ``u += (v_c - u) a_f`` with ``a = 1 - exp(-h/tau)``);
    without it the exact solution of the continuous lags.
    """
    if substep is not None:
        n = max(1, int(math.ceil(dt / substep - 1e-9)))
        h = dt / n
        a_s = 1.0 if tau_servo <= 0.0 else -math.expm1(-h / tau_servo)
        a_f = 1.0 if tau_force <= 0.0 else -math.expm1(-h / tau_force)
        # x1 = (1 - a_s) x0 + a_s w ; u1 = (1 - a_f) u0 + a_f x1
        A = np.array([[1.0 - a_s, 0.0], [a_f * (1.0 - a_s), 1.0 - a_f]])
        B = np.array([a_s, a_f * a_s])
        Phi, Gam = np.eye(2), np.zeros(2)
        for _ in range(n):
            Phi, Gam = A @ Phi, A @ Gam + B
        return Phi, Gam
    Ea = 0.0 if tau_servo <= 0.0 else math.exp(-dt / tau_servo)
    Ec = 0.0 if tau_force <= 0.0 else math.exp(-dt / tau_force)
    if tau_force <= 0.0:
        hh = Ea
    elif tau_servo <= 0.0:
        hh = 0.0
    else:
        a, c = 1.0 / tau_servo, 1.0 / tau_force
        hh = c * dt * Ec if abs(c - a) < 1e-9 * max(a, c) else c * (Ea - Ec) / (c - a)
    Phi = np.array([[Ea, 0.0], [hh, Ec]])
    Gam = np.array([1.0 - Ea, 1.0 - Ec - hh])
    return Phi, Gam


def lag_matrix(form: str, g: float, d: float, beta: float, dt: float, tau_servo: float, tau_force: float,
               substep: float | None = None, **adaptive: float) -> np.ndarray:
    """The closed-loop transition matrix with the lags: state ``[v_c, u, v_{k-1}, v_{k-2}]``.

    ``F_hat_k = -c_s u_k`` (deviation), then the form computes ``v_k`` from ``u_k``,
    ``v_{k-1}``, ``v_{k-2}``, and the lags move ``[v_c, u]`` over the scan with ``v_k`` held.
    With both lags zero this reproduces the simple model (plus poles at 0).
    """
    if form == "adaptive":
        g_est = adaptive.get("g_est", g)
        d = adaptive_d(g_est + beta, adaptive.get("target", 0.0), adaptive.get("d_min", 0.9),
                       adaptive.get("d_max", 0.999))
        form = "effective_mass"
    # v_k = a1 v_{k-1} + a2 v_{k-2} - kg u_k
    if form == "paper":
        a1, a2, kg = 1.0 - beta - d, d, g
    elif form == "effective_mass":
        a1, a2, kg = 1.0 - (1.0 - d) * beta, 0.0, (1.0 - d) * g
    elif form == "viscous":
        a1, a2, kg = 1.0 - beta, 0.0, g
    else:
        raise ValueError(f"unknown form {form!r}")
    Phi, Gam = _lag_step(dt, tau_servo, tau_force, substep)
    row_v = np.array([0.0, -kg, a1, a2])  # v_k in terms of the state
    M = np.zeros((4, 4))
    M[0:2, 0:2] = Phi
    M[0:2, :] += np.outer(Gam, row_v)
    M[2, :] = row_v
    M[3, 2] = 1.0
    return M


def lag_poles(form: str, g: float, d: float, beta: float, dt: float, tau_servo: float, tau_force: float,
              substep: float | None = None, **adaptive: float) -> np.ndarray:
    """Closed-loop poles with the servo and force lags (non-trivial ones: |z| > 1e-12)."""
    ev = np.linalg.eigvals(lag_matrix(form, g, d, beta, dt, tau_servo, tau_force, substep, **adaptive))
    ev = ev[np.abs(ev) > 1e-12]
    return ev if len(ev) else np.zeros(1, dtype=complex)


def overshoot_from_rest(M: np.ndarray, scans: int) -> float:
    """Overshoot [-] of the linearised loop of :func:`lag_matrix` started from rest: every
    velocity of the state at 0, i.e. a deviation of -1 in units of the operating velocity; the
    largest ``v_k - 1`` over ``scans`` scans, 0 when ``v`` never passes the operating point.

    The soil is linear here: from rest it pulls ``F* + c_s v*``, more than the saturating
    Wong-Reece soil does, so the overshoot of a run is smaller; the trend over d is the loop's.
    """
    x = -np.ones(M.shape[0])
    peak = 0.0
    for _ in range(scans):
        x = M @ x
        peak = max(peak, float(x[2]))
    return peak


def lag_radius(form: str, g: float, d: float, beta: float, dt: float, tau_servo: float, tau_force: float,
               substep: float | None = None, **adaptive: float) -> float:
    return float(max(abs(lag_poles(form, g, d, beta, dt, tau_servo, tau_force, substep, **adaptive))))


def lag_scan(form: str, g: float, d: float, beta: float, dt: float, tau_servo: float, tau_force: float,
             substep: float | None = None, *, lo: float | None = None, hi: float | None = None,
             n: int = 401) -> tuple[Interval, float, float]:
    """With the lags: the stable interval of the tuning parameter (d in [0, 1], or beta) found
    on a grid of ``n`` points and refined by bisection, and the setting of smallest radius.

    Returns ``(interval, best_value, best_radius)``; if the stable set is not one interval,
    the interval around the best setting.
    """
    tuned = TUNED[form if form != "adaptive" else "effective_mass"]
    if tuned == "d":
        lo = 0.0 if lo is None else lo
        hi = 1.0 if hi is None else hi
    else:
        lo = -g - 1.0 if lo is None else lo
        hi = 3.0 if hi is None else hi
    f = "effective_mass" if form == "adaptive" else form

    def radius(x: float) -> float:
        if tuned == "d":
            return lag_radius(f, g, x, beta, dt, tau_servo, tau_force, substep)
        return lag_radius(f, g, d, x, dt, tau_servo, tau_force, substep)

    xs = np.linspace(lo, hi, n)
    rs = np.array([radius(float(x)) for x in xs])
    i_best = int(np.argmin(rs))
    best, best_r = float(xs[i_best]), float(rs[i_best])
    # refine the minimum (golden section on the neighbouring cells)
    a, b = float(xs[max(i_best - 1, 0)]), float(xs[min(i_best + 1, n - 1)])
    for _ in range(40):
        m1, m2 = a + (b - a) * 0.382, a + (b - a) * 0.618
        if radius(m1) < radius(m2):
            b = m2
        else:
            a = m1
    x = 0.5 * (a + b)
    if radius(x) < best_r:
        best, best_r = x, radius(x)
    if best_r >= 1.0:
        return EMPTY, best, best_r
    j, k = i_best, i_best
    while j > 0 and rs[j - 1] < 1.0:
        j -= 1
    while k < n - 1 and rs[k + 1] < 1.0:
        k += 1

    def edge(inside: float, outside: float) -> float:
        for _ in range(50):
            mid = 0.5 * (inside + outside)
            if radius(mid) < 1.0:
                inside = mid
            else:
                outside = mid
        return 0.5 * (inside + outside)

    left = float(xs[j]) if j == 0 else edge(float(xs[j]), float(xs[j - 1]))
    right = float(xs[k]) if k == n - 1 else edge(float(xs[k]), float(xs[k + 1]))
    return Interval(left, right, lo_closed=j == 0 and tuned == "d", hi_closed=False), best, best_r


"""Linear stability of the HILS loop for each damping form of ``hils.dynamics``.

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

The derivations are in ``docs/blocks-damping.md``. :func:`lag_poles` extends the model with
the first-order servo and force lags of ``sim.testbed`` (discretised as the testbed
integrates them, in sub-steps); the ``hilsplc stability`` command prints both.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import StabilityError

FORMS = ("paper", "effective_mass", "viscous", "adaptive")
TUNED = {"paper": "d", "effective_mass": "d", "viscous": "b", "adaptive": "d"}
"""The parameter whose stable range and critical value are reported, per form."""


# ---------------------------------------------------------------------------------------------
# the simple model: one scan of delay, lags neglected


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


# ---------------------------------------------------------------------------------------------
# extension: the first-order servo and force lags of sim.testbed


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


# ---------------------------------------------------------------------------------------------
# the station: its loop, the operating point from the simulated soil, or c_s from a record


@dataclass(frozen=True)
class Loop:
    """What the analysis needs from a station's ``hils.dynamics`` (and its surroundings)."""

    name: str
    dt: float
    m: float
    F_D: float
    F_vir: float
    form: str
    d: float
    b: float
    adaptive: dict[str, float]
    omega: float | None  # [deg/s] of the wheel command, None without one
    testbed: dict[str, Any] | None  # the sim.testbed parameters, None for hardware
    v_max: float | None  # the sim carriage's velocity clamp [m/s], if any
    loads: tuple[tuple[str, str, float], ...] = ()  # (instance, type, steady F_vir [N]) summed in F_vir


def steady_load(inst: Any) -> float | None:
    """The steady value [N] of a virtual-load block writing ``F_vir``, or None if it is not one.

    ``hils.constant_load``: ``F_vir``; ``hils.spring_load``: its rated ``F`` (while attached);
    ``hils.load``: ``F`` for the constant, step and ramp profiles (the value after the change),
    the last point of a table.
    """
    p, kind = inst.params, inst.type.name
    try:
        if kind == "hils.constant_load":
            return float(p["F_vir"])
        if kind == "hils.spring_load":
            return float(p["F"])
        if kind == "hils.load":
            if p.get("profile") == "table":
                pts = p.get("points") or ()
                return float(pts[-1][1]) if pts and isinstance(pts[-1][1], (int, float)) else None
            return float(p["F"]) if p.get("F") is not None else 0.0
    except (KeyError, TypeError, ValueError, IndexError):
        return None
    return None


def _signal(inst: Any, port: str) -> str:
    return inst.signals.get(port, port)


def station_loop(station: Any) -> Loop:
    """Find the loop in ``station``: its ``hils.dynamics`` (the one driving the carriage when
    there are several), the ``hils.wheel_command``, the ``hils.constant_load`` instances whose
    output the dynamics subtracts, and the ``sim.testbed`` (if any)."""
    dyns = [b for b in station.blocks if b.type.name == "hils.dynamics"]
    if not dyns:
        raise StabilityError(f"{station.source}: the station has no hils.dynamics block: no loop to analyse")
    carriages = [dv for dv in station.devices if "v_cmd" in getattr(dv.type.cls, "READS", {})
                 or dv.type.name == "sim.carriage"]
    dyn = dyns[0]
    if len(dyns) > 1 and carriages:
        wanted = {_signal(c, "v_cmd") for c in carriages}
        dyn = next((b for b in dyns if _signal(b, "v") in wanted), dyns[0])
    p = dyn.params
    subtracted = {_signal(dyn, n) for n in p["loads"]}
    loads = []
    for b in station.blocks:
        if _signal(b, "F_vir") in subtracted:
            f = steady_load(b)
            if f is not None:
                loads.append((b.name, b.type.name, f))
    f_vir = sum(f for _, _, f in loads)
    cmds = [b for b in station.blocks if b.type.name == "hils.wheel_command"]
    beds = [dv for dv in station.devices if dv.type.name == "sim.testbed"]
    sim_carriage = next((dv for dv in station.devices if dv.type.name == "sim.carriage"), None)
    adaptive = {k: p[k] for k in ("target", "d_min", "d_max") if k in p}
    if p.get("tau_target") is not None:
        adaptive["tau_target"] = p["tau_target"]
    return Loop(name=station.name, dt=station.scan.period, m=p["m"], F_D=p["F_D"], F_vir=float(f_vir), loads=tuple(loads),
                form=p["form"], d=p["d"], b=p.get("b", 0.0), adaptive=adaptive,
                omega=cmds[0].params["omega"] if cmds else None,
                testbed=dict(beds[0].params) if beds else None,
                v_max=sim_carriage.params["v_max"] if sim_carriage is not None else None)


@dataclass(frozen=True)
class OperatingPoint:
    """Steady state of the loop on the simulated soil and the soil's velocity stiffness there."""

    slip: float
    v: float
    r_omega: float
    F_res: float  # F_D + F_vir [N]
    slope: float  # dDP/ds [N]
    c_s: float  # -dF_hat/dv [N s/m]
    b: float  # the damper the equilibrium includes (DP = F_res + b v)
    W: float
    r: float


def _v_of_slip(s: float, r_omega: float) -> float:
    return r_omega * (1.0 - s) if s >= 0.0 else r_omega / (1.0 + s)


def operating_point(curve: Any, r_omega: float, F_res: float, b: float = 0.0, *, r: float = float("nan"),
                    W: float = float("nan")) -> OperatingPoint:
    """Steady state on ``curve`` (a :class:`~hilsplc.sim.soil.SlipCurve`) at rim speed
    ``r_omega`` [m/s] > 0: the slip where ``DP(s) = F_res + b v(s)`` (with ``b = 0`` the
    self-propelled slip, ``DP = F_D + F_vir``), and ``c_s = -dDP/dv`` there:
    ``slope / (r omega)`` when driving (s >= 0), ``slope (1 + s)^2 / (r omega)`` when braking.
    With several crossings the one nearest the ``b = 0`` slip is taken.
    """
    if not r_omega > 0.0:
        raise StabilityError(f"the wheel does not turn (r omega = {r_omega:g} m/s): no operating point")

    def stiffness(s: float) -> float:
        slope = curve.slope(s)
        return slope / r_omega if s >= 0.0 else slope * (1.0 + s) ** 2 / r_omega

    try:
        s0 = curve.slip_at(F_res)
    except ValueError as exc:
        s0 = None
        reason = str(exc)
    if b == 0.0:
        if s0 is None:
            raise StabilityError(f"no operating point: the wheel cannot balance F_D + F_vir = {F_res:g} N ({reason}); "
                                 "it stalls or runs away")
        s = s0
    else:
        xs = [x for x in curve.slips if x > -1.0]
        h = [curve.drawbar_pull(x) - F_res - b * _v_of_slip(x, r_omega) for x in xs]
        roots = []
        for i in range(len(xs) - 1):
            if h[i] == 0.0:
                roots.append(xs[i])
            elif h[i] * h[i + 1] < 0.0:
                roots.append(xs[i] + (xs[i + 1] - xs[i]) * h[i] / (h[i] - h[i + 1]))
        if not roots:
            raise StabilityError(f"no operating point with the damper b = {b:g} N s/m: DP(s) never equals "
                                 f"F_D + F_vir + b v(s) = {F_res:g} N + b v (the velocity runs away or stalls)")
        ref = s0 if s0 is not None else 0.0
        s = min(roots, key=lambda x: abs(x - ref))
    return OperatingPoint(slip=s, v=_v_of_slip(s, r_omega), r_omega=r_omega, F_res=F_res,
                          slope=curve.slope(s), c_s=stiffness(s), b=b, W=W, r=r)


def model_operating_point(loop: Loop) -> OperatingPoint:
    """The operating point of ``loop`` from its ``sim.testbed`` soil model."""
    bed = loop.testbed
    if bed is None:
        raise StabilityError(f"station {loop.name!r} has no sim.testbed: its soil is real hardware; give a recorded "
                             "run with --run DIR to estimate the soil's velocity stiffness from it")
    if loop.omega is None:
        raise StabilityError(f"station {loop.name!r} has no hils.wheel_command: the wheel speed (and so the "
                             "operating point) is unknown; give a recorded run with --run DIR")
    from ..sim.soil import SoilParams, WheelGeometry
    from ..sim.testbed import _curve
    try:
        soil = SoilParams(c=bed["c"], phi_deg=bed["phi"], n=bed["n"], k_c=bed["k_c"], k_phi=bed["k_phi"],
                          rho=bed["rho"], K=bed["K"], a0=bed["a0"], a1=bed["a1"], kappa=tuple(bed["kappa"]))
        curve = _curve(WheelGeometry(bed["r"], bed["b"]), soil, float(bed["W"]))
    except ValueError as exc:
        raise StabilityError(f"soil model: {exc}") from None
    r_omega = bed["r"] * math.radians(loop.omega)
    return operating_point(curve, r_omega, loop.F_D + loop.F_vir, loop.b, r=bed["r"], W=bed["W"])


@dataclass(frozen=True)
class Estimate:
    """c_s estimated from a record: ``dF_t = -c_s dv_{t-1}`` by a Huber-weighted least squares."""

    c_s: float
    stderr: float
    n_used: int
    n_pairs: int
    n_downweighted: int
    residual_scale: float
    excluded: dict[str, int] = field(default_factory=dict)
    period: float = float("nan")
    source: str = ""


def estimate_from_record(t: np.ndarray, F_hat: np.ndarray, v: np.ndarray, *, omega_cmd: np.ndarray | None = None,
                         dv_min: float = 0.0, window: tuple[float, float] | None = None,
                         v_max: float | None = None, min_samples: int = 5, source: str = "") -> Estimate:
    """Least squares of ``F_hat_k - F_hat_{k-1}`` against ``-(v_{k-1} - v_{k-2})`` through the origin.

    Robust: pairs with a non-finite value, with ``|dv| <= dv_min`` (and ``dv = 0``), where the
    wheel command changed within the three scans (a force step the velocity did not cause),
    outside ``window`` (scan times [s]) or where ``|v|`` reached the carriage clamp ``v_max``
    are left out; the fit is then iteratively reweighted (Huber, k = 1.345, scale from the
    median absolute deviation), so that a few force steps of other causes (an obstacle, a
    disturbance) do not carry it. Raises StabilityError with fewer than ``min_samples`` pairs.
    """
    t, F, v = (np.asarray(a, dtype=float) for a in (t, F_hat, v))
    n = len(F)
    if n < 3:
        raise StabilityError(f"{source}: fewer than three scans recorded: nothing to estimate from")
    dF = F[2:] - F[1:-1]
    dv = v[1:-1] - v[:-2]
    tk = t[2:]
    mask = np.isfinite(dF) & np.isfinite(dv)
    excluded: dict[str, int] = {"not finite": int(np.count_nonzero(~mask))}
    small = mask & ~(np.abs(dv) > dv_min)
    excluded["|dv| <= dv_min (no excitation)"] = int(np.count_nonzero(small))
    mask &= ~small
    if omega_cmd is not None:
        w = np.asarray(omega_cmd, dtype=float)
        steady = (w[2:] == w[1:-1]) & (w[1:-1] == w[:-2])
        excluded["wheel command changed"] = int(np.count_nonzero(mask & ~steady))
        mask &= steady
    if window is not None:
        inside = (tk >= window[0]) & (tk <= window[1])
        excluded["outside --window"] = int(np.count_nonzero(mask & ~inside))
        mask &= inside
    if v_max is not None:
        ok = (np.abs(v[1:-1]) < v_max) & (np.abs(v[:-2]) < v_max)
        excluded["velocity at the carriage clamp"] = int(np.count_nonzero(mask & ~ok))
        mask &= ok
    x, y = -dv[mask], dF[mask]
    if len(x) < min_samples:
        raise StabilityError(f"{source}: only {len(x)} usable scan pairs (need {min_samples}): the record has no "
                             "velocity changes to estimate the soil's stiffness from")
    sxx = float(np.dot(x, x))
    c = float(np.dot(x, y)) / sxx
    wts = np.ones_like(x)
    scale = 0.0
    for _ in range(100):
        r = y - c * x
        scale = 1.4826 * float(np.median(np.abs(r - np.median(r))))
        if scale <= 0.0:
            scale = float(np.sqrt(np.mean(r * r)))
        if scale <= 0.0:
            break
        u = np.abs(r) / (1.345 * scale)
        wts = np.where(u <= 1.0, 1.0, 1.0 / np.maximum(u, 1e-300))
        c_new = float(np.dot(wts * x, y)) / float(np.dot(wts * x, x))
        if abs(c_new - c) <= 1e-12 * max(1.0, abs(c)):
            c = c_new
            break
        c = c_new
    swxx = float(np.dot(wts * x, x))
    stderr = scale / math.sqrt(swxx) if swxx > 0 and scale > 0 else 0.0
    period = float(np.median(np.diff(t))) if n > 1 else float("nan")
    return Estimate(c_s=c, stderr=stderr, n_used=int(len(x)), n_pairs=int(len(dF)),
                    n_downweighted=int(np.count_nonzero(wts < 1.0)), residual_scale=scale,
                    excluded={k: n for k, n in excluded.items() if n}, period=period, source=source)


def estimate_from_run(path: str | Path, *, dv_min: float = 0.0, window: tuple[float, float] | None = None,
                      v_max: float | None = None, force: str = "F_hat", velocity: str = "v") -> Estimate:
    """:func:`estimate_from_record` on a run directory (its ``scan.csv``; see :func:`hilsplc.compare.load_run`)."""
    from .compare import CompareError, load_run
    try:
        run = load_run(path)
        F, v = run.signal(force), run.signal(velocity)
    except CompareError as exc:
        raise StabilityError(str(exc)) from None
    est = estimate_from_record(run.t, F, v, omega_cmd=run.columns.get("omega_cmd"), dv_min=dv_min,
                               window=window, v_max=v_max, source=str(path))
    return Estimate(**{**est.__dict__, "period": run.period})


# ---------------------------------------------------------------------------------------------
# the table: every form at the station's period and at fractions of it

DIVISORS = (1, 2, 10, 100)


@dataclass(frozen=True)
class Lags:
    """First-order lags of the rig, for the extension of the model."""

    tau_servo: float
    tau_force: float
    substep: float | None = None  # the sim testbed's integration step (None: exact continuous lags)


def _adaptive_kwargs(loop: Loop, dt: float) -> dict[str, float]:
    a = loop.adaptive
    target = a.get("target", 0.0)
    if a.get("tau_target") is not None:
        target = math.exp(-dt / a["tau_target"])
    return {"target": target, "d_min": a.get("d_min", 0.9), "d_max": a.get("d_max", 0.999)}


def _clean(x: float) -> float:
    return 0.0 if abs(x) < 1e-12 else float(x)


def _cplx(zs: Any) -> list[list[float]]:
    """Poles as [re, im] pairs, largest magnitude first (round-off below 1e-12 set to 0)."""
    return [[_clean(np.real(z)), _clean(np.imag(z))] for z in sorted(np.asarray(zs, dtype=complex),
                                                                      key=lambda z: (-abs(z), np.real(z)))]


def form_entry(form: str, loop: Loop, c_s: float, dt: float, lags: Lags | None = None) -> dict[str, Any]:
    """Poles, spectral radius, stable range and critical value of one form at period ``dt``."""
    m, b = loop.m, loop.b
    g, beta = loop_gain(c_s, dt, m), damper_gain(b, dt, m)
    G = g + beta
    kw: dict[str, float] = {}
    if form == "adaptive":
        kw = _adaptive_kwargs(loop, dt)
        d = adaptive_d(G, kw["target"], kw["d_min"], kw["d_max"])
        setting: dict[str, float] = {"d": d, **kw}
    elif form == "viscous":
        d = 0.0
        setting = {"b": b}
    else:
        d = loop.d
        setting = {"d": d}
    zs = poles(form, g, d, beta, **kw)
    rho = float(max(abs(zs)))
    rng = stable_range(form, g, d, beta)
    crit = critical(form, g, d, beta)
    scale = m / dt if form == "viscous" else 1.0  # viscous: beta -> b [N s/m]
    param = TUNED[form]
    out: dict[str, Any] = {
        "setting": setting,
        "poles": _cplx(zs),
        "spectral_radius": _clean(rho),
        "stable": rho < 1.0,
        "stable_range": {"param": param, "interval": rng.as_list(scale),
                         "text": rng.text(".4g", scale)},
        "critical": {"param": param, "kind": crit.kind,
                     "value": None if crit.value is None else crit.value * scale,
                     "pole": crit.pole, "in_domain": crit.in_domain,
                     "best": crit.best * scale, "best_radius": crit.best_radius},
    }
    if form == "adaptive":
        # a converged estimate c_est: z = 1 - (1 - target) G / G_est: stable iff G_est > (1 - target) G / 2
        out["estimate_bound"] = {"c_est_min": (1.0 - kw["target"]) * (c_s + b) / 2.0 - b,
                                 "text": f"c_s_est > {(1.0 - kw['target']) / 2.0:.3g} (c_s + b) - b"}
    if lags is not None:
        lp = lag_poles(form, g, d, beta, dt, lags.tau_servo, lags.tau_force, lags.substep, **kw)
        lrho = float(max(abs(lp)))
        f_scan = "effective_mass" if form == "adaptive" else form
        interval, best, best_r = lag_scan(f_scan, g, d, beta, dt, lags.tau_servo, lags.tau_force, lags.substep)
        out["lags"] = {"poles": _cplx(lp), "spectral_radius": lrho, "stable": lrho < 1.0,
                       "stable_range": {"param": param, "interval": interval.as_list(scale),
                                        "text": interval.text(".4g", scale)},
                       "best": best * scale, "best_radius": best_r}
    return out


def analyse(loop: Loop, c_s: float, *, divisors: Sequence[int] = DIVISORS, lags: Lags | None = None,
            forms: Sequence[str] = FORMS) -> list[dict[str, Any]]:
    """The table for every form at ``loop.dt / k`` for each ``k`` in ``divisors``."""
    rows = []
    for k in divisors:
        dt = loop.dt / k
        rows.append({"divisor": k, "dt": dt, "g": loop_gain(c_s, dt, loop.m), "beta": damper_gain(loop.b, dt, loop.m),
                     "forms": {f: form_entry(f, loop, c_s, dt, lags) for f in forms}})
    return rows


def _fmt_poles(ps: list[list[float]], digits: int = 4, most: int = 3) -> str:
    """Poles as text, conjugate pairs as ``re±imj``, at most ``most`` of them (largest first)."""
    bits, i = [], 0
    while i < len(ps) and len(bits) < most:
        re, im = ps[i]
        if abs(im) < 1e-12:
            bits.append(f"{re:.{digits}g}")
            i += 1
        else:
            bits.append(f"{re:.{digits}g}±{abs(im):.{digits}g}j")
            i += 2 if i + 1 < len(ps) and abs(ps[i + 1][1] + im) < 1e-9 * max(1.0, abs(im)) else 1
    return ", ".join(bits)


def _setting_text(form: str, s: dict[str, float]) -> str:
    if form == "viscous":
        return f"b = {s['b']:.4g} N s/m"
    if form == "adaptive":
        return f"target {s['target']:.3g}: d = {s['d']:.4f}"
    return f"d = {s['d']:.4g}"


def _range_text(form: str, r: dict[str, Any], hint: bool = True) -> str:
    unit = " N s/m" if form == "viscous" else ""
    if r["interval"]:
        return f"{r['param']} in {r['text']}{unit}"
    return "none (needs g + beta < 2)" if form == "paper" and hint else "none"


def _critical_text(form: str, e: dict[str, Any]) -> str:
    c = e["critical"]
    if form == "paper":
        if c["value"] is None:
            return "none"
        where = "" if c["in_domain"] else " (outside [0, 1])"
        return (f"double pole {c['pole']:.4g} at d = {c['value']:.4g}{where}; "
                f"fastest in [0, 1]: d = {c['best']:.4g}, radius {c['best_radius']:.4g}")
    if form == "viscous":
        return f"deadbeat at b = {c['value']:.4g} N s/m"
    if c["value"] is None:
        return "none (no restoring stiffness)"
    where = "" if c["in_domain"] else f" (outside [0, 1]; fastest d = {c['best']:.4g}, radius {c['best_radius']:.3g})"
    return f"deadbeat at d = {c['value']:.4f}{where}"


def format_table(rows: list[dict[str, Any]]) -> str:
    """The text table of :func:`analyse`."""
    out = []
    head = (f"    {'form':15s} {'setting':22s} {'poles':24s} {'radius':>8s}  {'verdict':8s}  "
            f"{'stable for':27s}  critical damping")

    def line(form: str, setting: str, poles: str, radius: float, stable: bool, rng: str, crit: str) -> str:
        return (f"    {form:15s} {setting:22s} {poles:24s} {radius:8.4g}  {'stable' if stable else 'UNSTABLE':8s}  "
                f"{rng:27s}  {crit}")

    for row in rows:
        k = row["divisor"]
        label = "the station's period" if k == 1 else f"period / {k}"
        out.append(f"  dt = {row['dt']:.6g} s ({label}): g = c_s dt / m = {row['g']:.4g}, "
                   f"beta = b dt / m = {row['beta']:.4g}")
        out.append(head)
        for form, e in row["forms"].items():
            out.append(line(form, _setting_text(form, e["setting"]), _fmt_poles(e["poles"]), e["spectral_radius"],
                            e["stable"], _range_text(form, e["stable_range"]), _critical_text(form, e)))
        adaptive = row["forms"].get("adaptive")
        if adaptive is not None:
            out.append(f"    (adaptive: the d it holds with a converged estimate; stable while "
                       f"{adaptive['estimate_bound']['text']})")
        if any("lags" in e for e in row["forms"].values()):
            out.append("    with the lags:")
            for form, e in row["forms"].items():
                lg = e["lags"]
                unit = " N s/m" if form == "viscous" else ""
                out.append(line(form, _setting_text(form, e["setting"]), _fmt_poles(lg["poles"], 3),
                                lg["spectral_radius"], lg["stable"], _range_text(form, lg["stable_range"], False),
                                f"smallest radius {lg['best_radius']:.3g} at "
                                f"{lg['stable_range']['param']} = {lg['best']:.4g}{unit}"))
        out.append("")
    return "\n".join(out).rstrip() + "\n"


# ---------------------------------------------------------------------------------------------
# the report of `hilsplc stability`

MODEL_NOTE = ("one scan of delay (F_hat of scan k answers the velocity commanded at scan k-1); "
              "servo and force lags neglected; soil linearised at the operating point")


def station_lags(loop: Loop) -> Lags | None:
    """The sim testbed's servo and force lags (None without a testbed or when both are zero)."""
    bed = loop.testbed
    if bed is None or (bed["tau_servo"] <= 0.0 and bed["force_lag"] <= 0.0):
        return None
    return Lags(bed["tau_servo"], bed["force_lag"], bed["substep"])


def report(station: Any, *, run: str | Path | None = None, dv_min: float = 0.0,
           window: tuple[float, float] | None = None, lags: Lags | None | str = "auto",
           divisors: Sequence[int] = DIVISORS) -> dict[str, Any]:
    """Everything ``hilsplc stability`` prints, as plain data.

    c_s comes from the station's ``sim.testbed`` model, or, with ``run``, from the record
    (:func:`estimate_from_run`). ``lags``: ``"auto"`` (the testbed's, if any), None (off)
    or a :class:`Lags`. Raises StabilityError when neither a model nor a record is available.
    """
    loop = station_loop(station)
    op = est = None
    if run is None:
        op = model_operating_point(loop)
        c_s, source = op.c_s, "model"
    else:
        est = estimate_from_run(run, dv_min=dv_min, window=window, v_max=loop.v_max)
        c_s, source = est.c_s, "record"
        if loop.testbed is not None and loop.omega is not None:
            try:
                op = model_operating_point(loop)
            except StabilityError:
                op = None
    if lags == "auto":
        lags = station_lags(loop)
    rows = analyse(loop, c_s, divisors=divisors, lags=lags)  # type: ignore[arg-type]
    return {
        "station": loop.name,
        "source": station.source,
        "loop": {"dt": loop.dt, "m": loop.m, "F_D": loop.F_D, "F_vir": loop.F_vir,
                 "loads": [{"block": n, "type": t, "F_vir": f} for n, t, f in loop.loads], "form": loop.form,
                 "d": loop.d, "b": loop.b, "adaptive": dict(loop.adaptive), "omega_deg_s": loop.omega},
        "model": {"delay_scans": 1, "lags_neglected": True, "note": MODEL_NOTE},
        "operating_point": None if op is None else dict(op.__dict__),
        "estimate": None if est is None else {**est.__dict__},
        "c_s": c_s,
        "c_s_source": source,
        "lags": None if lags is None else dict(lags.__dict__),  # type: ignore[union-attr]
        "periods": rows,
    }


def format_report(rep: dict[str, Any]) -> str:
    """The text of ``hilsplc stability``."""
    lp = rep["loop"]
    loads = ", ".join(f"{x['block']} ({x['type']}) {x['F_vir']:g} N" for x in lp["loads"])
    out = [f"station {rep['station']} ({rep['source']})",
           f"  loop: dt = {lp['dt']:g} s, m = {lp['m']:g} kg, F_D = {lp['F_D']:g} N, F_vir = {lp['F_vir']:g} N"
           f"{' (steady: ' + loads + ')' if loads else ''}; station form {lp['form']}, d = {lp['d']:g}, "
           f"b = {lp['b']:g} N s/m"]
    op = rep["operating_point"]
    if op is not None:
        b_part = " + b v" if op["b"] else ""
        out.append(f"  operating point (sim.testbed soil model, W = {op['W']:g} N, r = {op['r']:g} m, "
                   f"omega = {lp['omega_deg_s']:g} deg/s, r omega = {op['r_omega']:.4e} m/s):")
        out.append(f"    slip s = {op['slip']:.4f} where DP = F_D + F_vir{b_part} = {op['F_res'] + op['b'] * op['v']:.4g} N; "
                   f"v = {op['v']:.4e} m/s; dDP/ds = {op['slope']:.2f} N; "
                   f"c_s = {'(dDP/ds) / (r omega)' if op['slip'] >= 0 else '(dDP/ds) (1 + s)^2 / (r omega)'}"
                   f" = {op['c_s']:.0f} N s/m")
    est = rep["estimate"]
    if est is not None:
        excl = "; ".join(f"{n} {why}" for why, n in est["excluded"].items()) or "none"
        out.append(f"  record {est['source']} (period {est['period']:g} s): c_s = {est['c_s']:.0f} N s/m "
                   f"(standard error {est['stderr']:.2g}) by least squares of dF_hat_t on -dv_(t-1), "
                   f"{est['n_used']} of {est['n_pairs']} scan pairs used ({est['n_downweighted']} down-weighted "
                   f"by the Huber fit; left out: {excl})")
        if abs(est["period"] - lp["dt"]) > 1e-9 * lp["dt"]:
            out.append(f"  note: the record's period ({est['period']:g} s) is not the station's ({lp['dt']:g} s)")
    out.append(f"  c_s used: {rep['c_s']:.0f} N s/m (from the {rep['c_s_source']})")
    out.append(f"  model: {rep['model']['note']}.")
    lg = rep["lags"]
    if lg is not None:
        sub = f", integrated in sub-steps of {lg['substep']:g} s as the testbed does" if lg["substep"] else ""
        out.append(f"  extension ('with the lags' rows): the servo lag {lg['tau_servo']:g} s and force lag "
                   f"{lg['tau_force']:g} s{sub}; poles listed up to three")
    out.append("")
    out.append(format_table(rep["periods"]))
    return "\n".join(out)

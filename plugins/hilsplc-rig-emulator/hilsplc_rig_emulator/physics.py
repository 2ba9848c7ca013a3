"""The soil side of the emulated rig: drawbar pull, sinkage and the measured force from the drives' motion.

Contract
--------
* :class:`RigParams` holds the wheel, the load, the soil and the lags; :func:`testbed_defaults`
  gives the defaults of ``sim.testbed`` (read from its declared parameters, so the two cannot
  drift apart) and :data:`PHYSICS_PARAMS` names the ones the emulated rig uses.
* :class:`SoilPhysics` is the testbed's model with the carriage and the wheel taken out: its
  inputs are the actual carriage velocity ``v`` [m/s] and wheel speed ``omega`` [rad/s] (on the
  emulated rig, the drives' actual velocities, whose own lags are the servo and motor lags).
  :meth:`SoilPhysics.step` advances it by ``dt`` seconds with ``v`` and ``omega`` held: the
  slip ``s`` from :func:`~hilsplc.sim.soil.slip_ratio`, the steady drawbar pull ``DP(s)`` and
  sinkage ``h_ss(s)`` from :func:`~hilsplc.sim.soil.slip_curve` at the load ``W`` (``DP``
  changes sign when the wheel travels backwards, ``v + r omega < 0``); where wheel and carriage
  rest there is no slip (``DP = 0``, the sinkage holds). The sinkage ``h`` relaxes to ``h_ss``
  with ``tau_sinkage`` and the measured force ``f_meas`` lags ``DP`` with ``force_lag``, each
  closing ``1 - exp(-dt/tau)`` of its gap per step (a zero lag follows at once). Deterministic:
  no clock, no threads.
* The initial sinkage is ``h_ss(0)``, as on ``sim.testbed`` at activate.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from hilsplc.sim.soil import SlipCurve, SoilParams, WheelGeometry, slip_curve, slip_ratio
from hilsplc.sim.testbed import Testbed

REST = 1e-7
"""[m/s] below this both the rim speed and the carriage speed count as at rest (no slip)."""

PHYSICS_PARAMS = ("r", "b", "W", "tau_servo", "tau_motor", "force_lag", "tau_sinkage",
                  "c", "phi", "n", "k_c", "k_phi", "rho", "K", "a0", "a1", "kappa")
"""The ``sim.testbed`` parameters the emulated rig takes (``tau_servo`` and ``tau_motor`` are the
drives' velocity lags; the free carriage's ``F_D``, ``F_load`` and ``m_c`` and the bar do not apply:
the emulated carriage is the ball-screw servo)."""


def testbed_defaults() -> dict[str, Any]:
    """The defaults of :data:`PHYSICS_PARAMS` as ``sim.testbed`` declares them (SI units)."""
    declared = {p.name: p for p in Testbed.PARAMS}
    return {name: declared[name].default for name in PHYSICS_PARAMS}


def testbed_docs() -> dict[str, tuple[str, str | None]]:
    """(doc, unit) of each of :data:`PHYSICS_PARAMS`, as ``sim.testbed`` declares them."""
    declared = {p.name: p for p in Testbed.PARAMS}
    return {name: (declared[name].doc, declared[name].unit) for name in PHYSICS_PARAMS}


@dataclass(frozen=True)
class RigParams:
    """Wheel, load, soil and lags; SI units, the friction angle in degrees. :meth:`from_mapping` fills
    in the ``sim.testbed`` defaults (Toyoura sand)."""

    r: float
    b: float
    W: float
    tau_servo: float
    tau_motor: float
    force_lag: float
    tau_sinkage: float
    c: float
    phi: float
    n: float
    k_c: float
    k_phi: float
    rho: float
    K: float
    a0: float
    a1: float
    kappa: tuple[float, float, float]

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> RigParams:
        """Parameters from ``values`` (unknown names are a ``ValueError``), the rest from ``sim.testbed``."""
        unknown = set(values) - set(PHYSICS_PARAMS)
        if unknown:
            raise ValueError(f"unknown physics parameter(s) {sorted(unknown)} (known: {', '.join(PHYSICS_PARAMS)})")
        merged = {**testbed_defaults(), **values}
        kappa = tuple(float(k) for k in merged["kappa"])
        if len(kappa) != 3:
            raise ValueError(f"kappa: expected three numbers k2, k1, k0, got {len(kappa)}")
        merged["kappa"] = kappa
        for f in fields(cls):
            if f.name != "kappa":
                merged[f.name] = float(merged[f.name])
        return cls(**merged)

    def curve(self) -> SlipCurve:
        """The soil's steady drawbar pull and sinkage over slip at ``W`` (``ValueError`` for a bad soil)."""
        geom = WheelGeometry(self.r, self.b)
        soil = SoilParams(c=self.c, phi_deg=self.phi, n=self.n, k_c=self.k_c, k_phi=self.k_phi, rho=self.rho,
                          K=self.K, a0=self.a0, a1=self.a1, kappa=self.kappa)
        return slip_curve(geom, soil, self.W)


def lag_gain(dt: float, tau: float) -> float:
    """Fraction of its gap a first-order lag ``tau`` closes in ``dt`` (1 when ``tau`` is 0)."""
    return 1.0 if tau <= 0.0 else -math.expm1(-dt / tau)


class SoilPhysics:
    """Slip, drawbar pull, sinkage and the lagged measured force; see the module docstring."""

    def __init__(self, params: RigParams):
        self.params = params
        self.curve = params.curve()
        self.v = 0.0
        self.omega = 0.0
        self.s = 0.0
        self.dp = 0.0
        self.h = self.curve.sinkage(0.0)
        self.f_meas = 0.0

    def soil(self, v: float, omega: float) -> tuple[float, float, float] | None:
        """(slip, DP [N], steady sinkage [m]) at carriage velocity ``v`` and wheel speed ``omega``;
        None where both rest."""
        r_omega = self.params.r * omega
        if -REST < r_omega < REST and -REST < v < REST:
            return None
        s = slip_ratio(v, r_omega)
        sign = -1.0 if v + r_omega < 0.0 else 1.0
        return s, sign * self.curve.drawbar_pull(s), self.curve.sinkage(s)

    def step(self, dt: float, v: float, omega: float) -> None:
        """Advance by ``dt`` [s] with ``v`` [m/s] and ``omega`` [rad/s] held (module docstring)."""
        p = self.params
        self.v, self.omega = v, omega
        soil = self.soil(v, omega)
        if soil is None:
            self.s = self.dp = 0.0
        else:
            self.s, self.dp, h_ss = soil
            self.h += (h_ss - self.h) * lag_gain(dt, p.tau_sinkage)
        self.f_meas += (self.dp - self.f_meas) * lag_gain(dt, p.force_lag)

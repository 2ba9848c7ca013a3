"""The operating point of the loop on the simulated soil, and the soil's velocity stiffness there.

Contract: :func:`operating_point` finds the steady slip on a slip curve
(:class:`~hilsplc.sim.soil.SlipCurve`) where the drawbar pull balances the loop's resisting
force, and ``c_s = -dDP/dv`` at it; :func:`model_operating_point` builds that curve from a
:class:`~.loop.Loop`'s ``sim.testbed`` parameters through the soil model's public API
(:func:`hilsplc.sim.soil.slip_curve`). Raises StabilityError when there is none.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from hilsplc.analysis.loop import Loop
from hilsplc.errors import StabilityError, StationError
from hilsplc.sim.soil import SlipCurve, WheelGeometry, slip_curve
from hilsplc.sim.soil_file import testbed_soil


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


def operating_point(curve: SlipCurve, r_omega: float, F_res: float, b: float = 0.0, *, r: float = float("nan"),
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
    try:
        soil = testbed_soil(bed, loop.station_dir, "devices.testbed")
        curve = slip_curve(WheelGeometry(bed["r"], bed["b"]), soil, float(bed["W"]))
    except (ValueError, StationError) as exc:
        raise StabilityError(f"soil model: {exc}") from None
    r_omega = bed["r"] * math.radians(loop.omega)
    return operating_point(curve, r_omega, loop.F_D + loop.F_vir, loop.b, r=bed["r"], W=bed["W"])

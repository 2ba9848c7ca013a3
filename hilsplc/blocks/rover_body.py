"""The ``rover.body`` block: longitudinal dynamics of a rover of N wheels on a terrain profile.

Contract. The rover is a rigid body of mass ``M`` and pitch inertia ``I`` with its centre of
gravity (CG) ``h_cg`` above the ground line through the wheel contacts and wheels at the
offsets ``wheel_x`` (along the body, + forward of the CG; wheel ``i`` is the ``i``-th entry,
1-based in signal names). The terrain is :class:`~.rover_terrain.Terrain` (``terrain_x``,
``terrain_slope``). Each scan, with the state of the previous scan (positions ``x_i``, pitch
``theta``, wheel slopes ``theta_i``, loads ``W_i``; ``delta_i = theta_i - theta``):

    F_i   = DP_i cos(delta_i) - W_i sin(delta_i)        wheel i's force along the body
    F_t   = sum F_i - M g sin(theta) - F_D - sum loads + sum forces
    a     = F_t / M
    v     = v_{t-1} + F_t dt / (M + dt c_v)         form implicit (the default)
          = the damping form of hils.dynamics       forms paper, effective_mass, viscous
            (:func:`~.dynamics.damped_velocity`)
    x_cg += v cos(theta) dt,   x_i = x_cg + wheel_x_i cos(theta)

**The implicit form** is the body's own equation ``M dv/dt = F_t(v)`` stepped by backward Euler,
linearised with ``c_v``, the soil's velocity stiffness summed over the wheels (``-dF_t/dv`` at the
operating point, ``sum_i dDP_i/ds / (r omega)``). Its steady state does not depend on ``c_v``, and
it adds no mass: a force that does not answer the motion accelerates the rover by ``F_t / M`` less the
``dt c_v / M`` of the linearisation, and a soil of stiffness ``c`` brings the velocity to its steady
value by the factor ``1 - dt c / (M + dt c_v)`` a scan. That is stable for every ``c < 2 (M / dt +
c_v)`` (the discrete loop of ``docs/physics.md`` section 2 with the mass ``M`` and no ``d``), and with
``c_v`` near ``c`` a steady value is reached within a scan or two, as the physical rover (time
constant ``M / c``, 16 ms for the 4-wheel stations) reaches it within one. The paper's forms exist for
comparison: ``effective_mass`` steps by ``(1 - d) a dt``, a rover of ``M / (1 - d)`` (4,079 kg at
``d = 0.994`` for 24.5 kg), which the slope's transient then follows.

The implicit form holds the rover at ``v0`` for the first scan: the brakes are released at ``t = 0``
with the drives holding, and the wheels' commands act from the next scan (as on the rig, at the first
scan nothing has moved yet). Without that, a rover started on a slope slid back in the first scan:
the soil at rest gives no force in the quasi-static model (a wheel at rest has no slip to shear
with), so the grade alone acted.

``DP_i`` is the signal ``DP_i`` (the virtual wheels') or, for the hardware wheel
(``hardware_wheel``), ``F_hat`` (the testbed's measured force). Then the new pitch is the
chassis line through the front-most and rear-most wheels, ``theta = atan2(z_f - z_r, x_f - x_r)``,
and the normal loads solve the pitch-plane balance (small ``delta_i``)::

    sum W_i          = M g cos(theta)
    sum W_i wheel_x_i = I theta'' - h_cg sum F_i     (theta'' by finite differences of theta)

``suspension: rigid`` (springs of equal stiffness on a rigid chassis) takes the loads linear in
``wheel_x`` (the least-norm solution; with two axles the exact two-axle result, with one wheel
``W = M g cos theta``). ``suspension: rocker_bogie`` (6 wheels; per side front, middle, rear:
wheels 1-3 one side, 4-6 the other) splits each side's half of both sums between the front wheel
and the free bogie pivot at ``bogie_x``, and the bogie's share between its two wheels by the
lever rule. A load that comes out negative (a lifted wheel) is written as 0 (the others are not
re-solved). The loads, pitch and positions written are the ones the wheels see in the next scan.

The hardware wheel's load: ``hardware_load: actuated`` writes ``W_cmd`` (the computed load for
the rig's vertical actuator, ``sim.testbed`` reads it); ``fixed`` writes ``W_err = W_k - W_fixed``
and keeps its mean and largest magnitude over the run (:meth:`RoverBody.load_mismatch`).

Before the first scan ``v_{t-1} = v_{t-2} = v0``, the pitch and loads are those at rest at ``x0``
(the traction holding the rover: ``sum F_i = M g sin(theta)``). A velocity that is not finite
faults the run. Per scan: no allocation but floats, no dict, one bisection per wheel on the
terrain's knots.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, ClassVar

from hilsplc.blocks.dynamics import damped_velocity, form_index, net_force
from hilsplc.blocks.rover_terrain import Terrain
from hilsplc.contract.component import Block, Context, Ports
from hilsplc.contract.params import Param
from hilsplc.errors import FaultError, StationError

G = 9.80665
"""Standard gravity [m/s^2]."""

BODY_FORMS = ("implicit", "paper", "effective_mass", "viscous")
_IMPLICIT = -1
"""The index of the implicit form (the others are :data:`~.dynamics.FORMS`')."""


def _distinct(names: tuple[str, ...]) -> str | None:
    return "names must not repeat" if len(set(names)) != len(names) else None


def wheel_signals(prefix: str, n: int) -> tuple[str, ...]:
    """The indexed signal names of ``n`` wheels: ``prefix_1 .. prefix_n``."""
    return tuple(f"{prefix}_{i}" for i in range(1, n + 1))


class RoverBody(Block):
    """Rover body: sums the wheels' forces, grade and virtual loads; integrates v; writes each wheel's W_i, x_i."""

    TYPE = "rover.body"
    PARAMS: ClassVar[tuple[Param, ...]] = (
        Param("M", unit="kg", minimum=0.0, exclusive_minimum=True, doc="mass of the rover"),
        Param("I_pitch", default=0.0, minimum=0.0, doc="pitch inertia about the CG [kg m^2, a bare number]"),
        Param("h_cg", unit="m", default=0.0, minimum=0.0, doc="height of the CG above the ground line"),
        Param("wheel_x", "list", unit="m", doc="each wheel's offset from the CG along the body (+ forward)"),
        Param("suspension", "choice", default="rigid", choices=("rigid", "rocker_bogie"),
              doc="rigid: loads linear in wheel_x (equal springs); rocker_bogie: 6 wheels, lever rule"),
        Param("bogie_x", "list", unit="m", default=(),
              doc="rocker_bogie: the bogie pivot's offset on each side [left, right]"),
        Param("terrain_x", "list", unit="m", default=(), doc="terrain knots' positions (increasing)"),
        Param("terrain_slope", "list", unit="deg", default=(), doc="slope at each knot (+: uphill in +x)"),
        Param("x0", unit="m", default=0.0, doc="initial position of the CG"),
        Param("v0", unit="m/s", default=0.0, doc="initial velocity"),
        Param("F_D", unit="N", default=0.0, doc="constant resistance at the CG (e.g. a slide guide)"),
        Param("d", unit="1", default=0.994, minimum=0.0, maximum=1.0, doc="damping coefficient"),
        Param("form", "choice", default="implicit", choices=BODY_FORMS,
              doc="implicit: backward Euler of M dv/dt = F_t with c_v (no added mass); or a damping form of "
                  "hils.dynamics (adaptive excepted), for comparison"),
        Param("c_v", unit="N s/m", default=None, nullable=True, minimum=0.0,
              doc="form implicit: the soil's velocity stiffness summed over the wheels, -dF_t/dv [N s/m]"),
        Param("loads", "names", default=(), check=_distinct, doc="signals [N] subtracted from F_t"),
        Param("forces", "names", default=(), check=_distinct, doc="signals [N] added to F_t"),
        Param("hardware_wheel", "int", default=None, nullable=True, minimum=1,
              doc="the wheel on the rig (its force is F_hat); null: every wheel virtual"),
        Param("hardware_load", "choice", default="fixed", choices=("fixed", "actuated"),
              doc="actuated: write W_cmd for the rig's load actuator; fixed: report W_err against W_fixed"),
        Param("W_fixed", unit="N", default=None, nullable=True, minimum=0.0,
              doc="hardware_load fixed: the rig's constant vertical load"),
        Param("g", unit="m/s^2", default=G, minimum=0.0, exclusive_minimum=True, doc="gravity"),
    )

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Context):
        super().__init__(name, params, ctx)
        p = params
        key = f"blocks.{name}"
        n = len(p["wheel_x"])
        if not 1 <= n <= 8:
            raise StationError(f"expected 1 to 8 wheels, got {n}", key=f"{key}.wheel_x")
        self.n = n
        hw = p["hardware_wheel"]
        if hw is not None and hw > n:
            raise StationError(f"wheel {hw} does not exist (the rover has {n})", key=f"{key}.hardware_wheel")
        if hw is not None and p["hardware_load"] == "fixed" and p["W_fixed"] is None:
            raise StationError("hardware_load: fixed needs W_fixed (the rig's load)", key=f"{key}.W_fixed")
        if p["suspension"] == "rocker_bogie":
            if n != 6:
                raise StationError(f"rocker_bogie needs 6 wheels, got {n}", key=f"{key}.suspension")
            if len(p["bogie_x"]) != 2:
                raise StationError("expected [left, right] bogie pivot offsets", key=f"{key}.bogie_x")
            wx, bx = p["wheel_x"], p["bogie_x"]
            for side in (0, 1):
                f, m, r = wx[3 * side:3 * side + 3]
                if not f > bx[side] or not m > bx[side] > r:
                    raise StationError(f"side {side + 1}: expected front > bogie pivot and middle > pivot > rear, "
                                       f"got {f:g}, {m:g}, {r:g} around {bx[side]:g}", key=f"{key}.bogie_x")
        if p["form"] == "implicit" and p["c_v"] is None:
            raise StationError("form implicit needs c_v, the soil's velocity stiffness summed over the wheels "
                               "(sum of dDP_i/ds / (r omega); docs/rover.md)", key=f"{key}.c_v")
        if len(p["terrain_x"]) != len(p["terrain_slope"]):
            raise StationError(f"terrain_x has {len(p['terrain_x'])} values, terrain_slope "
                               f"{len(p['terrain_slope'])}", key=f"{key}.terrain_slope")
        try:
            self.terrain = Terrain([(x, math.radians(s)) for x, s in zip(p["terrain_x"], p["terrain_slope"])])
        except ValueError as exc:
            raise StationError(str(exc), key=f"{key}.terrain_x") from None
        self._wrote = set(self._writes())
        used = set(p["loads"]) | set(p["forces"])
        if used & self._wrote or set(p["loads"]) & set(p["forces"]):
            raise StationError("loads and forces must be distinct signals the body does not write",
                               key=f"{key}.loads")

    def _writes(self) -> dict[str, str]:
        n, hw = self.n, self.params["hardware_wheel"]
        writes = {"F_t": "N", "a": "m/s^2", "v": "m/s", "x_rover": "m", "theta": "rad"}
        writes.update({s: "N" for s in wheel_signals("W", n)})
        writes.update({s: "m" for s in wheel_signals("x", n)})
        if hw is not None:
            writes["W_cmd" if self.params["hardware_load"] == "actuated" else "W_err"] = "N"
        return writes

    def _force_signals(self) -> tuple[str, ...]:
        hw = self.params["hardware_wheel"]
        return tuple("F_hat" if i == hw else f"DP_{i}" for i in range(1, self.n + 1))

    def ports(self) -> Ports:
        reads = {s: "N" for s in self._force_signals()}
        reads.update({s: "N" for s in self.params["loads"]})
        reads.update({s: "N" for s in self.params["forces"]})
        return Ports(reads=reads, writes=self._writes())

    def on_bind(self) -> None:
        s, p, n = self.slot, self.params, self.n
        self._i_f = [s[k] for k in self._force_signals()]
        self._i_loads = [s[k] for k in p["loads"]]
        self._i_forces = [s[k] for k in p["forces"]]
        self._i_ft, self._i_a, self._i_v = s["F_t"], s["a"], s["v"]
        self._i_xr, self._i_th = s["x_rover"], s["theta"]
        self._i_w = [s[k] for k in wheel_signals("W", n)]
        self._i_x = [s[k] for k in wheel_signals("x", n)]
        hw = p["hardware_wheel"]
        self._hw = -1 if hw is None else hw - 1
        self._i_wcmd = s.get("W_cmd", -1)
        self._i_werr = s.get("W_err", -1)
        self._w_fixed = 0.0 if p["W_fixed"] is None else float(p["W_fixed"])
        self._off = [float(x) for x in p["wheel_x"]]
        self._uoff = sorted(set(self._off), reverse=True)  # distinct offsets, front first
        self._umap = [self._uoff.index(x) for x in self._off]
        self._front, self._rear = 0, len(self._uoff) - 1
        nu = len(self._uoff)
        self._ux, self._usl, self._ucd, self._usd = [0.0] * nu, [0.0] * nu, [1.0] * nu, [0.0] * nu
        self._constant = len(p["terrain_x"]) <= 1  # one slope everywhere: pitch and deltas never change
        self._m, self._inertia, self._h, self._g = p["M"], p["I_pitch"], p["h_cg"], p["g"]
        self._fd, self._d, self._dt = p["F_D"], p["d"], self.ctx.period
        self._form = _IMPLICIT if p["form"] == "implicit" else form_index(p["form"])
        self._mass_step = self._dt / (self._m + self._dt * float(p["c_v"] or 0.0))  # implicit: dt / (M + dt c_v)
        self._rocker = p["suspension"] == "rocker_bogie"
        self._bogie = [float(x) for x in p["bogie_x"]]
        off = self._off
        s1, s2 = sum(off), sum(x * x for x in off)
        det = n * s2 - s1 * s1
        self._lin = (n, s1, s2, det if abs(det) > 1e-12 * max(1.0, s2 * n) else 0.0)
        self._wheel_x = [0.0] * n  # x_i
        self._slope = [0.0] * n    # theta_i
        self._cos_d = [1.0] * n    # cos(delta_i)
        self._sin_d = [0.0] * n
        self._load = [0.0] * n     # W_i (the previous scan's, as written)

    def reset(self) -> None:
        p, img = self.params, self.image
        self._v1 = self._v2 = p["v0"]
        self._released = False
        self._x = p["x0"]
        self._th = self._th1 = self._th2 = 0.0
        self._cos_th = 1.0
        constant, self._constant = self._constant, False
        self._place()  # pitch at rest at x0 (iterated twice: the wheels' positions depend on it)
        self._place()
        self._constant = constant
        self._th1 = self._th2 = self._th
        self._solve_loads(self._m * self._g * math.sin(self._th), 0.0)
        img[self._i_v] = self._v1
        img[self._i_ft] = img[self._i_a] = 0.0
        self._err_sum = self._err_max = 0.0
        self._err_n = 0
        self._write_state()

    def _place(self) -> None:
        """Wheel positions, their slopes and the chassis pitch from ``self._x`` and the current pitch.

        Once per distinct offset (a left and a right wheel share theirs); on a constant slope only
        the positions move."""
        c = self._cos_th
        x, xs = self._x, self._wheel_x
        if self._constant:
            off = self._off
            for i in range(self.n):
                xs[i] = x + off[i] * c
            return
        terrain, uoff, ux, usl, ucd, usd = self.terrain, self._uoff, self._ux, self._usl, self._ucd, self._usd
        nu = len(uoff)
        for u in range(nu):
            xi = x + uoff[u] * c
            ux[u] = xi
            usl[u] = terrain.slope(xi)
        th = terrain.pitch(ux[self._front], ux[self._rear]) if nu > 1 else usl[0]
        self._th = th
        self._cos_th = math.cos(th)
        for u in range(nu):
            delta = usl[u] - th
            ucd[u] = math.cos(delta)
            usd[u] = math.sin(delta)
        umap, cd, sd = self._umap, self._cos_d, self._sin_d
        for i in range(self.n):
            k = umap[i]
            xs[i] = ux[k]
            cd[i] = ucd[k]
            sd[i] = usd[k]

    def _solve_loads(self, traction: float, th_dd: float) -> None:
        """The normal loads from the pitch-plane balance (module docstring) into ``self._load``."""
        fn = self._m * self._g * math.cos(self._th)
        mo = self._inertia * th_dd - self._h * traction
        w = self._load
        if self._rocker:
            off, bx = self._off, self._bogie
            for side in (0, 1):
                j = 3 * side
                xf, xm, xr, xb = off[j], off[j + 1], off[j + 2], bx[side]
                wf = (0.5 * mo - xb * 0.5 * fn) / (xf - xb)
                bogie = 0.5 * fn - wf
                wm = bogie * (xb - xr) / (xm - xr)
                w[j], w[j + 1], w[j + 2] = wf, wm, bogie - wm
        else:
            n, s1, s2, det = self._lin
            if det == 0.0:
                alpha, beta = fn / n, 0.0
            else:
                alpha = (fn * s2 - s1 * mo) / det
                beta = (n * mo - s1 * fn) / det
            off = self._off
            for i in range(n):
                w[i] = alpha + beta * off[i]
        for i in range(self.n):
            if w[i] < 0.0:
                w[i] = 0.0

    def _write_state(self) -> None:
        img, w, xs = self.image, self._load, self._wheel_x
        for i in range(self.n):
            img[self._i_w[i]] = w[i]
            img[self._i_x[i]] = xs[i]
        img[self._i_xr] = self._x
        img[self._i_th] = self._th
        hw = self._hw
        if hw >= 0:
            if self._i_wcmd >= 0:
                img[self._i_wcmd] = w[hw]
            else:
                img[self._i_werr] = w[hw] - self._w_fixed

    def update(self, t: float) -> None:
        img = self.image
        cd, sd, w = self._cos_d, self._sin_d, self._load
        traction = 0.0
        i_f = self._i_f
        for i in range(self.n):
            traction += img[i_f[i]] * cd[i] - w[i] * sd[i]
        th = self._th
        f_t = net_force(img, traction - self._m * self._g * math.sin(th) - self._fd, self._i_loads, self._i_forces)
        a = f_t / self._m
        v1 = self._v1
        if self._form == _IMPLICIT:
            v = v1 + f_t * self._mass_step if self._released else v1  # the first scan: held (module docstring)
            self._released = True
        else:
            v = damped_velocity(self._form, v1, self._v2, a, self._dt, self._d)
        if v - v != 0.0:
            raise FaultError(f"velocity is not finite (v = {v}, sum of wheel forces = {traction}): the loop "
                             "diverged; see 'hilsplc stability'", component=f"blocks.{self.name}")
        self._v2, self._v1 = v1, v
        self._x += v * self._cos_th * self._dt
        self._place()
        dt = self._dt
        th_dd = (self._th - 2.0 * self._th1 + self._th2) / (dt * dt)
        self._th2, self._th1 = self._th1, self._th
        self._solve_loads(traction, th_dd)
        img[self._i_ft] = f_t
        img[self._i_a] = a
        img[self._i_v] = v
        self._write_state()
        if self._i_werr >= 0:
            err = img[self._i_werr]
            self._err_sum += err
            self._err_n += 1
            if abs(err) > self._err_max:
                self._err_max = abs(err)

    def load_mismatch(self) -> tuple[float, float] | None:
        """``(mean, largest |.|)`` [N] of ``W_k - W_fixed`` over the scans so far (hardware_load fixed;
        None otherwise or before the first scan)."""
        if self._i_werr < 0 or self._err_n == 0:
            return None
        return self._err_sum / self._err_n, self._err_max

    def info(self) -> Mapping[str, Any]:
        """Facts for a run's summary: the wheel count and, with a fixed rig load, the load mismatch."""
        out: dict[str, Any] = {"wheels": self.n, "suspension": self.params["suspension"]}
        mm = self.load_mismatch()
        if mm is not None:
            out["W_mismatch_mean"], out["W_mismatch_max"] = mm
        return out


BLOCKS = [RoverBody]

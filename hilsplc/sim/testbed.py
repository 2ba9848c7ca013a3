"""The simulated single-wheel testbed: the physics behind the simulated devices.

State: carriage position ``x`` and velocity ``v``, wheel angular velocity ``omega``,
sinkage ``h``, the steady soil force ``DP`` and the measured force ``F_meas``.
The model, in continuous time, with the commands last written by the devices held between scans:

* wheel motor: first-order lag ``tau_motor`` of ``omega`` to the command;
* slip ``s`` from ``v`` and ``r*omega`` (:func:`~hilsplc.sim.soil.slip_ratio`),
  soil force ``DP`` and steady sinkage ``h_ss`` from a Wong-Reece table at the
  station's vertical load, for either direction of travel and rotation
  (:func:`~hilsplc.sim.soil.make_soil_at`: continuous, odd under mirroring ``v`` and ``omega``;
  quasi-static in slip; zero when wheel and carriage rest);
* sinkage relaxes to ``h_ss`` with time constant ``tau_sinkage``;
* the measured force (soil plus sensor chain) lags ``DP`` with ``force_lag``;
* carriage, ball screw attached (``servo``, HILS): ``v`` follows the commanded
  velocity with a first-order servo lag ``tau_servo``;
  ball screw detached (``free``, self-propelled): ``m_c dv/dt = DP - F_D - F_load``
  with Coulomb guide friction ``F_D`` (the carriage sticks while ``|DP - F_load| <= F_D``
  at rest), integrated implicitly (the equation is stiff: ms time constant);
* the load ``F_load`` is a cable spring (``F_load_slack``, the default): it pulls while the
  carriage is at or ahead of its attach point ``x >= F_load_attach`` and is slack behind it (0).
  At the attach point the cable's force is anything in ``[0, F_load]``: a carriage pulled back
  across it stays there (``x = F_load_attach``, ``v = 0``) while the soil's force at rest ``DP0``
  can be held, ``-F_D <= DP0 <= F_load + F_D``, the stall of a wheel that cannot pull its load;
  ``F_load_slack: false`` is the former load that pulls wherever the carriage is;
* ``dx/dt = v``;
* optionally a vertical load actuator (a ``sim.load_actuator`` device, the input ``W_cmd``): the
  soil then carries the commanded load, held between scans, instead of ``W``: the model at the
  actuator's grid of loads interpolated in W (:class:`~hilsplc.sim.loaded_soil.LoadedSoil`, the
  rover's virtual wheels' model); without one, the load is ``W``;
* optionally a physical rigid bar (``obstacle_x`` not none): the edge force ``F_obs(x, h)`` of
  :class:`~hilsplc.sim.bar.BarProfile` (the model of ``hils.obstacle``, with this
  testbed's ``r`` and ``W`` and the sinkage state ``h``) resists the wheel: the free carriage
  obeys ``m_c dv/dt = DP - F_D - F_load - F_obs`` and the force sensor measures ``DP - F_obs``
  (in both modes: a bar on the HILS rig is felt through the sensor). Without a bar nothing
  changes.

:meth:`Testbed.advance_to` integrates it from one scan to the next in sub-steps of
``dt = T / ceil(T / substep)`` (``T`` the scan's length): per sub-step each lag closes
``1 - exp(-dt/tau)`` of its gap to its input, the motor and servo lags first, then the soil
is evaluated at the new ``v`` and ``omega`` and the force and sinkage lags move towards it,
then ``x += v dt``. The motor and servo lags have held inputs, so this is their exact solution
at every sub-step instant (zero-order hold); the force and sinkage lags see the soil held over
each sub-step at its end value (first order in ``dt``). This discrete model is the one
``hilsplc stability`` analyses "with the lags" (it reads ``substep``). It is evaluated in one
of two ways:

* **whole scan** (servo carriage, no bar, ``integration: scan``, the default): the recursion
  summed in closed form. ``omega``, ``v`` and ``x`` at the scan's end exactly; the force and
  the sinkage as the sum of the soil at the sub-step instants weighted by the lag's discrete
  kernel, with the soil between three sub-step instants (``j = 0``, the previous scan's end
  state, ``n // 2`` and ``n``) interpolated by the quadratic in ``y = 1 - exp(-t/tau_servo)``
  (``tau_motor`` if the servo lag is zero). Exact (to rounding) when the soil output at the
  sub-step instants is a quadratic of ``y``: a constant or linearised soil, or any soil with two
  sub-steps or fewer; otherwise the error is that of quadratic interpolation of the soil over the
  scan's range of slip: third order in that range where the table is smooth, plus, where the
  range holds a node of the (piecewise-linear) table, the order of its slope jump times the
  range; and first order in a simultaneous change of ``omega`` if ``tau_motor`` differs from
  ``tau_servo``. On ``sim-exp1-hils`` the force differs from the sub-steps' by 9 mN at most (at
  the second scan, where the carriage starts) and by 1e-8 N after 10 s. Two soil evaluations a
  scan instead of ``n``. Where both wheel and carriage rest a node has no slip (``DP = 0``, the
  sinkage holds) as in the sub-steps; a scan that starts at rest takes its first node's values
  from the middle one (the limit at ``t = 0+``).
* **sub-steps** one by one (the free carriage, whose implicit step is the one place where the
  soil's non-linearity enters the dynamics of ``v`` and needs them; a bar, whose edge force
  depends on the path of ``x`` and ``h``; or ``integration: substep``, the reference).

Time comes only from the station clock, through the scan time the devices pass.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, ClassVar, NamedTuple

from hilsplc.contract.component import Context, Device
from hilsplc.contract.params import Param
from hilsplc.errors import DeviceError, StationError
from hilsplc.sim.bar import BarProfile
from hilsplc.sim.loaded_soil import LoadedSoil
from hilsplc.sim.soil import SlipCurve, SoilAt, WheelGeometry, make_soil_at, slip_curve
from hilsplc.sim.soil_file import testbed_soil

_REST = 1e-7  # [m/s] below this both rim speed and carriage speed count as at rest


_curve = slip_curve  # the soil model's public builder (cached there)


class Testbed(Device):
    """Simulated single-wheel testbed on soft soil (wheel, soil model, carriage); no signals of its own."""

    TYPE = "sim.testbed"
    SIMULATED = True
    SHARED_RESOURCE = True  # no signals of its own: the sim devices use it through ctx.lookup
    PARAMS = (
        Param("r", unit="m", default=0.10, minimum=0.01, maximum=2.0, doc="wheel radius"),
        Param("b", unit="m", default=0.10, minimum=0.01, maximum=2.0, doc="wheel width"),
        Param("W", unit="N", default=60.0, minimum=1.0, doc="vertical load on the wheel"),
        Param("F_D", unit="N", default=4.33, minimum=0.0, doc="Coulomb friction of the slide guide (free carriage)"),
        Param("F_load", unit="N", default=0.0, minimum=0.0,
              doc="constant traction load, e.g. a constant-force spring (free carriage)"),
        Param("F_load_slack", "bool", default=True,
              doc="the load is a cable: it pulls only while x >= F_load_attach, slack behind (false: always)"),
        Param("F_load_attach", unit="m", default=0.0,
              doc="carriage position of the load's attach point (the carriage starts at x = 0)"),
        Param("m_c", unit="kg", default=10.0, minimum=0.01, doc="mass of the moving frame (free carriage)"),
        Param("tau_servo", unit="s", default=0.05, minimum=0.0, doc="carriage servo lag (ball screw attached)"),
        Param("tau_motor", unit="s", default=0.05, minimum=0.0, doc="wheel motor lag"),
        Param("force_lag", unit="s", default=0.05, minimum=0.0, doc="lag of the measured force behind the soil force"),
        Param("tau_sinkage", unit="s", default=1.0, minimum=0.0, doc="relaxation time of the sinkage"),
        Param("substep", unit="s", default=0.005, minimum=1e-5, maximum=0.1,
              doc="largest integration step (the whole-scan step sums the same sub-steps)"),
        Param("integration", "choice", default="scan", choices=("scan", "substep"),
              doc="servo carriage without a bar: scan = the sub-steps summed in closed form, the soil "
                  "interpolated between three of them; substep = one by one (the reference)"),
        # Terramechanics (Toyoura sand defaults, see docs/physics.md)
        Param("c", unit="Pa", default=0.0, minimum=0.0, doc="soil cohesion"),
        Param("phi", unit="deg", default=38.0, minimum=0.0, maximum=89.0, doc="internal friction angle"),
        Param("n", unit="1", default=1.703, minimum=0.1, maximum=5.0, doc="sinkage exponent"),
        Param("k_c", unit="1", default=0.0, minimum=0.0, doc="k'_c (Reece)"),
        Param("k_phi", unit="1", default=122.7, minimum=0.0, doc="k'_phi (Reece)"),
        Param("rho", unit="kg/m^3", default=1490.0, minimum=0.0, doc="bulk density"),
        Param("K", unit="m", default=0.0283, minimum=1e-5, doc="shear deformation modulus"),
        Param("a0", unit="1", default=0.40, minimum=0.0, maximum=1.0, doc="theta_m/theta_f at s = 0"),
        Param("a1", unit="1", default=0.15, minimum=-1.0, maximum=1.0, doc="theta_m/theta_f slope in |s|"),
        Param("kappa", "list", unit="1", default=(2.1033, -1.9494, 0.8151),
              doc="exit-angle fit kappa(|s|) = k2 s^2 + k1 s + k0, as [k2, k1, k0]"),
        Param("soil", "str", default=None, nullable=True,
              doc="a soil file: a name of hilsplc's soils (toyoura, ...) or a path relative to the station file; "
                  "it sets c, phi, n, k_c, k_phi, rho, K, a0, a1 and kappa (docs/calibration.md)"),
        # A physical rigid bar across the track (paper Exp. 3), off by default
        Param("obstacle_x", unit="m", default=None, nullable=True,
              doc="carriage position x at which the wheel centre is above the bar's front edge (none: no bar)"),
        Param("obstacle_height", unit="m", default=0.03, minimum=0.0, exclusive_minimum=True,
              doc="height of the bar"),
        Param("obstacle_buried", unit="m", default=0.0, minimum=0.0, doc="depth of the bar below the surface"),
        Param("obstacle_width", unit="m", default=0.03, minimum=0.0, doc="width of the bar along the travel"),
        Param("obstacle_mu", unit="1", default=0.0, minimum=0.0, maximum=10.0,
              doc="friction coefficient of the driven wheel on the edge"),
        Param("obstacle_descent", "bool", default=True,
              doc="the rear edge pushes the wheel forward as it rolls down"),
    )
    MODES: ClassVar[tuple[str, ...]] = ("servo", "free")

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Context):
        super().__init__(name, params, ctx)
        p = params
        if len(p["kappa"]) != 3:
            raise StationError("expected three numbers [k2, k1, k0]", location=None,
                               key=f"devices.{name}.kappa")
        try:
            self.geom = WheelGeometry(p["r"], p["b"])
        except ValueError as exc:
            raise StationError(str(exc), key=f"devices.{name}") from None
        self.soil = testbed_soil(p, ctx.station_dir, f"devices.{name}")
        self.bar: BarProfile | None = None
        if p["obstacle_x"] is not None:
            exposed = p["obstacle_height"] - p["obstacle_buried"]
            if exposed < 0.0:
                raise StationError("obstacle_buried must not exceed obstacle_height",
                                   key=f"devices.{name}.obstacle_buried")
            try:
                self.bar = BarProfile(p["obstacle_x"], exposed, p["obstacle_width"], p["r"], p["W"],
                                      mu=p["obstacle_mu"], transfer=True, descent=p["obstacle_descent"],
                                      f_max=100.0 * p["W"])
            except ValueError as exc:
                raise StationError(str(exc), key=f"devices.{name}.obstacle_height") from None
        self.mode: str | None = None
        self.curve: SlipCurve | None = None
        self.whole_scan = False  # set at activate: advance whole scans (module docstring)
        self.loaded: LoadedSoil | None = None  # the soil over loads, with a load actuator
        self._node0: tuple[float, float, float | None, float | None] | None = None  # v, omega, DP, h_ss
        self.reset_state()

    def reset_state(self) -> None:
        self.t = 0.0
        self.x = 0.0
        self.v = 0.0
        self.omega = 0.0
        self.h = 0.0
        self.s = 0.0
        self.dp = 0.0
        self.f_meas = 0.0
        self.v_cmd = 0.0
        self.omega_cmd = 0.0
        self.f_obs = 0.0
        self._started = False
        self.w_cmd = float(self.params["W"])  # a load actuator's command (W until the first one)
        if self.bar is not None:
            self.bar.reset()
            self.bar.W = self.w_cmd

    def attach_carriage(self, mode: str) -> None:
        """Called by the carriage device: ``servo`` (ball screw attached) or ``free`` (self-propelled)."""
        if mode not in self.MODES:
            raise ValueError(mode)
        if self.mode is not None and self.mode != mode:
            raise DeviceError(self.name, f"two carriages attached ({self.mode} and {mode})")
        self.mode = mode

    def attach_load_actuator(self, loads: tuple[float, ...]) -> None:
        """Called by a ``sim.load_actuator`` in its configure: from now on the soil carries the load
        :meth:`set_load` commands, its model solved at ``loads`` [N] and interpolated in W."""
        if self.loaded is not None:
            raise DeviceError(self.name, "two load actuators attached")
        try:
            self.loaded = LoadedSoil(self.geom, self.soil, loads)
        except ValueError as exc:
            raise DeviceError(self.name, f"soil model over loads: {exc}") from None
        self._soil_at = self._make_soil_at()

    def set_load(self, W: float) -> None:
        """The load actuator's command [N], held until the next one (only with a load actuator)."""
        if W != self.w_cmd:
            self.w_cmd = W
            self._node0 = None  # the cached soil of the scan's first node was at the former load
            if self.bar is not None:
                self.bar.W = W

    def on_configure(self) -> None:
        if self.curve is None:
            try:
                self.curve = _curve(self.geom, self.soil, float(self.params["W"]))
            except ValueError as exc:
                raise DeviceError(self.name, f"soil model: {exc}") from None
        self._h_at = self.curve.sinkage
        self._soil_at = self._make_soil_at()
        self._r = float(self.params["r"])
        self._substep = float(self.params["substep"])
        self._dt = -1.0

    def on_activate(self) -> None:
        self.reset_state()
        self.t = 0.0  # the testbed lives in scan time, which starts at 0 with the first scan
        self.h = self._h_at(0.0)
        # the carriages attach in their own configure: the way of integrating is known from here on
        self.whole_scan = (self.mode != "free" and self.bar is None
                           and self.params["integration"] == "scan")
        self._plan: _ScanPlan | None = None
        self._node0 = None

    def advance_to(self, t: float) -> None:
        """Integrate the testbed up to station time ``t`` [s] (no-op if already there).

        In whole scans (:attr:`whole_scan`, see the module docstring: lags exact, soil by
        product quadrature) or in sub-steps of at most ``substep``."""
        span = t - self.t
        if span <= 0.0:
            return
        if self.whole_scan:
            self._advance_scan(span)
        else:
            self._advance_substeps(span)
        self.t = t

    def _advance_scan(self, span: float) -> None:
        """The sub-stepped model over ``span`` seconds in closed form, servo carriage without a bar
        (module docstring): ``omega``, ``v`` and ``x`` exact; ``F_meas`` and ``h`` from the soil at
        three sub-step instants and the weights of :func:`_scan_plan`. The first node's soil is the
        previous scan's last when the state is still the one left there (it is, unless the state
        was set from outside or a zero lag jumped), else it is evaluated."""
        plan = self._plan
        if plan is None or abs(span - plan[0]) > 1e-9 * span:
            plan = self._plan = _scan_plan(span, self.params)
        _, zs0, zs1, zs2, zm0, zm1, zm2, x_gain, wf0, wf1, wf2, wh0, wh1, wh2 = plan
        r, soil_at = self._r, self._soil_at
        omega_cmd, v_cmd = self.omega_cmd, self.v_cmd
        d_omega, d_v = self.omega - omega_cmd, self.v - v_cmd
        h0, f0 = self.h, self.f_meas
        # node 0 (t = 0+: a zero lag has already jumped to its command); rest: dp None
        v_a = self.v if zs0 else v_cmd
        w_a = self.omega if zm0 else omega_cmd
        node0 = self._node0
        if node0 is not None and node0[0] == v_a and node0[1] == w_a:
            dp_a, hs_a = node0[2], node0[3]
        else:
            rw = r * w_a
            if -_REST < rw < _REST and -_REST < v_a < _REST:
                dp_a = hs_a = None
            else:
                _, dp_a, hs_a = soil_at(v_a, rw)
        # node 1, the middle
        v_b, rw = v_cmd + d_v * zs1, r * (omega_cmd + d_omega * zm1)
        if -_REST < rw < _REST and -_REST < v_b < _REST:
            dp_b, hs_b = 0.0, h0
        else:
            _, dp_b, hs_b = soil_at(v_b, rw)
        # node 2, the end: the new state
        v_c, w_c = v_cmd + d_v * zs2, omega_cmd + d_omega * zm2
        rw = r * w_c
        if -_REST < rw < _REST and -_REST < v_c < _REST:
            self._node0 = (v_c, w_c, None, None)
            self.s = self.dp = dp_c = 0.0
            hs_c = h0
        else:
            self.s, dp_c, hs_c = soil_at(v_c, rw)
            self.dp = dp_c
            self._node0 = (v_c, w_c, dp_c, hs_c)
        # a scan that starts at rest (DP and h_ss are None together): the middle node's values (the limit at 0+)
        if dp_a is None or hs_a is None:
            dp_a, hs_a = dp_b, hs_b
        self.f_meas = f0 + wf0 * (dp_a - f0) + wf1 * (dp_b - f0) + wf2 * (dp_c - f0)
        self.h = h0 + wh0 * (hs_a - h0) + wh1 * (hs_b - h0) + wh2 * (hs_c - h0)
        self.x += v_cmd * span + d_v * x_gain
        self.omega, self.v = w_c, v_c

    def _advance_substeps(self, span: float) -> None:
        """``span`` seconds in ``n = ceil(span / substep)`` equal sub-steps (module docstring)."""
        n = int(math.ceil(span / self._substep - 1e-9))
        dt = span / n
        if dt != self._dt:
            self._set_step(dt)
        a_motor, a_servo, a_force, a_sink = self._alphas
        r = self._r
        free = self.mode == "free"
        soil_at = self._soil_at
        omega, v, x, h, f_meas = self.omega, self.v, self.x, self.h, self.f_meas
        omega_cmd, v_cmd = self.omega_cmd, self.v_cmd
        s, dp = self.s, self.dp
        bar = self.bar
        f_obs = 0.0
        f_load = float(self.params["F_load"])
        slack = bool(self.params["F_load_slack"]) and f_load > 0.0
        x_attach = float(self.params["F_load_attach"])
        for _ in range(n):
            omega += (omega_cmd - omega) * a_motor
            r_omega = r * omega
            if bar is not None:
                f_obs = bar.force(x, h)
            if free:
                if not slack:
                    v = self._free_step(v, r_omega, dt, f_load + f_obs)
                else:
                    v = self._free_step(v, r_omega, dt, (f_load if x >= x_attach else 0.0) + f_obs)
                    if x >= x_attach > x + v * dt and self._held_at_attach(r_omega, f_obs):
                        v, x = 0.0, x_attach  # the cable holds the carriage at its attach point
            else:
                v += (v_cmd - v) * a_servo
            if -_REST < r_omega < _REST and -_REST < v < _REST:
                s, dp = 0.0, 0.0
            else:
                s, dp, h_ss = soil_at(v, r_omega)
                h += (h_ss - h) * a_sink
            f_meas += (dp - f_obs - f_meas) * a_force
            x += v * dt
        self.omega, self.v, self.x, self.h, self.f_meas, self.s, self.dp = omega, v, x, h, f_meas, s, dp
        self.f_obs = f_obs

    def _set_step(self, dt: float) -> None:
        p = self.params
        self._dt = dt
        self._alphas = (_alpha(dt, p["tau_motor"]), _alpha(dt, p["tau_servo"]),
                        _alpha(dt, p["force_lag"]), _alpha(dt, p["tau_sinkage"]))

    def _make_soil_at(self) -> SoilAt:
        """(slip, DP, steady sinkage) from (v, r*omega), any signs: :func:`~.soil.make_soil_at`
        (with a load actuator: at the commanded load, :meth:`LoadedSoil.at`)."""
        loaded = self.loaded
        if loaded is not None:
            at = loaded.at

            def soil_at(v: float, r_omega: float) -> tuple[float, float, float]:
                return at(v, r_omega, self.w_cmd)
            return soil_at
        assert self.curve is not None
        return make_soil_at(self.curve)

    def _held_at_attach(self, r_omega: float, f_obs: float) -> bool:
        """Whether the slack cable at its attach point holds the carriage at rest: the soil's force
        at rest less the bar's, ``DP0``, balanced by a cable force in [0, F_load] and static friction."""
        p = self.params
        dp0 = -f_obs if -_REST < r_omega < _REST else self._soil_at(0.0, r_omega)[1] - f_obs
        return -p["F_D"] <= dp0 <= p["F_load"] + p["F_D"]

    def _free_step(self, v: float, r_omega: float, dt: float, f_load: float) -> float:
        """One implicit step of m_c dv/dt = DP(s(v)) - f_load - F_D sign(v), with sticking at rest
        (``f_load``: the spring's and the bar's force this sub-step)."""
        p = self.params
        m, f_d = p["m_c"], p["F_D"]
        soil_at = self._soil_at

        def drive(vel: float) -> float:
            if abs(r_omega) < _REST and abs(vel) < _REST:
                return -f_load
            return soil_at(vel, r_omega)[1] - f_load

        f = drive(v)
        if abs(v) < _REST and abs(f) <= f_d:
            return 0.0  # static friction holds the carriage
        direction = 1.0 if (v > _REST or (abs(v) <= _REST and f > 0)) else -1.0
        net = f - f_d * direction
        eps = 1e-6
        dfdv = (drive(v + eps) - f) / eps
        # implicit in the stabilising (negative) part of the slope: stable for any step
        denom = m - dt * min(dfdv, 0.0)
        v_new = v + dt * net / denom
        if direction > 0 and v_new < 0 or direction < 0 and v_new > 0:
            v_new = 0.0  # friction stops the carriage; it cannot reverse it
        return v_new

    def info(self) -> Mapping[str, Any]:
        return {"mode": self.mode, "W": self.params["W"] if self.loaded is None else "actuated",
                "r": self.params["r"], "b": self.params["b"],
                "model": "Wong-Reece (Toyoura defaults), quasi-static in slip"}


def _alpha(dt: float, tau: float) -> float:
    """Fraction of the remaining gap a first-order lag closes in ``dt`` (1 when tau = 0)."""
    return 1.0 if tau <= 0.0 else -math.expm1(-dt / tau)


class _ScanPlan(NamedTuple):
    """The constants of one whole-scan step of length ``span`` (:func:`_scan_plan`); flat, so
    that the step unpacks it in one go."""

    span: float
    zs0: float  # (1 - a_servo)^j at the three nodes j (0 where tau_servo = 0: jumped at 0+)
    zs1: float
    zs2: float
    zm0: float  # (1 - a_motor)^j
    zm1: float
    zm2: float
    x_gain: float  # x(T) = x + v_cmd T + (v - v_cmd) x_gain
    wf0: float  # F_meas(T) = F + sum_i wf_i (DP_i - F)
    wf1: float
    wf2: float
    wh0: float  # h(T) = h + sum_i wh_i (h_ss_i - h)
    wh1: float
    wh2: float


def _scan_plan(span: float, params: Mapping[str, Any]) -> _ScanPlan:
    """Nodes and weights of the whole-scan step (module docstring) for a scan of ``span`` seconds.

    The sub-stepped model has ``n = ceil(span / substep)`` sub-steps of ``dt = span / n``; after
    sub-step ``j`` a lag ``tau`` has closed ``1 - q^j`` of its gap, ``q = exp(-dt/tau)``, and the
    force is ``F_n = F_0 + sum_j a_f q_f^(n-j) (DP_j - F_0)``, ``a_f = 1 - q_f`` (the sinkage alike).
    The nodes are the sub-step instants ``j = 0, n // 2, n``; ``DP_j`` in between is the quadratic
    through them in ``y_j = 1 - exp(-j dt/sigma)`` (``sigma = tau_servo``, else ``tau_motor``), so
    the weights are ``w_i = sum_j a_f q_f^(n-j) L_i(y_j)`` with ``L_i`` the Lagrange basis: they add
    up to ``1 - q_f^n`` (a constant soil gives the exact lag), and a soil that is a quadratic in
    ``y`` gives the sub-stepped model's result to rounding. One sub-step, or no lag that moves
    within the scan: the end node carries all the weight (again the sub-stepped model's result).
    """
    p = params
    n = int(math.ceil(span / float(p["substep"]) - 1e-9))
    dt = span / n
    tau_s, tau_m = float(p["tau_servo"]), float(p["tau_motor"])
    sigma = tau_s if tau_s > 0.0 else tau_m
    nodes = (0, n // 2, n)

    def decay(j: int, tau: float) -> float:  # (1 - a)^j; a zero lag has jumped at t = 0+
        return math.exp(-j * dt / tau) if tau > 0.0 else 0.0

    weights = []
    for tau in (float(p["force_lag"]), float(p["tau_sinkage"])):
        a = _alpha(dt, tau)
        kernel = [a * (1.0 - a) ** (n - j) for j in range(1, n + 1)]  # j = 1..n
        if n < 2 or sigma <= 0.0:
            weights.append((0.0, 0.0, math.fsum(kernel)))
            continue
        y = [-math.expm1(-j * dt / sigma) for j in range(n + 1)]
        yn = [y[j] for j in nodes]
        w = []
        for i in range(3):
            others = [yn[k] for k in range(3) if k != i]
            w.append(math.fsum(kernel[j - 1] * (y[j] - others[0]) * (y[j] - others[1])
                               / ((yn[i] - others[0]) * (yn[i] - others[1])) for j in range(1, n + 1)))
        weights.append((w[0], w[1], w[2]))
    x_gain = dt * math.fsum(decay(j, tau_s) for j in range(1, n + 1))
    zs0, zs1, zs2 = (decay(j, tau_s) for j in nodes)
    zm0, zm1, zm2 = (decay(j, tau_m) for j in nodes)
    (wf0, wf1, wf2), (wh0, wh1, wh2) = weights
    return _ScanPlan(span, zs0, zs1, zs2, zm0, zm1, zm2, x_gain, wf0, wf1, wf2, wh0, wh1, wh2)

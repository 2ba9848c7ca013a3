"""The ``rover.virtual_wheels`` block: a rover's simulated wheels on soft soil, each at its own load and place.

Contract. For each wheel ``i`` of ``wheels`` (1-based, as the body's ``W_i``, ``x_i``) it reads
the rover's velocity ``v`` (written by ``rover.body`` in the previous scan: the wheel moves at
the velocity the body commanded, as the rig's carriage does), the wheel's load ``W_i`` and
position ``x_i``, and its angular-velocity command (``omega``: one signal per wheel, or one for
all). Each scan, as the simulated testbed does for its wheel:

* the wheel's ``omega`` follows its command of the previous scan through the motor lag
  ``tau_motor`` (the closed fraction ``1 - exp(-dt/tau)`` per scan): as on the rig, where a
  command written at the end of one scan acts until the next one is read, so at the first scan
  nothing has moved yet;
* the soil under the wheel is the patch at ``x_i`` (``patch_soil[k]`` from ``patch_x[k-1]`` on;
  the soils are mappings of ``sim.testbed``'s soil keys in ``soils``); its model is
  :class:`~hilsplc.sim.loaded_soil.LoadedSoil`: the simulated testbed's Wong-Reece curves on the grid
  ``W_grid``, interpolated at ``W_i``: slip ``s_i``, drawbar pull and steady sinkage at
  ``(v, r omega_i)``, both signs (zero force where both are at rest, the sinkage held);
* the sinkage ``h_i`` relaxes to the steady one with ``tau_sinkage``;
* with a bar (``bar_x0`` not null) the edge force ``F_obs_i`` of a
  :class:`~hilsplc.sim.bar.BarProfile` at ``x_i`` (with the wheel's ``W_i`` and ``h_i``) is
  subtracted: every wheel meets the bar at its own position;
* ``DP_i`` is that net force, lagged by ``force_lag`` (0 by default: a virtual wheel has no
  sensor chain).

``model_wheel`` (the hardware wheel, optional) is evaluated the same way from its own measured
angular velocity (``model_omega``) into ``DP_model``, ``s_model``, ``h_model``: what the model
predicts for the real wheel, without lag and without a bar. Per scan: no allocation but floats
and the soil's tuples, two soil evaluations and two bisections per wheel.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Mapping
from typing import Any, ClassVar

from hilsplc.blocks.rover_learn import SoilLearner
from hilsplc.contract.component import Block, Context, Ports
from hilsplc.contract.params import Param
from hilsplc.errors import StationError
from hilsplc.sim.bar import BarProfile
from hilsplc.sim.loaded_soil import LoadedSoil, soil_params
from hilsplc.sim.soil import WheelGeometry
from hilsplc.sim.soil_file import load_soil

_REST = 1e-7  # [m/s] both the rim speed and the travel below this: at rest (as sim.testbed)

_SOIL_UNITS = {"c": "Pa", "phi": "deg", "n": "1", "k_c": "1", "k_phi": "1", "K": "m", "rho": "kg/m^3", "a0": "1",
               "a1": "1"}
DEFAULT_W_GRID = (5.0, 10.0, 20.0, 30.0, 45.0, 60.0, 80.0, 100.0, 130.0)


def _alpha(dt: float, tau: float) -> float:
    return 1.0 if tau <= 0.0 else -math.expm1(-dt / tau)


def _learnable(names: tuple[str, ...]) -> str | None:
    from hilsplc.sim.soil_fit import FITTABLE
    bad = [k for k in names if k not in FITTABLE]
    if bad:
        return f"cannot learn {', '.join(bad)}: choose among {', '.join(FITTABLE)}"
    return "names must not repeat" if len(set(names)) != len(names) else None


class VirtualWheels(Block):
    """The rover's simulated wheels: Wong-Reece at each wheel's load W_i and position x_i; writes DP_i, s_i, h_i."""

    TYPE = "rover.virtual_wheels"
    PARAMS: ClassVar[tuple[Param, ...]] = (
        Param("wheels", "list", doc="the virtual wheels' numbers (1-based, as the body's W_i)"),
        Param("omega", "names", default=("omega_cmd",),
              doc="angular-velocity command signals [rad/s]: one per wheel, or one for all"),
        Param("r", unit="m", default=0.10, minimum=0.01, maximum=2.0, doc="wheel radius"),
        Param("b", unit="m", default=0.10, minimum=0.01, maximum=2.0, doc="wheel width"),
        Param("soils", "mapping", default={"sand": {}},
              doc="soil name -> mapping of sim.testbed soil keys (c, phi, n, k_c, k_phi, rho, K, a0, a1, kappa), "
                  "or a soil file (a name of hilsplc's soils, or a path relative to the station file)"),
        Param("patch_soil", "names", default=("sand",), doc="the soil of each patch along x, first to last"),
        Param("patch_x", "list", unit="m", default=(), doc="where each patch after the first begins"),
        Param("W_grid", "list", unit="N", default=DEFAULT_W_GRID,
              doc="loads at which the slip curves are solved (interpolated between)"),
        Param("tau_motor", unit="s", default=0.05, minimum=0.0, doc="wheel motor lag"),
        Param("tau_sinkage", unit="s", default=1.0, minimum=0.0, doc="relaxation time of the sinkage"),
        Param("force_lag", unit="s", default=0.0, minimum=0.0, doc="lag of DP_i behind the soil force"),
        Param("bar_x0", unit="m", default=None, nullable=True,
              doc="position x_i at which a wheel's centre is above the bar's front edge (null: no bar)"),
        Param("bar_height", unit="m", default=0.03, minimum=0.0, exclusive_minimum=True, doc="height of the bar"),
        Param("bar_buried", unit="m", default=0.0, minimum=0.0, doc="depth of the bar below the surface"),
        Param("bar_width", unit="m", default=0.03, minimum=0.0, doc="width of the bar along the travel"),
        Param("bar_mu", unit="1", default=0.0, minimum=0.0, maximum=10.0, doc="edge friction coefficient"),
        Param("bar_descent", "bool", default=True, doc="the rear edge pushes the wheel forward"),
        Param("model_wheel", "int", default=None, nullable=True, minimum=1,
              doc="the hardware wheel: also write the model's DP_model, s_model, h_model for it"),
        Param("model_omega", "str", default="omega", doc="model_wheel: its measured angular velocity signal"),
        Param("learn", "names", default=(), check=_learnable,
              doc="soil keys learned online from the hardware wheel (model_wheel), e.g. [K, k_phi] (docs/rover.md)"),
        Param("learn_every", unit="s", default=5.0, minimum=0.1, doc="learn: a refit this often, off the scan thread"),
        Param("learn_settle", unit="s", default=2.0, minimum=0.0, doc="learn: the start left out"),
        Param("learn_force", "str", default="F_hat", doc="learn: the hardware wheel's measured force signal"),
        Param("learn_sinkage", "str", default="sinkage", doc="learn: the hardware wheel's sinkage signal"),
    )

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Context):
        super().__init__(name, params, ctx)
        p = params
        key = f"blocks.{name}"
        wheels = []
        for x in p["wheels"]:
            if x != int(x) or x < 1:
                raise StationError(f"wheel numbers are integers from 1, got {x:g}", key=f"{key}.wheels")
            wheels.append(int(x))
        if not wheels or len(set(wheels)) != len(wheels):
            raise StationError("expected at least one wheel, none twice", key=f"{key}.wheels")
        if p["model_wheel"] in wheels:
            raise StationError(f"wheel {p['model_wheel']} is virtual: the model wheel is the hardware one",
                               key=f"{key}.model_wheel")
        self.wheels = tuple(wheels)
        if len(p["omega"]) not in (1, len(wheels)):
            raise StationError(f"expected 1 or {len(wheels)} omega signals, got {len(p['omega'])}",
                               key=f"{key}.omega")
        if len(p["patch_x"]) != len(p["patch_soil"]) - 1 or any(
                not b > a for a, b in zip(p["patch_x"], p["patch_x"][1:])):
            raise StationError(f"patch_x must hold {len(p['patch_soil']) - 1} increasing positions (one per "
                               f"patch after the first)", key=f"{key}.patch_x")
        geom = WheelGeometry(p["r"], p["b"])
        built: dict[str, LoadedSoil] = {}
        for soil_name in p["patch_soil"]:
            if soil_name in built:
                continue
            spec = p["soils"].get(soil_name)
            if not isinstance(spec, (Mapping, str)):
                raise StationError(f"soil {soil_name!r} is not a mapping nor a soil file in soils",
                                   key=f"{key}.patch_soil")
            try:
                soil = load_soil(spec, ctx.station_dir) if isinstance(spec, str) else soil_params(spec)
                built[soil_name] = LoadedSoil(geom, soil, p["W_grid"])
            except (StationError, ValueError) as exc:
                raise StationError(f"soil {soil_name!r}: {exc}", key=f"{key}.soils.{soil_name}") from None
        self.patches = tuple(built[s] for s in p["patch_soil"])
        self._first_patches = self.patches
        self.learner: SoilLearner | None = None
        if p["learn"]:
            if p["model_wheel"] is None:
                raise StationError("learn needs model_wheel, the hardware wheel it learns from", key=f"{key}.learn")
            if p["patch_x"]:
                raise StationError("learn needs one soil (no patches): it learns the soil under the hardware wheel",
                                   key=f"{key}.learn")
            self._first_soil = soil
            self.learner = SoilLearner(geom, soil, p["learn"], p["W_grid"], p["learn_every"], p["learn_settle"],
                                       inline=bool(getattr(ctx.clock, "virtual", False)))
        self.bars: tuple[BarProfile, ...] = ()
        if p["bar_x0"] is not None:
            exposed = p["bar_height"] - p["bar_buried"]
            try:
                self.bars = tuple(BarProfile(p["bar_x0"], exposed, p["bar_width"], p["r"], 1.0, mu=p["bar_mu"],
                                             transfer=True, descent=p["bar_descent"], f_max=1e4)
                                  for _ in wheels)
            except ValueError as exc:
                raise StationError(str(exc), key=f"{key}.bar_height") from None

    def _names(self, prefix: str) -> list[str]:
        return [f"{prefix}_{i}" for i in self.wheels]

    def ports(self) -> Ports:
        reads = {"v": "m/s"}
        reads.update({s: "N" for s in self._names("W")})
        reads.update({s: "m" for s in self._names("x")})
        reads.update({s: "rad/s" for s in self.params["omega"]})
        writes = {s: "N" for s in self._names("DP")}
        writes.update({s: "1" for s in self._names("s")})
        writes.update({s: "m" for s in self._names("h")})
        if self.bars:
            writes.update({s: "N" for s in self._names("F_obs")})
        mw = self.params["model_wheel"]
        if mw is not None:
            reads[f"W_{mw}"] = "N"
            reads[f"x_{mw}"] = "m"
            reads[self.params["model_omega"]] = "rad/s"
            writes.update({"DP_model": "N", "s_model": "1", "h_model": "m"})
        if self.learner is not None:
            reads[self.params["learn_force"]] = "N"
            reads[self.params["learn_sinkage"]] = "m"
            for k in self.learner.names:
                writes[f"soil_{k}"] = writes[f"soil_{k}_se"] = _SOIL_UNITS[k]
            writes["soil_updates"] = "1"
        return Ports(reads=reads, writes=writes)

    def on_bind(self) -> None:
        s, p = self.slot, self.params
        n = len(self.wheels)
        self._n = n
        self._i_v = s["v"]
        self._i_w = [s[k] for k in self._names("W")]
        self._i_x = [s[k] for k in self._names("x")]
        om = [s[k] for k in p["omega"]]
        self._i_cmd = om * n if len(om) == 1 else om
        self._i_dp = [s[k] for k in self._names("DP")]
        self._i_s = [s[k] for k in self._names("s")]
        self._i_h = [s[k] for k in self._names("h")]
        self._i_fo = [s[k] for k in self._names("F_obs")] if self.bars else []
        dt = self.ctx.period
        self._a_motor, self._a_sink = _alpha(dt, p["tau_motor"]), _alpha(dt, p["tau_sinkage"])
        self._a_force = _alpha(dt, p["force_lag"])
        self._r = float(p["r"])
        self._patch_x = [float(x) for x in p["patch_x"]]
        mw = p["model_wheel"]
        self._i_mw = s[f"W_{mw}"] if mw is not None else -1
        self._i_mx = s[f"x_{mw}"] if mw is not None else -1
        self._i_mom = s[p["model_omega"]] if mw is not None else -1
        self._i_mdp, self._i_ms, self._i_mh = (s.get(k, -1) for k in ("DP_model", "s_model", "h_model"))
        if self.learner is not None:
            self._i_lf, self._i_lz = s[p["learn_force"]], s[p["learn_sinkage"]]
            self._i_est = [(s[f"soil_{k}"], s[f"soil_{k}_se"], k) for k in self.learner.names]
            self._i_upd = s["soil_updates"]
        self._omega = [0.0] * n
        self._cmd = [0.0] * n  # the previous scan's commands
        self._h = [0.0] * n
        self._f = [0.0] * n

    def reset(self) -> None:
        img = self.image
        for bar in self.bars:
            bar.reset()
        self._started = False  # the first scan sets each sinkage to the steady one at s = 0 under W_i
        for j in range(self._n):
            self._omega[j] = self._h[j] = self._f[j] = self._cmd[j] = 0.0
            img[self._i_dp[j]] = img[self._i_s[j]] = img[self._i_h[j]] = 0.0
            if self.bars:
                img[self._i_fo[j]] = 0.0
        if self._i_mdp >= 0:
            img[self._i_mdp] = img[self._i_ms] = img[self._i_mh] = 0.0
        if self.learner is not None:
            self.learner.reset()
            self.learner.soil = self._first_soil
            self.patches = self._first_patches
            self._write_estimate()

    def _write_estimate(self) -> None:
        img, learner = self.image, self.learner
        assert learner is not None
        for i_v, i_se, k in self._i_est:
            img[i_v] = learner.value(k)
            se = learner.stderr[k]
            img[i_se] = se if se - se == 0.0 else -1.0  # -1: none yet (soil_updates 0) or not determined
        img[self._i_upd] = float(len(learner.updates))

    def info(self) -> Mapping[str, Any]:
        """With ``learn``: the learned soil's estimate, its standard errors and every update."""
        return {} if self.learner is None else {"soil_learning": self.learner.info()}

    def _soil(self, x: float) -> LoadedSoil:
        if not self._patch_x:
            return self.patches[0]
        return self.patches[bisect_right(self._patch_x, x)]

    def _start(self) -> None:
        img = self.image
        for j in range(self._n):
            self._h[j] = self._soil(img[self._i_x[j]]).at(1e-3, 1e-3, img[self._i_w[j]])[2]
        self._started = True

    def update(self, t: float) -> None:
        img = self.image
        if not self._started:
            self._start()
        v = img[self._i_v]
        r, a_m, a_h, a_f = self._r, self._a_motor, self._a_sink, self._a_force
        omega, cmd, hs, fs, bars = self._omega, self._cmd, self._h, self._f, self.bars
        i_w, i_x, i_cmd = self._i_w, self._i_x, self._i_cmd
        patch_x, patch0 = self._patch_x, self.patches[0]
        for j in range(self._n):
            w = omega[j] + (cmd[j] - omega[j]) * a_m
            omega[j] = w
            cmd[j] = img[i_cmd[j]]
            rw = r * w
            x = img[i_x[j]]
            load = img[i_w[j]]
            h = hs[j]
            if -_REST < rw < _REST and -_REST < v < _REST:
                s = dp = 0.0
            else:
                s, dp, h_ss = (self._soil(x) if patch_x else patch0).at(v, rw, load)
                h += (h_ss - h) * a_h
                hs[j] = h
            if bars:
                bar = bars[j]
                bar.W = load
                fo = bar.force(x, h)
                img[self._i_fo[j]] = fo
                dp -= fo
            f = fs[j] + (dp - fs[j]) * a_f
            fs[j] = f
            img[self._i_dp[j]] = f
            img[self._i_s[j]] = s
            img[self._i_h[j]] = h
        if self._i_mdp >= 0:
            rw = r * img[self._i_mom]
            if -_REST < rw < _REST and -_REST < v < _REST:
                img[self._i_mdp] = img[self._i_ms] = 0.0
            else:
                s, dp, h_ss = self._soil(img[self._i_mx]).at(v, rw, img[self._i_mw])
                img[self._i_mdp], img[self._i_ms], img[self._i_mh] = dp, s, h_ss
                if self.learner is not None:
                    self.learner.add(t, s, img[self._i_mw], img[self._i_lf], img[self._i_lz])
        learner = self.learner
        if learner is not None:
            new = learner.poll()
            if new is not None:  # a refit finished in the worker: the virtual wheels stand on it from now on
                self.patches = (new,)
                self._write_estimate()
            if learner.due(t):
                learner.start(t)


BLOCKS = [VirtualWheels]

"""The ``hils.obstacle`` block: a virtual rigid bar (paper Exp. 3), F_obs over the carriage position.

Contract: validates the bar against the wheel (it must be climbable), reads ``x`` and, with
``sinkage_from: signal``, ``sinkage``, and writes ``F_obs`` from :class:`~hilsplc.sim.bar.BarProfile`
(the geometry and the derivation are there and in ``docs/blocks-loads.md``). The sinkage comes
from the signal ``sinkage`` (``sinkage_from: signal``) or the parameter ``sinkage``
(``sinkage_from: param``).
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

from hilsplc.contract.component import Block, Context, Ports
from hilsplc.contract.params import Param
from hilsplc.errors import StationError
from hilsplc.sim.bar import BarProfile


class Obstacle(Block):
    """Virtual rigid bar: obstacle resistance F_obs over carriage position.

    F_obs comes from the wheel-edge contact geometry (W tan(alpha - phi))."""

    TYPE = "hils.obstacle"
    PARAMS: ClassVar[tuple[Param, ...]] = (
        Param("x0", unit="m", doc="carriage position x at which the wheel centre is above the bar's front edge"),
        Param("height", unit="m", default=0.03, minimum=0.0, exclusive_minimum=True,
              doc="height of the bar (the paper's: 30 mm)"),
        Param("buried", unit="m", default=0.0, minimum=0.0,
              doc="depth of the bar below the sand surface (half buried: 15 mm)"),
        Param("width", unit="m", default=0.03, minimum=0.0, doc="width of the bar along the travel"),
        Param("r", unit="m", minimum=0.0, exclusive_minimum=True, doc="wheel radius"),
        Param("W", unit="N", minimum=0.0, exclusive_minimum=True, doc="vertical load on the wheel"),
        Param("sinkage_from", "choice", default="signal", choices=("signal", "param"),
              doc="signal: read the sinkage signal (vertical scale); param: use the sinkage parameter"),
        Param("sinkage", unit="m", default=0.0, minimum=0.0, doc="wheel sinkage, with sinkage_from: param"),
        Param("mu", unit="1", default=0.0, minimum=0.0, maximum=10.0,
              doc="friction coefficient of the driven wheel on the edge (a calibration parameter)"),
        Param("load_transfer", "bool", default=True,
              doc="the edge takes the load as the wheel rises out of its rut (false: all of W at contact)"),
        Param("descent", "bool", default=False,
              doc="past the rear edge, push the wheel forward (negative F_obs); false: F_obs >= 0"),
        Param("F_max", unit="N", default=1000.0, minimum=0.0, exclusive_minimum=True,
              doc="cap of F_obs (a step as high as the wheel radius is a wall)"),
    )
    WRITES = {"F_obs": "N"}

    def __init__(self, name: str, params: Mapping[str, Any], ctx: Context):
        super().__init__(name, params, ctx)
        p = params
        prefix = f"blocks.{name}"
        exposed = p["height"] - p["buried"]
        if exposed < 0.0:
            raise StationError(f"buried ({p['buried']:g} m) must not exceed height ({p['height']:g} m)",
                               key=f"{prefix}.buried")
        if not exposed < p["r"]:
            raise StationError(f"the bar stands {exposed:g} m above the surface, not below the wheel radius "
                               f"{p['r']:g} m: the wheel cannot climb it", key=f"{prefix}.height")
        if p["sinkage_from"] == "param" and not exposed + p["sinkage"] < p["r"]:
            raise StationError(f"step height {exposed:g} m + sinkage {p['sinkage']:g} m is not below the wheel "
                               f"radius {p['r']:g} m: the wheel cannot climb it", key=f"{prefix}.sinkage")
        self.bar = BarProfile(p["x0"], exposed, p["width"], p["r"], p["W"], p["mu"], p["load_transfer"],
                              p["descent"], p["F_max"])

    def ports(self) -> Ports:
        reads = {"x": "m"}
        if self.params["sinkage_from"] == "signal":
            reads["sinkage"] = "m"
        return Ports(reads=reads, writes={"F_obs": "N"})

    def on_bind(self) -> None:
        self._i = self.slot["F_obs"]
        self._ix = self.slot["x"]
        self._ih = self.slot.get("sinkage", -1)
        self._h = self.params["sinkage"]
        self._force = self.bar.force

    def reset(self) -> None:
        self.bar.reset()
        self.image[self._i] = 0.0

    def update(self, t: float) -> None:
        img = self.image
        self.image[self._i] = self._force(img[self._ix], img[self._ih] if self._ih >= 0 else self._h)


BLOCKS = [Obstacle]

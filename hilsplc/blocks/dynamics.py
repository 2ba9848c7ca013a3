"""The paper's vehicle dynamics (Eq. 1, 2, 3 and 6), as a block.

Each scan, with ``dt`` the scan period::

    F_t = F_hat - F_D - F_vir                              (Eq. 1, 6)
    a_t = F_t / m                                          (Eq. 2)

``F_vir`` generalises to the parameter ``loads``: the signals [N] subtracted from the net
force (default ``[F_vir]``; e.g. ``[F_vir, F_obs]`` with a virtual obstacle; ``[]`` for
Eq. 1 alone), and ``forces``: signals [N] added to it (external disturbances).

then the velocity by the chosen ``form``:

``paper`` (Eq. 3, verbatim)::

    v_t = v_{t-1} + a_t dt - d (v_{t-1} - v_{t-2})

``effective_mass``::

    v_t = v_{t-1} + (1 - d) a_t dt          (a virtual mass of m / (1 - d))

With the soil's velocity stiffness ``c_s`` (dF_hat/dv, N s/m) and ``g = c_s dt / m``,
the loop through the testbed (one scan of delay) is stable for the paper's form only
when ``0 < g < 2 (1 - d)`` and for the effective-mass form when ``(1 - d) g < 2``
(see ``docs/physics.md`` and ``../shared/notes/physics.md`` section 2): against
Toyoura sand at 0.1 s, ``g`` is 15-25, so Eq. 3 read literally with d = 0.994
diverges, while the effective-mass form is overdamped. Both are kept; the station
chooses.

Before the first scan ``v_{t-1} = v_{t-2} = v0``.
"""
from __future__ import annotations

from typing import ClassVar

from ..component import Block, Ports
from ..params import Param

FORMS = ("paper", "effective_mass")


def _distinct(names: tuple[str, ...]) -> str | None:
    return "names must not repeat" if len(set(names)) != len(names) else None


class Dynamics(Block):
    """Vehicle dynamics of the paper: F_t = F_hat - F_D - F_vir, a = F_t/m, v by Eq. 3 or the effective-mass form."""

    TYPE = "hils.dynamics"
    PARAMS: ClassVar[tuple[Param, ...]] = (
        Param("m", unit="kg", default=10.0, minimum=0.0, exclusive_minimum=True, doc="mass of the moving frame"),
        Param("F_D", unit="N", default=4.33, doc="constant resistance of the slide guide"),
        Param("d", unit="1", default=0.994, minimum=0.0, maximum=1.0, doc="damping coefficient"),
        Param("form", "choice", default="paper", choices=FORMS,
              doc="paper: Eq. 3 verbatim; effective_mass: v += (1-d) a dt"),
        Param("v0", unit="m/s", default=0.0, doc="initial velocity (v_{t-1} = v_{t-2} = v0)"),
        Param("loads", "names", default=("F_vir",), check=_distinct,
              doc="signals [N] subtracted from F_t: virtual traction loads (Eq. 6), obstacles"),
        Param("forces", "names", default=(), check=_distinct,
              doc="signals [N] added to F_t: external disturbances"),
    )

    def __init__(self, name, params, ctx):  # type: ignore[no-untyped-def]
        super().__init__(name, params, ctx)
        both = set(params["loads"]) & set(params["forces"])
        if both or {"F_hat", "F_t", "a", "v"} & (set(params["loads"]) | set(params["forces"])):
            raise ValueError(f"loads and forces must be distinct signals other than F_hat, F_t, a, v "
                             f"(got loads {list(params['loads'])}, forces {list(params['forces'])})")

    def ports(self) -> Ports:
        reads = {"F_hat": "N"}
        reads.update({n: "N" for n in self.params["loads"]})
        reads.update({n: "N" for n in self.params["forces"]})
        return Ports(reads=reads, writes={"F_t": "N", "a": "m/s^2", "v": "m/s"})

    def on_bind(self) -> None:
        s = self.slot
        self._i_fhat = s["F_hat"]
        self._i_loads = tuple(s[n] for n in self.params["loads"])
        self._i_forces = tuple(s[n] for n in self.params["forces"])
        self._i_ft, self._i_a, self._i_v = s["F_t"], s["a"], s["v"]
        p = self.params
        self._m, self._fd, self._d, self._dt = p["m"], p["F_D"], p["d"], self.ctx.period
        self._paper = p["form"] == "paper"

    def reset(self) -> None:
        self._v1 = self._v2 = self.params["v0"]
        self.image[self._i_v] = self._v1
        self.image[self._i_ft] = self.image[self._i_a] = 0.0

    def update(self, t: float) -> None:
        img = self.image
        f_t = img[self._i_fhat] - self._fd
        for i in self._i_loads:
            f_t -= img[i]
        for i in self._i_forces:
            f_t += img[i]
        a = f_t / self._m
        v1 = self._v1
        if self._paper:
            v = v1 + a * self._dt - self._d * (v1 - self._v2)
        else:
            v = v1 + (1.0 - self._d) * a * self._dt
        self._v2 = v1
        self._v1 = v
        img[self._i_ft] = f_t
        img[self._i_a] = a
        img[self._i_v] = v

BLOCKS = [Dynamics]

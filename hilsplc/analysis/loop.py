"""The loop of a station as the stability analysis sees it.

Contract: :func:`station_loop` reads a loaded :class:`~hilsplc.station.spec.Station` (never
builds or runs it) and returns a :class:`Loop`: the ``hils.dynamics`` settings, the steady
virtual loads it subtracts, the wheel command and the ``sim.testbed`` parameters (if any);
:func:`station_lags` the testbed's lags. Raises StabilityError when there is no loop.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hilsplc.analysis.lags import Lags
from hilsplc.errors import StabilityError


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
    station_dir: Path = Path(".")  # the station file's folder (a testbed's soil file is relative to it)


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
    return Loop(name=station.name, dt=station.scan.period, m=p["m"], F_D=p["F_D"], F_vir=float(f_vir),
                loads=tuple(loads), form=p["form"], d=p["d"], b=p.get("b", 0.0), adaptive=adaptive,
                omega=cmds[0].params["omega"] if cmds else None,
                testbed=dict(beds[0].params) if beds else None,
                v_max=sim_carriage.params["v_max"] if sim_carriage is not None else None,
                station_dir=station.path.parent if station.path else Path.cwd())


def station_lags(loop: Loop) -> Lags | None:
    """The sim testbed's servo and force lags (None without a testbed or when both are zero)."""
    bed = loop.testbed
    if bed is None or (bed["tau_servo"] <= 0.0 and bed["force_lag"] <= 0.0):
        return None
    return Lags(bed["tau_servo"], bed["force_lag"], bed["substep"])


"""What an experiment is: its runs (:class:`RunSpec`), its table and figure kinds (:class:`Experiment`).

Contract: plain frozen data, no I/O. A :class:`RunSpec` names a station file of the packaged
stations (:data:`hilsplc.analysis.experiments.catalog.STATIONS`), extra ``--set`` overrides, the role
``hils`` or ``actual``, the group it is compared within (e.g. a load) and a legend label.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

Role = Literal["hils", "actual"]


@dataclass(frozen=True)
class RunSpec:
    """One run of an experiment: ``key`` names its directory; ``group`` pairs HILS and actual runs."""

    key: str
    station: str
    role: Role
    group: str
    label: str
    overrides: tuple[str, ...] = ()
    params: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Experiment:
    name: str
    title: str
    runs: tuple[RunSpec, ...]
    table: str
    figures: tuple[str, ...]

    def run(self, key: str) -> RunSpec:
        return next(r for r in self.runs if r.key == key)


Column = tuple[str, str, str]  # key, heading, format of a float

LOADS = ("3.9", "9.8", "19.6", "28.4", "38.3", "46.1")

CONDITIONS = ("surface", "half-buried")

SPEEDS = ("5", "15")

DAMPING = ("0.990", "0.992", "0.994", "0.996", "0.998")


def _pair(group: str, hils: str, actual: str, label: str = "") -> tuple[RunSpec, RunSpec]:
    suffix = f"-{group}" if group else ""
    tail = f" {label}" if label else ""
    return (RunSpec(f"hils{suffix}", hils, "hils", group, f"HILS{tail}"),
            RunSpec(f"actual{suffix}", actual, "actual", group, f"actual{tail}"))


def _exp4_runs() -> tuple[RunSpec, ...]:
    runs: list[RunSpec] = []
    for w in SPEEDS:
        runs += [RunSpec(f"hils-w{w}-d{d}", f"sim-exp4-hils-w{w}.yaml", "hils", f"w{w}", f"HILS d = {d}",
                         (f"blocks.dynamics.d={d}",), {"omega": float(w), "d": float(d)}) for d in DAMPING]
        runs.append(RunSpec(f"actual-w{w}", f"sim-exp4-actual-w{w}.yaml", "actual", f"w{w}", "actual",
                            (), {"omega": float(w)}))
    return tuple(runs)

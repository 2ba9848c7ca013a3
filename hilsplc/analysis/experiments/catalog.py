"""The experiments there are: the paper's four (:data:`EXPERIMENTS`) and the rover's (:data:`ROVER`).

Contract: :data:`EXPERIMENTS` maps ``exp1`` ... ``exp4`` to an
:class:`~hilsplc.analysis.experiments.declarations.Experiment`; :func:`lookup` also finds ``rover``
(not one of the paper's and not in ``all``); :func:`select` resolves a command-line name (``all``
too) or raises :class:`~hilsplc.errors.UsageError`. The paper's own numbers and statements stand in
:data:`PAPER`. :data:`STATIONS` is the folder of the station files the runs use, shipped with the
package (``hilsplc/stations``).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from hilsplc.analysis.experiments.declarations import CONDITIONS, LOADS, Experiment, RunSpec, _exp4_runs, _pair
from hilsplc.errors import UsageError

STATIONS = Path(__file__).parents[2] / "stations"
"""The station files the experiments run: shipped with the package (``hilsplc/stations``, the top-level
``stations/`` of a checkout)."""

EXPERIMENTS: dict[str, Experiment] = {
    "exp1": Experiment("exp1", "Experiment 1: normal travel at 10 deg/s",
                       _pair("", "sim-exp1-hils.yaml", "sim-exp1-actual.yaml"), "table2",
                       ("velocity", "force", "slip_sinkage")),
    "exp2": Experiment("exp2", "Experiment 2: traction loads 3.9 ... 46.1 N",
                       tuple(r for load in LOADS for r in _pair(load, f"sim-exp2-hils-{load}.yaml",
                                                                f"sim-exp2-actual-{load}.yaml", f"{load} N")),
                       "loads", ("velocity", "force", "slip_sinkage")),
    "exp3": Experiment("exp3", "Experiment 3: passage over a 30 mm bar",
                       tuple(r for c in CONDITIONS for r in _pair(c, f"sim-exp3-hils-{c}.yaml",
                                                                  f"sim-exp3-actual-{c}.yaml", c)),
                       "bar", ("bar", "force")),
    "exp4": Experiment("exp4", "Experiment 4: damping coefficient d by wheel speed",
                       _exp4_runs(), "grid", ("grid",)),
}

PAPER: dict[str, dict[str, Any]] = {
    "exp1": {"v_actual": 1.56e-2, "v_hils": 1.58e-2, "relative_error": 0.0539, "f_dt_actual": 2.55,
             "f_dt_hils": 25.02,
             "statement": "Table 2: average velocity 1.56e-2 m/s (actual) and 1.58e-2 m/s (HILS), average relative "
                          "error 5.39 %, maximum driving force at t = dt 2.55 N (actual) and 25.02 N (HILS)"},
    "exp2": {"statement": "Fig. 7, 8: the HILS velocity matches the actual one at steady state; under 28.4 N and "
                          "46.1 N it vibrates significantly; the HILS sinkage is smaller than the actual one "
                          "(no numbers printed)"},
    "exp3": {"statement": "Fig. 10: the velocity drops on contact with the bar and rises when sliding off; the "
                          "HILS velocity shows no large spikes, unlike the actual one (no numbers printed)"},
    "exp4": {"statement": "Fig. 12: at 5 deg/s the HILS velocity equals the actual one at steady state and the "
                          "overshoot decreases as d increases; at 15 deg/s the steady velocity varies with d "
                          "(no numbers printed)"},
}

ROVER = Experiment(
    "rover", "Rover-level HILS: one wheel on the testbed, the others virtual",
    (RunSpec("hils-flat", "sim-rover-4wd-flat.yaml", "hils", "flat", "4 wheels, flat, wheel 1 on the testbed",
             ("blocks.body.h_cg=0",)),
     RunSpec("virtual-flat", "sim-rover-4wd-flat-virtual.yaml", "actual", "flat", "4 wheels, flat, all virtual"),
     RunSpec("hils-slope", "sim-rover-4wd-slope.yaml", "hils", "slope", "4 wheels, 0-20 deg ramp"),
     RunSpec("hils-bar", "sim-rover-6wd-bar.yaml", "hils", "bar", "6 wheels, 30 mm bar")),
    "rover", ("velocity", "rover_wheels", "rover_loads", "rover_force"))

STATEMENT = ("the paper stops at one wheel and a point mass; its motivation is the whole rover "
             "(docs/rover.md: the model and what it reproduces)")


def lookup(name: str) -> Experiment:
    """The experiment called ``name``: one of :data:`EXPERIMENTS` or ``rover`` (KeyError otherwise)."""
    if name == "rover":
        from hilsplc.analysis.experiments.catalog import ROVER
        return ROVER
    return EXPERIMENTS[name]


def select(name: str) -> list[Experiment]:
    """The experiments of ``exp1`` ... ``exp4``, ``rover`` or ``all`` (the paper's four)."""
    if name == "all":
        return list(EXPERIMENTS.values())
    try:
        return [lookup(name)]
    except KeyError:
        raise UsageError(f"no experiment {name!r} (experiments: {', '.join(EXPERIMENTS)}, rover, all)",
                         option="EXPERIMENT") from None

"""``hilsplc experiment rover``: the rover stations as an experiment of :mod:`.experiments` (docs/rover.md).

Contract: :data:`ROVER` is the :class:`~.experiments.Experiment` (not one of the paper's, so not in
``all``): wheel 1 on the simulated testbed against every wheel virtual on flat sand (``h_cg = 0``,
role ``actual`` for the all-virtual reference), the 0-20 deg ramp with the load actuator, and the
six-wheel rover over the bar. Its figures are the rover's velocity (``velocity``), each wheel's
slip, sinkage and drawbar pull (``rover_wheels``), the normal loads against x (``rover_loads``)
and the rig's measured force against the model's (``rover_force``), from
:mod:`.rover_figures`. :func:`rover_table` is its table, a row per run: how it ended, the steady
velocity (mean of ``v`` over the last 5 s), the difference from the all-virtual run's, the final
position, the fixed rig load's mismatch and the largest ``|F_hat - DP_model|`` after 10 s; a run
that did not finish gives ``None`` cells.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .experiments import Column, Experiment, RunSpec, Table
from .rover_figures import load_mismatch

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

ROVER_COLUMNS: list[Column] = [
    ("label", "run", "{}"), ("ended", "ended", "{}"), ("v_ss", "v_ss [m/s]", "{:.4e}"),
    ("v_ss_difference", "v_ss - all virtual", "{:+.3%}"), ("x_end", "x_rover end [m]", "{:.3f}"),
    ("W_mismatch_mean", "W_err mean [N]", "{:.2f}"), ("W_mismatch_max", "W_err max [N]", "{:.2f}"),
    ("model_error_max", "max |F_hat - DP_model| [N]", "{:.3f}")]


def _steady(run: Any) -> float | None:
    return None if run is None else float(np.mean(run.signal("v")[run.t > run.t[-1] - 5.0]))


def rover_table(exp: Experiment, runs: Mapping[str, Any], ended: Mapping[str, str],
                rows_in: Mapping[str, Mapping[str, Any]]) -> Table:
    """The rover experiment's table (module docstring)."""
    reference = _steady(runs.get("virtual-flat"))
    rows = []
    for r in exp.runs:
        run = runs[r.key]
        v_ss = _steady(run)
        mismatch = load_mismatch(run) if run is not None else None
        model = None
        if run is not None and "DP_model" in run.columns:
            late = run.t > 10.0
            model = float(np.max(np.abs(run.signal("F_hat") - run.signal("DP_model"))[late]))
        rows.append({"label": r.label, "ended": ended[r.key], "v_ss": v_ss,
                     "v_ss_difference": (v_ss - reference) / abs(reference)
                     if r.group == "flat" and r.role == "hils" and v_ss is not None and reference else None,
                     "x_end": float(run.signal("x_rover")[-1]) if run is not None else None,
                     "W_mismatch_mean": mismatch[0] if mismatch else None,
                     "W_mismatch_max": mismatch[1] if mismatch else None, "model_error_max": model})
    return Table("rover", exp.title, ROVER_COLUMNS, rows, {"statement": STATEMENT})

"""The paper's four experiments, declared: which runs each one has, its table, its figures.

Contract:

* :data:`EXPERIMENTS` maps ``exp1`` ... ``exp4`` to an :class:`Experiment` (and :func:`lookup` also
  finds ``rover`` (:data:`.catalog.ROVER`), which is not one of the paper's and not in ``all``): its runs (each a
  :class:`RunSpec`: a station file of ``stations/``, extra ``--set`` overrides, the role
  ``hils`` or ``actual``, the group it is compared within, e.g. a load, and a legend label),
  the kind of its table and the kinds of its figures (:mod:`hilsplc.analysis.experiments.figures`).
* :func:`run_experiments` runs every run of the chosen experiments on the virtual clock in
  worker processes (:func:`hilsplc.analysis.batch.run_all`), each into ``OUT/<key>/`` (with
  ``all``, ``OUT/<exp>/<key>/``), the user's ``--set`` overrides applied to every run before
  the run's own. Every station with the overrides is validated before anything runs (a bad
  value raises :class:`~hilsplc.errors.UsageError` naming the station). Once ``should_stop``
  is true the runs not started are cancelled; the tables and figures of what finished are
  still written.
* :func:`experiment_table` computes an experiment's table from its run directories with the
  tools that define each figure: Table 2 with :func:`~hilsplc.analysis.compare.compare`, the
  steady velocity, overshoot, settling time and sinkage with
  :func:`~hilsplc.analysis.metrics.transient_metrics`, the bar's dip and surge with
  :func:`~hilsplc.analysis.metrics.bar_metrics`; Exp. 2's vibration is the standard deviation
  of ``v`` over the same last 10 s as the steady velocity (:func:`vibration`). A run that did not finish gives ``None``
  cells, never a guess. :func:`write_table` writes ``NAME.txt``, ``NAME.json`` and ``NAME.csv``.
* The paper's own numbers and statements stand in :data:`PAPER` beside ours (in every table).

The package: :mod:`.declarations` (what an experiment is), :mod:`.catalog` (the experiments),
:mod:`.tables`, :mod:`.figures` and :mod:`.rover_figures`, and :mod:`.runner`.
"""
from __future__ import annotations

from hilsplc.analysis.experiments.catalog import EXPERIMENTS, PAPER, STATIONS, lookup, select
from hilsplc.analysis.experiments.declarations import Experiment, RunSpec
from hilsplc.analysis.experiments.runner import Outcome, run_experiments
from hilsplc.analysis.experiments.tables import Table, experiment_table, write_table

__all__ = ["EXPERIMENTS", "PAPER", "STATIONS", "Experiment", "Outcome", "RunSpec", "Table", "experiment_table",
           "lookup", "run_experiments", "select", "write_table"]

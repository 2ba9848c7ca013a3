"""Offline analysis of stations and recorded runs: never part of a running station.

Contract: nothing in the runtime (station loading, assembly, executive, record, blocks,
sim, plugins, clocks) imports this package; ``hilsplc.cli`` imports only the light
:mod:`.commands` (the analysis commands' parsers), inside ``make_parser``, and each command
imports its tool when it runs. ``tests/test_layers.py`` enforces both. The modules:

* :mod:`.compare`: the paper's Table 2 for a HILS run and a self-propelled run;
* :mod:`.sweep`: one station run for every combination of varied values;
* :mod:`.stability`: what ``hilsplc stability`` computes and prints, drawing on
  :mod:`.linear` (the one-delay loop model), :mod:`.lags` (with the rig's lags),
  :mod:`.loop` (a station's loop), :mod:`.operating_point` (c_s from the soil model) and
  :mod:`.estimate` (c_s from a record).
"""

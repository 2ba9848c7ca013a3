"""Offline analysis of stations and recorded runs: never part of a running station.

Contract: nothing in the runtime (station loading, assembly, executive, record, blocks,
sim, plugins, clocks) imports this package; ``hilsplc.cli`` imports it only inside the
commands that need it (``compare``, ``stability``, ``sweep``). ``tests/test_layers.py``
enforces both. The modules:

* :mod:`.compare`: the paper's Table 2 for a HILS run and a self-propelled run;
* :mod:`.sweep`: one station run for every combination of varied values;
* :mod:`.stability` and the modules it draws on: the linear stability of the HILS loop.
"""

"""The contract layer: what a plugin sees and implements.

:mod:`~hilsplc.contract.component` (``Device``, ``Block``, ``Status``, ``Context``),
:mod:`~hilsplc.contract.params` (parameter schemas), :mod:`~hilsplc.contract.units` (units of
the process image's signals), :mod:`~hilsplc.contract.clock` (real and virtual time),
:mod:`~hilsplc.contract.hookspecs` (the pluggy hooks) and :mod:`~hilsplc.contract.logs` (component
loggers). It imports nothing from the layers above it (station, scan, record, cli, analysis).
"""

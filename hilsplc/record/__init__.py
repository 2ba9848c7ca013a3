"""The record layer: what a run leaves on disk.

:mod:`~hilsplc.record.recorder` (the run directory: ``scan.csv``, ``summary.json``, the station copy)
and :mod:`~hilsplc.record.mcap_file` (``scan.mcap``, written by a separate process).
"""

"""The ``hilsplc`` command line: a module per command group.

:mod:`~hilsplc.cli.command` (the parser and :func:`main`), :mod:`~hilsplc.cli.common` (what the commands
share), :mod:`~hilsplc.cli.station_commands` (run, check, safe, unit), :mod:`~hilsplc.cli.plugin_commands`
(plugins), :mod:`~hilsplc.cli.status_command` (status), :mod:`~hilsplc.cli.analysis_commands` (compare,
metrics, stability, sweep, experiment, plot, replay: their analysis is imported only when they run).
"""
from __future__ import annotations

from hilsplc.cli.command import main, make_parser

__all__ = ["main", "make_parser"]

"""How a run ended (:class:`RunResult`) and the exit statuses of ``hilsplc run``."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hilsplc.contract.component import Status

EXIT_OK = 0
EXIT_INVALID = 2
EXIT_FAULT = 3


def primed_read(t: float) -> Status:
    """Scan 1's read of an input whose priming read was OK (and is scan 1's read)."""
    return Status.OK


@dataclass
class RunResult:
    """How a run ended."""

    ended: str                 # "duration" | "stopped" | "fault" | "refused" (hardware held by another process)
    reason: str
    scans: int
    exit_code: int
    fault: dict[str, Any] | None
    summary: dict[str, Any] = field(default_factory=dict)
    started: bool = True
    """False when nothing was opened (the record could not be created)."""
    record: Path | None = None
    """The run directory, when the run was recorded."""

"""What ``hilsplc replay`` and ``hilsplc whatif`` share: a recorded run's online changes applied again, and the
directory of the new run beside the record.

Contract: :func:`recorded_changes` gives an :class:`~hilsplc.scan.online.Online` of the session that applies
the changes of the run's ``summary.json`` (``changes``: tunes and forces, each after as many scans as in the
run), or the reason they cannot be applied (the caller raises its own error naming ``summary.json``).
:func:`new_run_dir` names ``RUN_DIR/<kind>-<UTC time>`` (``-1``, ``-2`` ... when taken); nothing is created.
"""
from __future__ import annotations

from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from hilsplc.errors import StationError
from hilsplc.scan.online import ChangeRefused, Online


def recorded_changes(assembly: Any, summary: Mapping[str, Any]) -> tuple[Online, str | None]:
    """The session's Online with the run's recorded changes scripted; and None, or why they cannot be."""
    online = Online(assembly)
    changes = summary.get("changes") or []
    try:
        if not isinstance(changes, list) or not all(isinstance(c, dict) for c in changes):
            raise ChangeRefused(f"changes must be a list of objects, not {changes!r:.60}")
        online.script(changes)
    except (ChangeRefused, StationError, KeyError, TypeError, ValueError) as exc:
        return online, f"a recorded online change cannot be applied again: {exc}"
    return online, None


def new_run_dir(run_dir: Path, kind: str) -> Path:
    """``run_dir/<kind>-<UTC time>``, or with ``-1``, ``-2`` ... appended when that exists."""
    base = run_dir / f"{kind}-{datetime.now(UTC).strftime('%Y%m%dT%H%M%SZ')}"
    out, i = base, 1
    while out.exists():
        out, i = Path(f"{base}-{i}"), i + 1
    return out

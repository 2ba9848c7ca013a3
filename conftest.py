"""Suite-wide selection: the ``timing`` tests (wall-clock cost checks) run only when ``-m`` names them.

``pytest -m timing`` runs them, ``pytest -m "not slow"`` (the fast tier) and a plain ``pytest`` leave them
out: a loaded machine must not fail the suite on a cost it cannot keep (``bench/`` measures the costs).
The markers themselves (``slow``, ``realtime``, ``faults``, ``timing``) are declared in pyproject.toml.
"""
from __future__ import annotations

import pytest


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if "timing" in (config.option.markexpr or ""):
        return
    kept, timing = [], []
    for item in items:
        (timing if item.get_closest_marker("timing") else kept).append(item)
    if timing:
        config.hook.pytest_deselected(items=timing)
        items[:] = kept

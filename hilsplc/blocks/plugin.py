"""Registers the built-in blocks (an entry point of hilsplc's own distribution).

Each module of the block library lists its block classes in ``BLOCKS``.
"""
from __future__ import annotations

from ..hookspecs import hookimpl
from . import dynamics, sources

MODULES = (dynamics, sources)


@hookimpl
def hilsplc_block_types():  # type: ignore[no-untyped-def]
    return [cls for module in MODULES for cls in module.BLOCKS]

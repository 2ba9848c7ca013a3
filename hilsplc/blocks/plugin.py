"""Registers the built-in blocks (an entry point of hilsplc's own distribution).

Each module of the block library lists its block classes in ``BLOCKS``.
"""
from __future__ import annotations

from hilsplc.blocks import (
    derived,
    disturbances,
    dynamics,
    guards,
    loads,
    obstacles,
    profiles,
    rates,
    rover_body,
    rover_wheels,
    sources,
)
from hilsplc.contract.component import Block
from hilsplc.contract.hookspecs import hookimpl

MODULES = (sources, profiles, loads, obstacles, disturbances, derived, rates, dynamics, guards, rover_wheels,
           rover_body)

HILSPLC_CONTRACT = ">=1.0,<2"
"""The hilsplc contract versions (``hilsplc.CONTRACT_VERSION``) this plugin supports."""


@hookimpl
def hilsplc_block_types() -> list[type[Block]]:
    return [cls for module in MODULES for cls in module.BLOCKS]

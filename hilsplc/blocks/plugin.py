"""Registers the built-in blocks (an entry point of hilsplc's own distribution)."""
from __future__ import annotations

from ..hookspecs import hookimpl
from .dynamics import Dynamics
from .sources import ConstantLoad, WheelCommand


@hookimpl
def hilsplc_block_types():  # type: ignore[no-untyped-def]
    return [Dynamics, ConstantLoad, WheelCommand]

"""Hook specifications: the contract between hilsplc and its plugins.

A plugin is a module (or object) registered under the entry-point group
``hilsplc``; it implements some of these hooks with ``@hilsplc.hookimpl``::

    # pyproject.toml of the plugin's distribution
    [project.entry-points.hilsplc]
    myrig = "hilsplc_myrig.plugin"

    # hilsplc_myrig/plugin.py
    from hilsplc import hookimpl
    from hilsplc.drive import MyDrive

    HILSPLC_CONTRACT = ">=1.0,<2"  # the contract versions (CONTRACT_VERSION) this plugin supports

    @hookimpl
    def hilsplc_device_types():
        return [MyDrive]

Only functions marked ``@hookimpl`` are hooks (one that merely has a hook's name is never
called). Hooks are called at configure time only (to learn which types exist); the per-scan
calls go through the plain bound methods of the :class:`~hilsplc.Device` and
:class:`~hilsplc.Block` instances, resolved before the first scan.
"""
from __future__ import annotations

from collections.abc import Sequence

import pluggy

from hilsplc.contract.component import Block, Device

PROJECT = "hilsplc"

CONTRACT_VERSION = "1.0"
"""The version of the plugin contract (these hooks, :class:`~hilsplc.Device`, :class:`~hilsplc.Block`),
``"MAJOR.MINOR"``: the major changes when a plugin written for the previous one may break, the minor
when something is added that older plugins can ignore. A plugin declares the versions it supports in
its entry-point module, ``HILSPLC_CONTRACT = ">=1.0,<2"`` (:mod:`hilsplc.station.registry` checks it)."""
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def hilsplc_device_types() -> Sequence[type[Device]]:  # type: ignore[empty-body]  # a spec: pluggy never runs it
    """Return the device classes this plugin provides.

    Each class must subclass :class:`hilsplc.Device` and implement ``read`` and/or ``write``
    (or declare ``SHARED_RESOURCE = True``), set ``TYPE`` to a unique type name
    (:data:`hilsplc.station.registry.TYPE_NAME`: lowercase identifiers joined by dots, at least two,
    ``"<plugin>.<device>"``, e.g. ``"serial.scale"``), and declare its parameters in ``PARAMS``
    and its ports in ``READS``/``WRITES`` (or ``ports()``). Two plugins providing the same
    ``TYPE`` is an error naming both, and the type is unusable until one of them is removed.
    """


@hookspec
def hilsplc_block_types() -> Sequence[type[Block]]:  # type: ignore[empty-body]  # a spec: pluggy never runs it
    """Return the block classes this plugin provides.

    Each class must subclass :class:`hilsplc.Block` and implement ``update``, set a unique ``TYPE``
    (the same rule as devices, e.g. ``"hils.dynamics"``), and declare ``PARAMS``, ``READS`` and
    ``WRITES``.
    """

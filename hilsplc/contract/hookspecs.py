"""Hook specifications: the contract between hilsplc and its plugins.

A plugin is a module (or object) registered under the entry-point group
``hilsplc``; it implements some of these hooks with ``@hilsplc.hookimpl``::

    # pyproject.toml of the plugin's distribution
    [project.entry-points.hilsplc]
    myrig = "hilsplc_myrig.plugin"

    # hilsplc_myrig/plugin.py
    from hilsplc import hookimpl
    from hilsplc.drive import MyDrive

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
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def hilsplc_device_types() -> Sequence[type[Device]]:  # type: ignore[empty-body]  # a spec: pluggy never runs it
    """Return the device classes this plugin provides.

    Each class must subclass :class:`hilsplc.Device` and implement ``read`` and/or ``write``
    (or declare ``SHARED_RESOURCE = True``), set ``TYPE`` to a unique
    dotted name (``"<plugin>.<device>"``, e.g. ``"serial.scale"``), and declare its
    parameters in ``PARAMS`` and its ports in ``READS``/``WRITES`` (or ``ports()``).
    Two plugins providing the same ``TYPE`` is an error naming both.
    """


@hookspec
def hilsplc_block_types() -> Sequence[type[Block]]:  # type: ignore[empty-body]  # a spec: pluggy never runs it
    """Return the block classes this plugin provides.

    Each class must subclass :class:`hilsplc.Block` and implement ``update``, set a unique ``TYPE``
    (e.g. ``"hils.dynamics"``), and declare ``PARAMS``, ``READS`` and ``WRITES``.
    """

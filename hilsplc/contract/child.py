"""Helper processes that run this process's own code: the argv of ``python -m MODULE`` that imports what we do.

The record's writer processes and the live view's publisher are ``python -m`` of a hilsplc module.
Started as plain ``[sys.executable, "-m", module]`` they import whatever *their* ``sys.path`` finds:
nothing at all when hilsplc is imported from a source tree that is not installed (a script that put
the tree on ``sys.path``, a benchmark run from ``bench/``), or another copy of hilsplc than the run's,
whose ring or pipe protocol may differ. :func:`module_argv` gives the child this process's
``sys.path`` (and nothing else of its state), so ``import hilsplc`` in it finds the same files.
"""
from __future__ import annotations

import sys


def module_argv(module: str, *args: str) -> list[str]:
    """The argv of ``python -m module args...`` whose imports resolve as this process's do.

    ``sys.argv`` in the child is ``[<module's file>, *args]``, as with ``-m``; its ``sys.path`` is
    this process's at the time of the call (relative entries resolve against the child's working
    directory, which it inherits).
    """
    boot = (f"import runpy, sys; sys.path[:] = {list(sys.path)!r}; "
            f"runpy.run_module({module!r}, run_name='__main__', alter_sys=True)")
    return [sys.executable, "-c", boot, *args]

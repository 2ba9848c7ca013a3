"""The ``hilsplc`` command's entry point: stop signals are handled from the first instruction.

The handlers of :mod:`hilsplc.stop` are installed before the command's modules (numpy, the
plugins) are imported, so a SIGTERM at any moment of the process's life ends it in a
documented way (see ``hilsplc.cli``); only one that arrives while the interpreter itself is
still starting, before this module runs (a few milliseconds), ends it by the signal.
"""
from __future__ import annotations

import sys

from .stop import StopRequest, install


def main() -> int:
    """Install the stop handlers, then run :func:`hilsplc.cli.main` with them."""
    stop = StopRequest()
    install(stop)
    from .cli import main as cli_main

    return cli_main(sys.argv[1:], stop=stop)


if __name__ == "__main__":
    sys.exit(main())

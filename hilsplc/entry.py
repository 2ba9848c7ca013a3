"""The ``hilsplc`` command's entry point: stop signals are handled from the first instruction.

The handlers of :mod:`hilsplc.scan.stop` are installed before the command's modules (numpy, the
plugins) are imported, so a SIGTERM at any moment of the process's life ends it in a
documented way (see ``hilsplc.cli``); only one that arrives while the interpreter itself is
still starting, before this module runs (a few milliseconds), ends it by the signal.
"""
from __future__ import annotations

import signal
import sys

from hilsplc.scan.stop import SIGNALS, StopRequest, install


def main() -> int:
    """Install the stop handlers, then run :func:`hilsplc.cli.main` with them.

    Once the command has returned, the stop signals are *ignored*: the interpreter's
    finalisation puts Python-level handlers back to the default action (which would end
    the process by the signal in its last milliseconds), but leaves ignored signals alone,
    so the exit status stays the command's.
    """
    stop = StopRequest()
    install(stop)
    try:
        from hilsplc.cli import main as cli_main

        return cli_main(sys.argv[1:], stop=stop)
    finally:
        for signum in SIGNALS:
            signal.signal(signum, signal.SIG_IGN)


if __name__ == "__main__":
    sys.exit(main())

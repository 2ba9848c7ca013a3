"""``python -m hilsplc.cli``: the ``hilsplc`` command."""
import sys

from hilsplc.cli.command import main

sys.exit(main())

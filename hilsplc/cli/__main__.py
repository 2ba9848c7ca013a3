"""``python -m hilsplc.cli``: the ``hilsplc`` command."""
import sys

from hilsplc.cli.main import main

sys.exit(main())

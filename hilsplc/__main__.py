import sys

from hilsplc.entry import main

sys.exit(main())

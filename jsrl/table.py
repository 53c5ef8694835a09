"""``python -m jsrl.table RUN_DIR...``: see :mod:`jsrl.analysis.tables`."""

import sys

from jsrl.analysis.tables import main

if __name__ == "__main__":
    sys.exit(main())

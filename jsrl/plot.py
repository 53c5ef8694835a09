"""``python -m jsrl.plot RUN_DIR...``: see :mod:`jsrl.analysis.plot`."""

import sys

from jsrl.analysis.plot import main

if __name__ == "__main__":
    sys.exit(main())

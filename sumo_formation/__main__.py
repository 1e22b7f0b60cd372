"""``python -m sumo_formation ...``: the command line, as ``sumo-formation ...``."""

import sys

from .cli import main

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""Entry point for ``python -m hand_rig``."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())

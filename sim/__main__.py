"""``python -m sim``: run the board emulator."""

import sys

from sim.cli import main

sys.exit(main())

"""``python -m rotorlink.sim``: run the board emulator."""

import sys

from rotorlink.sim.cli import main

sys.exit(main())

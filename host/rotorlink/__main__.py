"""``python -m rotorlink``: the `rotorlink` command."""

import sys

from rotorlink.cli import main

if __name__ == "__main__":
    sys.exit(main())

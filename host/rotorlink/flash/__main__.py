"""``python -m rotorlink.flash IMAGE URL``: the flash command on its own."""

from rotorlink.flash.cli import main

raise SystemExit(main())

"""The rotorlink board emulator: the firmware on the host against device
models and physics rigs, exposed on a pty, a TCP socket and CAN.

Start one from Python with :func:`launch` (see sim/README.md)."""

from rotorlink.sim.client import EmulatorProcess, launch
from rotorlink.sim.errors import SimError

__all__ = ["EmulatorProcess", "SimError", "launch"]

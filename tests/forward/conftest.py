"""Fixtures of the forwarder tests: the emulator (a real subprocess) and
real UDP listeners (helpers in fwd_helpers.py)."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from fwd_helpers import UdpListener


@pytest.fixture
def listeners() -> Iterator[list[UdpListener]]:
    """Four real UDP listeners on loopback."""
    ls = [UdpListener() for _ in range(4)]
    yield ls
    for lis in ls:
        lis.close()


@pytest.fixture
def coaxial() -> Iterator[Any]:
    """The coaxial rig at real time (every stream present: GPS, sonar, RC)."""
    from rotorlink import sim

    with sim.launch(rig="coaxial", seed=3, speed="real") as emu:
        yield emu


@pytest.fixture
def stand() -> Iterator[Any]:
    """The thrust stand at real time (load cells and RPM)."""
    from rotorlink import sim

    with sim.launch(rig="stand", seed=4, speed="real") as emu:
        yield emu

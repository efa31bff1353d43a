"""Fixtures of the emulator's end-to-end tests (helpers in simlink.py)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest
from rotorlink import sim
from simlink import Link


@pytest.fixture
def emulator_factory() -> Iterator[Callable[..., sim.EmulatorProcess]]:
    started: list[sim.EmulatorProcess] = []

    def make(**kw: Any) -> sim.EmulatorProcess:
        emu = sim.launch(**kw)
        started.append(emu)
        return emu

    yield make
    for e in started:
        e.stop()


@pytest.fixture
def link_factory() -> Iterator[Callable[[str], Link]]:
    links: list[Link] = []

    def make(url: str) -> Link:
        ln = Link(url)
        links.append(ln)
        return ln

    yield make
    for ln in links:
        ln.close()

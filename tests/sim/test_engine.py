"""The C engine in this process (through ctypes): a seed fixes the byte
stream however the run is cut into calls, and the parameter table's bounds
are enforced."""

from __future__ import annotations

import hashlib

import pytest
from rotorlink.sim.image import default_image
from rotorlink.sim.lib import Engine, build


@pytest.fixture(scope="module")
def engine() -> Engine:
    build()
    return Engine(build_first=False)


def _stream(eng: Engine, rig: str, seed: int, chunk_us: int, total_us: int = 2_000_000) -> str:
    eng.start(rig, seed)
    eng.flash_load(default_image())  # as the runner does: an empty flash boots into the ROM
    h = hashlib.sha256()
    while eng.time_us() < total_us:
        eng.run(min(chunk_us, total_us - eng.time_us()))
        h.update(eng.link_tx())
    assert total_us <= eng.time_us() < total_us + 1000  # a last pass's bit-banging may overrun
    return h.hexdigest()


@pytest.mark.parametrize("rig", ["stand", "coaxial"])
def test_the_stream_does_not_depend_on_how_the_run_is_cut(engine, rig):
    digests = {c: _stream(engine, rig, 5, c) for c in (250, 1000, 20_000, 400_000, 333)}
    assert len(set(digests.values())) == 1, digests
    assert _stream(engine, rig, 6, 1000) != digests[1000]


def test_parameter_bounds(engine):
    with pytest.raises(KeyError):
        engine.set_param("rotor.upper.k_Z", 1.0)
    with pytest.raises(ValueError, match=r"rotor\.upper\.k_T: -1\.0 outside"):
        engine.set_param("rotor.upper.k_T", -1.0)
    engine.set_param("rotor.upper.k_T", 3e-5)
    assert engine.get_param("rotor.upper.k_T") == 3e-5
    engine.set_param("rotor.upper.k_T", engine.params["rotor.upper.k_T"].default)

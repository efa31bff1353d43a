"""A reset cuts the board's UART mid-frame; the host holds the cut frame's
first bytes. The firmware starts its output with a lone 0x00 (SPEC 1), so
that fragment ends there and the boot HELLO after it decodes on its own.

Runs the C engine in this process: board time moves only by `run`, so the
cut falls at the same byte every time."""

from __future__ import annotations

from rotorlink.protocol import DecodeError, StreamDecoder
from rotorlink.sim import image
from rotorlink.sim.lib import Engine, build

BROWNOUT = 3  # hal_reset_cause


def _boot(eng: Engine) -> bytes:
    out = b""
    while b"\0" not in out[1:]:  # the delimiter, then the whole boot HELLO
        eng.run(250)
        out += eng.link_tx()
    return out


def test_the_boot_hello_after_a_cut_frame_decodes() -> None:
    build()
    eng = Engine(build_first=False)
    eng.start("still", 7)
    eng.flash_load(image.default_image())
    first = _boot(eng)
    assert first[0] == 0  # the firmware's first byte on the wire
    eng.run(100_000)
    stream = eng.link_tx()
    end = stream.rindex(b"\0", 0, len(stream) - 1)
    fragment = stream[: end + 1] + stream[end + 1: end + 12]  # whole frames, then a cut one
    assert b"\0" not in stream[end + 1: end + 12]
    eng.reset(BROWNOUT)
    boot = _boot(eng)
    assert boot[0] == 0
    events = StreamDecoder().feed(first + fragment + boot)
    hellos = [e for e in events if not isinstance(e, DecodeError) and e.name == "HELLO"]
    assert len(hellos) == 2, events[-3:]
    assert hellos[-1].reset_cause == BROWNOUT and hellos[-1].session_open == 0
    # the cut frame is one error, just before the boot HELLO
    assert isinstance(events[events.index(hellos[-1]) - 1], DecodeError)

"""A board reset ends what the board was sending, and a client that opens
the pty after it and flushes its input (stm32flash: open, TCIFLUSH, 0x7F,
read one byte) sees only what the board sends after the reset. Nothing from
before the reset may be left in the emulator to reach the kernel later,
behind the client's flush: stm32flash then reads it in answer to 0x7F
("Failed to init device"). Real ptys and the real engine, no timing: the
keep_all cases and the runner test set up states in which the old code
failed every time."""

from __future__ import annotations

import contextlib
import os
import select
import termios
import time
from collections.abc import Callable

import pytest
from rotorlink import sim
from rotorlink.protocol import CATALOGUE_HASH, PROTOCOL_VERSION, Encoder, StreamDecoder
from rotorlink.sim.lib import MODE_BOOTLOADER
from rotorlink.sim.link import PTY_RESET_KEEP, PtyLink
from simlink import REBOOT_MAGIC

ACK = 0x79  # the ROM's answer to 0x7F (AN3155)
STALE = 0xAA  # what the board sent before the reset


def _open_and_flush(path: str) -> int:
    """Opens the pty as stm32flash does (strace: O_RDWR|O_NOCTTY|O_NONBLOCK,
    then TCFLSH TCIFLUSH) and returns the fd."""
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    termios.tcflush(fd, termios.TCIFLUSH)
    return fd


def _read_some(fd: int, pump: Callable[[], None]) -> bytes:
    """The first bytes that reach fd, calling pump() between looks (a
    120 s hang guard, not a deadline)."""
    poll = select.poll()
    poll.register(fd, select.POLLIN)
    end = time.monotonic() + 120
    while time.monotonic() < end:
        pump()
        if poll.poll(1):
            return os.read(fd, 65536)
    raise AssertionError("nothing reached the client")


def _read_exactly(fd: int, n: int) -> bytes:
    """n bytes from fd (non-blocking): what the master wrote reaches the slave
    through the flip buffer, which a kworker pushes, so one read may return
    fewer than are on their way (seen under load). 120 s hang guard."""
    poll = select.poll()
    poll.register(fd, select.POLLIN)
    got = bytearray()
    end = time.monotonic() + 120
    while len(got) < n:
        assert time.monotonic() < end, f"only {len(got)} of {n} bytes reached the reader"
        if poll.poll(10):
            got += os.read(fd, n - len(got))
    return bytes(got)


# ---------------------------------------------------------------- the pty alone

@pytest.mark.parametrize("host_paced", [True, False])
@pytest.mark.parametrize("keep_all", [True, False])
def test_nothing_from_before_a_reset_reaches_a_client_that_opens_and_flushes(
        host_paced: bool, keep_all: bool) -> None:
    """The kernel is full of unread bytes and more wait in the emulator when
    the board resets; then a client opens, flushes, and gets the ROM's 0x79
    and nothing else. keep_all: the reset keeps more than waits in the
    emulator (part of the kept tail is in the kernel already), where the old
    reset_line neither flushed the kernel nor could write the rest into it
    (EAGAIN) and left it queued, to follow the client's flush (a short keep
    met the same case in 6 of 40 tries: how much of a 16 kB write the kernel
    takes varies, 11.7-15.9 kB here, and it left fewer than `keep` queued)."""
    link = PtyLink()
    link.host_paced = host_paced
    fd = -1
    try:
        link.write(bytes([STALE]) * 50_000)  # far more than the kernel takes (10-22 kB here)
        link.flush()
        # both places hold bytes (host paced, a reader that is gone keeps 16 kB queued).
        # What the master wrote reaches the slave's n_tty buffer (FIONREAD) through
        # the flip buffer, pushed by a kworker: poll() on the slave waits for that
        # (strict-wall mode's flush does not poll; a loaded machine showed 0 here)
        select.select([link.slave], [], [], 0)
        assert link.kernel_unread() > 0 and link.pending
        keep = len(link.pending) + 1000 if keep_all else 1000
        dropped = link.reset_line(keep)
        left = len(link.pending)
        fd = _open_and_flush(link.path)
        link.write(bytes([ACK]))  # the ROM's answer, after the client's 0x7F
        got = _read_some(fd, link.flush)
        assert got == bytes([ACK]), (len(got), got[:16].hex())
        assert left == 0  # all of the kept tail went to the kernel at the reset
        # exact: the kernel's unread bytes were taken back, the oldest dropped (host
        # paced, the emulator had already dropped what a reader that is gone missed)
        assert dropped + link.flushed == 50_000 - min(keep, PTY_RESET_KEEP)
    finally:
        if fd >= 0:
            os.close(fd)
        link.close()


@pytest.mark.parametrize("host_paced", [True, False])
def test_a_reset_keeps_exactly_the_unread_tail_for_a_reader_that_stays(host_paced: bool) -> None:
    """A reader that has read part of what the board sent and stays open:
    after the reset it reads the kept tail (the newest bytes, in order) and
    nothing older, nothing twice."""
    link = PtyLink()
    link.host_paced = host_paced
    fd = os.open(link.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        data = bytes(i % 251 for i in range(16_000))  # more than one write into the kernel takes
        link.write(data)
        link.flush()
        assert link.pending and link.flushed == 0
        first = _read_exactly(fd, 3000)  # the reader takes the oldest 3000
        assert first == data[:3000]
        dropped = link.reset_line(1500)
        assert dropped == len(data) - 3000 - 1500
        got = _read_exactly(fd, 1500)
        assert got == data[-1500:]
        # nothing more (poll() waits for the flip buffer: an empty answer is exact)
        assert not select.select([fd], [], [], 0)[0]
        link.flush()
        assert link.unread() == 0  # all read: the count comes down
    finally:
        os.close(fd)
        link.close()


# ---------------------------------------------------------------- through the runner

def test_the_firmwares_last_bytes_before_a_reboot_do_not_follow_a_clients_flush() -> None:
    """The firmware's ACK to REBOOT and its reset to the ROM come out of the
    same engine call while a reader has left telemetry unread. The reader
    closes; stm32flash's way of opening (open, TCIFLUSH, 0x7F) must get the
    ROM's 0x79 as its first byte. The old runner handed the call's bytes to
    the pty after the reset, where they waited behind the unread batch until
    the client's flush emptied the kernel, then came first."""
    from rotorlink.sim.runner import Emulator, Options

    sim.lib.build()
    emu = Emulator(Options(rig="stand", seed=4, speed=None, build=False))
    assert emu.pty is not None
    fd = -1
    try:
        host = os.open(emu.pty.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            enc = Encoder()
            os.write(host, b"\0" + enc.encode("HELLO_REQ", proto_version=PROTOCOL_VERSION,
                                              catalogue_hash=CATALOGUE_HASH))
            dec = StreamDecoder()
            names: list[str] = []
            end = time.monotonic() + 120  # a hang guard
            while "HELLO" not in names and time.monotonic() < end:
                emu._poll_io(0.001)
                emu.step(1000)
                with contextlib.suppress(BlockingIOError):
                    names += [getattr(m, "name", "") for m in dec.feed(os.read(host, 65536))]
            assert "HELLO" in names
            emu.step(5000)  # telemetry the reader leaves unread
            assert emu.pty.unread() > 0
            os.write(host, enc.encode("REBOOT", mode=1, magic=REBOOT_MAGIC))
            while emu.eng.link_rx_done_us() <= emu.eng.time_us() and time.monotonic() < end:
                emu._poll_io(0.01)  # REBOOT into the board's receive queue
            before = emu.clock.total
            emu.step(50_000)  # the ACK, the drain, the 1 ms grace and the reset: one call
            assert emu.eng.mode() == MODE_BOOTLOADER
            assert emu.clock.total > before  # the firmware's last bytes came out of that call
        finally:
            os.close(host)  # the reader goes away without reading the rest
        fd = _open_and_flush(emu.pty.path)
        os.write(fd, b"\x7f")

        def pump() -> None:
            emu._poll_io(0.0)
            emu.step(1000)

        got = _read_some(fd, pump)
        assert got == bytes([ACK]), got[:32].hex()
    finally:
        if fd >= 0:
            os.close(fd)
        emu.close()

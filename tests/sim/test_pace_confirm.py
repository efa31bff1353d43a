"""The pty's read confirmation never waits on the reader: a reader that has
read every byte of a batch is confirmed at the emulator's next look, in
whatever pieces it read it, so host pacing (board time at most the lead past
the oldest unread byte) can never hold the board while the reader waits for
bytes the emulator still keeps (suspect (a) of the "no sample for 1 s"
defect; it did not happen: the bench runs use TCP, and this is why the pty
cannot do it either).

Each pattern reads three batches (what the kernel took of PTY_BATCH each)
the way a host might:
what n_tty holds (FIONREAD) and then the rest as the flip buffer refills it,
all but the last byte and then that byte, one byte at a time, and in one
large read. After every read the confirmation must be exact in the safe
direction (a byte not read is never counted read), and after the last byte
of a batch the next flush() must confirm it and hand the kernel the next
batch, with no other event in between."""

from __future__ import annotations

import fcntl
import os
import select
import termios
from collections.abc import Callable

import pytest
from rotorlink.sim.link import PTY_BATCH, PtyLink

HANG_GUARD_MS = 30_000
"""How long a read may wait for bytes the kernel is moving (a hang guard only)."""


def _fionread(fd: int) -> int:
    return int.from_bytes(fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"), "little")


def _read(fd: int, n: int) -> bytes:
    """Up to n bytes, waiting for the first (the flip buffer refills n_tty
    from a kernel worker after a read)."""
    p = select.poll()
    p.register(fd, select.POLLIN)
    assert p.poll(HANG_GUARD_MS), "no byte arrived: the pty holds none the reader can read"
    return os.read(fd, n)


Look = Callable[[int], None]
"""Called after each read with the bytes that read returned."""


def _ntty_then_rest(fd: int, left: int, look: Look) -> None:
    while left:
        got = len(_read(fd, min(left, _fionread(fd) or 1)))
        look(got)
        left -= got


def _pieces(size: int | None) -> Callable[[int, int, Look], None]:
    def read(fd: int, left: int, look: Look) -> None:
        while left:
            got = len(_read(fd, min(left, size or left)))
            look(got)
            left -= got
    return read


def _all_but_one_then_one(fd: int, left: int, look: Look) -> None:
    _pieces(None)(fd, left - 1, look)
    _pieces(1)(fd, 1, look)


PATTERNS: dict[str, Callable[[int, int, Look], None]] = {
    "n_tty then the rest": _ntty_then_rest,
    "all but one, then one": _all_but_one_then_one,
    "byte by byte": _pieces(1),
    "one large read": _pieces(None),
}


def _open_like_pyserial(path: str) -> int:
    """Raw, VMIN 1, VTIME 0, as pyserial sets a port (the emulator's poll on
    its own slave fd reads the same tty's settings: input counts as there
    from VMIN bytes on)."""
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
    attrs = termios.tcgetattr(fd)
    attrs[3] &= ~(termios.ICANON | termios.ECHO)
    attrs[6][termios.VMIN] = 1
    attrs[6][termios.VTIME] = 0
    termios.tcsetattr(fd, termios.TCSANOW, attrs)
    return fd


@pytest.mark.parametrize("pattern", list(PATTERNS))
def test_a_reader_that_has_read_a_batch_is_confirmed_at_once(pattern: str) -> None:
    link = PtyLink()
    fd = _open_like_pyserial(link.path)
    done = [0, 0, 0]  # bytes read, of them in the batch being read; bytes written

    def look(got: int) -> None:
        """The emulator's look after each of the reader's reads."""
        done[0] += got
        done[1] += got
        batch = link.batch
        link.flush()
        left = done[2] - done[0]
        if done[1] < batch:  # inside a batch: never a byte counted read too early
            assert link.unread() >= left > 0
            assert link.batch == batch
        else:  # the batch's last byte: confirmed at this look, the next one handed over
            assert link.unread() == left, (pattern, done[0])
            assert (link.batch > 0) == (left > 0), "the next batch did not go to the kernel"

    try:
        # one batch first: two more wait in the emulator only once the reader has
        # shown itself (a pty nobody reads keeps just the newest PTY_GONE_KEEP bytes)
        link.write(bytes(PTY_BATCH))
        done[2] = PTY_BATCH
        batches = 0
        while link.batch:
            assert link.unread() == done[2] - done[0]
            done[1] = 0
            # the kernel may take a little less than PTY_BATCH: a batch is what it took
            PATTERNS[pattern](fd, link.batch, look)
            batches += 1
            if batches == 1:
                link.write(bytes(2 * PTY_BATCH))
                done[2] += 2 * PTY_BATCH
        assert done[0] == done[2] == 3 * PTY_BATCH and batches >= 3
        assert link.unread() == 0 and not link.pending
    finally:
        os.close(fd)
        link.close()


def test_a_byte_not_yet_read_keeps_the_batch_unconfirmed() -> None:
    """The safe direction, at the edge: with one byte of the batch still in
    the pty (the reader took all the others), no look confirms the batch."""
    link = PtyLink()
    fd = _open_like_pyserial(link.path)
    try:
        link.write(bytes(PTY_BATCH))
        n = link.batch  # what the kernel took (about PTY_BATCH)
        _pieces(None)(fd, n - 1, lambda got: None)
        for _ in range(100):
            link.flush()
            assert link.unread() == PTY_BATCH  # the batch counts whole until confirmed
        assert len(_read(fd, 10)) == 1
        link.flush()
        assert link.unread() == PTY_BATCH - n
    finally:
        os.close(fd)
        link.close()

"""The Board's intake gives the same on both decode paths.

Where the protocol's C helper (``_fastdecode.c``, ``make proto-ext``) is built,
`rotorlink.rx.Receiver` decodes each read through it (it is `StreamDecoder.feed`);
where it is not, through its own column checks and the pure-Python decoder. Both
must hand a Board's consumers the same thing: every batch's bytes, messages,
rejected frames and samples, and the same link counters, on a recorded
thrust-stand run with damage spliced in (every golden vector, and a run longer
than any frame), whatever way the reads cut it: read by read through a
`Receiver`, and through a real `Board` on a pty, compared with one-shot decode of
the whole stream.
"""

from __future__ import annotations

import json
import random
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
import rotorlink
from peer import PtyPeer
from rotorlink.protocol import StreamDecoder, codec
from rotorlink.protocol.catalogue import MESSAGES
from rotorlink.protocol.codec import DecodeError
from rotorlink.protocol.message import Message
from rotorlink.rx import LinkCounters, Receiver, RxBatch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "protocol"))
from protocol_testutil import fast_helper, record_stand

ROOT = Path(__file__).resolve().parents[2]
ARM_MAGIC = 0x214D5241
NAMES = {spec.msg_id: spec.name for spec in MESSAGES.values()}
SPECIAL = [MESSAGES[n].msg_id for n in ("ACK", "STATUS", "TEXT", "HELLO")]

def _vectors() -> list[bytes]:
    out = []
    for path in sorted((ROOT / "protocol" / "vectors").glob("*.json")):
        out += [bytes.fromhex(v["stream"]) for v in json.loads(path.read_text())["vectors"]]
    return out


@pytest.fixture(scope="module")
def damaged() -> bytes:
    """The stand recording with every vector and an overlong run spliced in."""
    frames = record_stand(400).split(b"\0")
    vectors = [*_vectors(), bytes(range(1, 256)) * 2]   # 510 bytes without a delimiter
    out: list[bytes] = []
    for i, f in enumerate(frames[:-1]):
        out.append(f + b"\0")
        if i % 2 == 1 and vectors:
            out += [b"\0", vectors.pop(0), b"\0"]
    assert not vectors, "the recording is too short to hold every vector"
    return b"".join(out) + frames[-1]


def _helper() -> ModuleType:
    """The C helper, built first if this checkout has not built it yet."""
    return fast_helper("not a checkout and the C helper is not installed: the Python path "
                       "is tested alone (tests/host/test_rx.py)")


def _use(monkeypatch: pytest.MonkeyPatch, mod: ModuleType | None) -> None:
    """Decode through the C helper, or (None) through the Python paths alone, as
    codec.py sets itself up where the helper is (not) built."""
    monkeypatch.setattr(codec, "_fast_feed", None if mod is None else mod.feed)
    monkeypatch.setattr(StreamDecoder, "feed",
                        StreamDecoder._feed_py if mod is None else mod.method)


def _canon_msg(m: Message) -> tuple[Any, ...]:
    return (type(m).__name__, tuple(m))


def _canon_err(e: DecodeError) -> tuple[Any, ...]:
    return (e.kind.value, e.data, e.seq, e.msg_id, e.version)


def _counters(c: LinkCounters) -> dict[str, Any]:
    """What a read's cut cannot change (reads and bytes_out can)."""
    return {"frames_ok": c.frames_ok, "decode_errors": dict(c.decode_errors),
            "seq_gaps": c.seq_gaps, "by_message": dict(c.by_message),
            "bytes_skipped": c.bytes_skipped}


class Seen:
    """Everything a batch tap and the special-message hook saw."""

    def __init__(self) -> None:
        self.data = b""
        self.messages: list[tuple[Any, ...]] = []
        self.errors: list[tuple[Any, ...]] = []
        self.samples: list[tuple[Any, ...]] = []
        self.ids = b""
        self.special: list[tuple[Any, ...]] = []
        self.fast_batches = 0   # healthy batches with messages built on the way in
        self.lazy_batches = 0   # batches whose messages wait for first use (rx's own checks)

    def tap(self, b: RxBatch) -> None:
        if b._raws is None and b._messages is not None and b._messages and not b.errors:
            self.fast_batches += 1
        elif b._raws is not None:
            self.lazy_batches += 1
        self.data += b.data
        self.ids += b.ids
        self.messages += map(_canon_msg, b.messages)
        self.errors += map(_canon_err, b.errors)
        self.samples += [(s.name, s.t_board_us, s.timestamped) for s in b.samples()]
        assert [m[0] for m in map(_canon_msg, b.select(["IMU", "STATUS"]))] == \
            [n for n, _ in self.messages[len(self.messages) - len(b):] if n in ("IMU", "STATUS")]


def _through_receiver(stream: bytes, cuts: list[int]) -> tuple[Seen, Receiver]:
    seen = Seen()
    rx = Receiver(False, SPECIAL, lambda m, t: seen.special.append(_canon_msg(m)),
                  lambda t: None)
    rx.batch_taps.append(seen.tap)
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        rx.feed(stream[a:b], 1000)
    return seen, rx


def _reference(stream: bytes) -> tuple[list[tuple[Any, ...]], list[tuple[Any, ...]]]:
    """Messages and errors of one-shot decode, errors before the first message dropped
    (a Receiver not yet synced skips them)."""
    events = StreamDecoder().feed(stream)
    first = next(i for i, e in enumerate(events) if isinstance(e, Message))
    return ([_canon_msg(e) for e in events if isinstance(e, Message)],
            [_canon_err(e) for e in events[first:] if isinstance(e, DecodeError)])


def _cut_sets(n: int) -> Iterator[tuple[str, list[int]]]:
    for size in (1, 3, 8, 31, 64, 250, 1000, 4096):
        yield f"every {size} bytes", list(range(size, n, size))
    rnd = random.Random(12)
    for k in range(4):
        yield f"random cuts {k}", sorted(rnd.sample(range(1, n), n // 60))


def test_the_stream_holds_every_kind_of_damage(damaged: bytes) -> None:
    d = StreamDecoder()
    d.feed(damaged)
    c = d.counters()
    assert c["frames_ok"] > 1000
    assert all(c[k] > 0 for k in ("cobs_errors", "too_short", "oversize", "crc_errors",
                                  "wrong_version", "unknown_id", "bad_length", "seq_gaps"))


def test_receiver_reads_give_the_same_on_both_paths(damaged: bytes,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    fast = _helper()
    msgs, errs = _reference(damaged)
    cut_data = damaged[:damaged.rfind(0) + 1]
    results: dict[str, list[Any]] = {}
    for name, mod in (("c", fast), ("python", None)):
        _use(monkeypatch, mod)
        for label, cuts in _cut_sets(len(damaged)):
            seen, rx = _through_receiver(damaged, cuts)
            # each path, on its own, against the whole stream decoded at once
            assert seen.messages == msgs, (name, label)
            assert seen.errors == errs, (name, label)
            assert seen.data == cut_data, (name, label)
            assert seen.ids == bytes(m[1][1] for m in msgs), (name, label)
            assert rx.counters.frames_ok == len(msgs), (name, label)
            assert sum(rx.counters.decode_errors.values()) == len(errs), (name, label)
            results.setdefault(label, []).append(
                (seen.messages, seen.errors, seen.samples, seen.special, seen.data,
                 _counters(rx.counters), dict(rx.presync_errors), rx.anchor,
                 rx._decoder.counters(), rx._decoder.buffered))
            if label == "every 250 bytes":
                # each path is the one taken: healthy reads decode in the helper
                # (messages built on the way in) or lazily through rx's own checks
                if name == "c":
                    assert seen.fast_batches > 50 and seen.lazy_batches == 0
                else:
                    assert seen.lazy_batches > 50
    for label, (c, py) in results.items():
        assert c == py, label


@pytest.mark.parametrize("path", ["c", "python"])
def test_a_board_on_a_pty_receives_the_damaged_stream_whole(
        path: str, damaged: bytes, monkeypatch: pytest.MonkeyPatch) -> None:
    """A real Board, its reader cutting the stream where the pty's reads fall."""
    _use(monkeypatch, _helper() if path == "c" else None)
    msgs, errs = _reference(damaged)
    body = damaged[:damaged.rfind(0) + 1]   # an unfinished last frame never completes
    seen = Seen()
    done = threading.Event()

    def tap(b: RxBatch) -> None:
        seen.tap(b)
        if len(seen.data) >= len(body):
            done.set()

    # no handshake (the recording holds the session's HELLO and STATUS of its
    # own board) and no background TIMESYNC, whose answers would interleave
    with PtyPeer() as peer, rotorlink.connect(peer.path, handshake=False,
                                              sync_interval=1e9) as board:
        board.add_batch_tap(tap)
        sub = board.subscribe("*", maxlen=1_000_000)
        peer.write_raw(body)
        assert done.wait(120), "the Board did not receive the whole stream (hang guard)"
        got = sub.drain()
        counters = board.counters
    assert seen.data == body
    assert seen.messages == msgs
    assert seen.errors == errs
    assert [_canon_msg(s.msg) for s in got] == msgs
    assert [(s.name, s.t_board_us, s.timestamped) for s in got] == seen.samples
    by: dict[str, int] = {}
    for _, values in msgs:
        by[NAMES[values[1]]] = by.get(NAMES[values[1]], 0) + 1
    ref = StreamDecoder()
    ref.feed(damaged)
    assert _counters(counters) == {
        "frames_ok": len(msgs),
        "decode_errors": {k: v for k, v in
                          ((kind, sum(1 for e in errs if e[0] == kind))
                           for kind in {e[0] for e in errs})},
        "seq_gaps": ref.seq_gaps,
        "by_message": by,
        "bytes_skipped": 0,     # the recording starts with a valid frame
    }
    assert counters.bytes_in == len(body)

"""`log`'s recorder on the Board's receive path (rotorlink.rx.Receiver, the
real decoder): records end at frame delimiters, each stamped with the
receive time of the read that completed its frames."""

from __future__ import annotations

from pathlib import Path

from rotorlink.log import _Recorder
from rotorlink.protocol.batch import decode_log
from rotorlink.protocol.codec import Encoder
from rotorlink.protocol.log import LogReader, LogWriter
from rotorlink.rx import MAX_HELD, Receiver


def _receiver(rec: _Recorder) -> Receiver:
    rx = Receiver(False, (), lambda m, t: None, lambda t: None)
    rx.batch_taps = [rec]
    return rx


def test_trickled_frames_keep_the_time_their_last_byte_arrived(tmp_path: Path) -> None:
    enc = Encoder()
    frames = [enc.encode("RANGE", t_us=i, distance=100 * i, quality=50, status=0)
              for i in range(3)]
    stream = b"".join(frames)
    path = tmp_path / "t.rlog"
    with LogWriter(path) as w:
        rx = _receiver(_Recorder(w))
        ends = []
        for k in range(0, len(stream), 3):  # 3-byte reads, 1 us apart
            chunk = stream[k:k + 3]
            rx.feed(chunk, 1000 + k)
            if 0 in chunk:
                ends.append(1000 + k)
    records = list(LogReader(path))
    assert len(records) == 3  # one per read that ended a frame, not one per read
    assert b"".join(r.data for r in records) == stream
    cap = decode_log(path)
    assert cap["RANGE"]["t_host_ns"].tolist() == ends
    assert cap["RANGE"]["distance"].tolist() == [0, 100, 200]
    assert rx.counters.frames_ok == 3 and rx.counters.reads == len(range(0, len(stream), 3))


def test_garbage_without_delimiter_is_written_past_the_cap(tmp_path: Path) -> None:
    path = tmp_path / "g.rlog"
    with LogWriter(path) as w:
        rx = _receiver(_Recorder(w))

        def written() -> int:
            return w.records + w.pending_records

        rx.feed(b"\x55" * (MAX_HELD - 1), 1)
        assert written() == 0
        rx.feed(b"\x55", 2)
        assert written() == 1
        rx.feed(b"\x01\x02", 3)  # an unfinished frame: never received whole
        assert written() == 1
    assert sum(len(r.data) for r in LogReader(path)) == MAX_HELD


def test_a_reset_no_check_reported_is_still_an_event(tmp_path: Path) -> None:
    # the recording ends (duration 0 here; Ctrl-C during a reopen alike) after
    # the reader judged a reset but before any check() raised it
    import time

    import rotorlink
    from peer import PtyPeer, hello_fields
    from rotorlink.log import record
    from rotorlink.protocol.catalogue import CATALOGUE_HASH, PROTOCOL_VERSION

    with PtyPeer() as peer, rotorlink.connect(peer.path, sync_interval=3600.0,
                                              link_timeout=3600.0) as board:
        def reset_now() -> None:  # once the recording runs: a reset, judged
            boot = hello_fields(CATALOGUE_HASH, PROTOCOL_VERSION, 0)
            boot["reset_cause"] = 3
            peer.send("HELLO", **boot)  # a boot HELLO: the board reset on its own
            end = time.monotonic() + 120.0  # a hang guard
            while board.counters.board_resets == 0:
                assert time.monotonic() < end, "the reader never judged the boot HELLO"
                time.sleep(0.005)

        summary = record(board, LogWriter(tmp_path / "r.rlog"), duration=0.0,
                         on_ready=reset_now)
    assert [e.kind for e in summary.events] == ["board_reset"]

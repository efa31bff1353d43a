"""The streaming decoder's state and values where the C helper keeps them.

Where ``_fastdecode.c`` is built, StreamDecoder's state (the frame in progress,
the discard flag, the expected sequence number, frames_ok and seq_gaps) is a C
struct, its base class, and 8 and 16-bit field values are shared int objects.
These tests pin down that both are invisible: after every read the state the
Python paths see is the state the pure-Python decoder keeps, the attributes
refuse values the decoder could never hold (instead of corrupting it), and every
8/16-bit value decodes to the right int, at both ends of each range.
"""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from protocol_testutil import BLOCK_HELPER, fast_helper, load_vectors, record_stand
from rotorlink.protocol import Encoder, Message, StreamDecoder, codec

ROOT = Path(__file__).resolve().parents[2]


def _helper() -> ModuleType:
    return fast_helper()


def _use(monkeypatch: pytest.MonkeyPatch, mod: ModuleType | None) -> None:
    monkeypatch.setattr(codec, "_fast_feed", None if mod is None else mod.feed)
    monkeypatch.setattr(StreamDecoder, "feed",
                        StreamDecoder._feed_py if mod is None else mod.method)


@pytest.fixture(scope="module")
def damaged() -> bytes:
    """A stand recording with every vector, two empty frames and an overlong run
    spliced in between its frames."""
    frames = record_stand(300).split(b"\0")
    extra = [bytes.fromhex(v["stream"]) for _, v in load_vectors()]
    extra += [b"\0\0", bytes(range(1, 256)) * 3]
    out: list[bytes] = []
    for i, f in enumerate(frames[:-1]):
        out.append(f + b"\0")
        if i % 3 == 2 and extra:
            out += [extra.pop(0), b"\0"]
    assert not extra
    return b"".join(out) + frames[-1]


def _state(d: StreamDecoder) -> tuple[Any, ...]:
    return (d._pend, d._over, d._expected, d.buffered, *d.counters().values())


def _trace(stream: bytes, size: int) -> Iterator[tuple[Any, ...]]:
    d = StreamDecoder()
    for i in range(0, len(stream), size):
        events = d.feed(stream[i:i + size])
        yield (len(events), _state(d))


@pytest.mark.parametrize("size", [1, 7, 8, 26, 64, 247, 248, 4096])
def test_state_after_every_read_is_the_python_decoders(damaged: bytes, size: int,
                                                       monkeypatch: pytest.MonkeyPatch
                                                       ) -> None:
    mod = _helper()
    _use(monkeypatch, None)
    python = list(_trace(damaged, size))
    _use(monkeypatch, mod)
    fast = list(_trace(damaged, size))
    assert fast == python
    # the trace met errors, and (reads shorter than the 765-byte run) a discard
    # that outlived a read
    assert python[-1][1][5] > 0 and (size > 765 or any(s[1][1] for s in python))


def test_the_state_is_the_c_struct_and_starts_as_the_python_one() -> None:
    mod = _helper()
    d = StreamDecoder()
    assert isinstance(d, mod.State)
    assert _state(d) == (b"", False, -1, 0, *([0] * 9))
    d.feed(record_stand(50)[:3000])
    assert d._expected >= 0 and d.frames_ok > 0
    d.reset()
    assert _state(d) == (b"", False, -1, 0, *([0] * 9))


def test_the_state_refuses_what_a_decoder_never_holds() -> None:
    _helper()
    d = StreamDecoder()
    d._pend = bytes(range(1, 248))
    assert d._pend == bytes(range(1, 248)) and d.buffered == 247
    with pytest.raises(ValueError, match="at most 247"):
        d._pend = bytes(248)
    with pytest.raises(TypeError, match="bytes"):
        d._pend = bytearray(3)    # type: ignore[assignment]
    assert d.buffered == 247      # a refused value leaves the state as it was
    for bad in (-2, 256):
        with pytest.raises(ValueError, match=r"-1 or 0\.\.255"):
            d._expected = bad
    with pytest.raises(TypeError):
        d._expected = 1.0         # type: ignore[assignment]
    with pytest.raises(TypeError, match="int"):
        d.frames_ok = "1"         # type: ignore[assignment]
    for name in ("_pend", "_over", "_expected", "frames_ok", "seq_gaps"):
        with pytest.raises(AttributeError, match="cannot delete"):
            delattr(d, name)
    d.seq_gaps = 2**40
    d.frames_ok += 3
    d._over = 1                   # type: ignore[assignment]  # truth value, as Python
    assert (d.seq_gaps, d.frames_ok, d._over) == (2**40, 3, True)


def test_feed_refuses_a_decoder_of_another_kind() -> None:
    mod = _helper()

    class Plain:
        pass

    with pytest.raises(TypeError, match="StreamDecoder"):
        mod.feed(Plain(), b"\x01\x00")


_EDGES = {
    "i16": [-32768, -32767, -257, -256, -6, -5, -1, 0, 1, 255, 256, 257, 32766, 32767],
    "u16": [0, 1, 255, 256, 257, 32767, 32768, 65534, 65535],
}


def test_sixteen_bit_values_at_every_edge(monkeypatch: pytest.MonkeyPatch) -> None:
    """IMU (i16 fields) and OUTPUTS (u16 pulses) at the ends of their ranges and
    around CPython's own small ints, decoded twice (made, then shared): each is
    the int the Python path decodes."""
    mod = _helper()
    enc = Encoder()
    frames = []
    i16, u16 = _EDGES["i16"], _EDGES["u16"]
    for rep in range(2):
        for k in range(len(i16)):
            a = [i16[k], i16[-1 - k], i16[(k + 3) % len(i16)]]
            frames.append(enc.encode("IMU", t_us=k + rep, accel=a, gyro=a[::-1],
                                     temp=i16[k]))
        spec = codec.message_spec("OUTPUTS")
        n = spec.by_name["pulse_us"].count
        fields: dict[str, Any] = {}
        for f in spec.fields:
            if f.name == "pulse_us":
                fields[f.name] = [u16[(j + rep) % len(u16)] for j in range(n)]
            else:
                fields[f.name] = 0 if not f.is_array else [0] * f.count
        frames.append(enc.encode("OUTPUTS", **fields))
    stream = b"".join(frames)
    _use(monkeypatch, None)
    want = [tuple(m) for m in StreamDecoder().feed(stream) if isinstance(m, Message)]
    _use(monkeypatch, mod)
    d = StreamDecoder()
    d.feed(frames[0])                 # primes the sequence: the rest is the helper's
    got = [tuple(m) for m in d.feed(stream[len(frames[0]):])]
    assert d.frames_ok == len(want) == len(frames)
    assert [tuple(m) for m in StreamDecoder().feed(frames[0])] + got == want
    seen = {v for t in got for v in t[2:]}
    assert set(i16) | set(u16) <= seen
    assert all(type(v) is int for t in got for v in t)


@pytest.mark.parametrize("how", ["copy", "deepcopy", "pickle"])
def test_a_copied_decoder_goes_on_as_the_original(how: str) -> None:
    """Mid-frame, mid-sequence: a copy holds the whole state (part of it in C)."""
    import copy
    import pickle
    stream = record_stand(100)
    d = StreamDecoder()
    d.feed(stream[:5013])
    assert d.buffered > 0 and d._expected >= 0
    c = {"copy": copy.copy, "deepcopy": copy.deepcopy,
         "pickle": lambda x: pickle.loads(pickle.dumps(x))}[how](d)
    assert type(c) is StreamDecoder and _state(c) == _state(d)
    rest = stream[5013:]
    assert [tuple(m) for m in c.feed(rest)] == [tuple(m) for m in d.feed(rest)]
    assert _state(c) == _state(d)


_WITHOUT_HELPER = BLOCK_HELPER + """
import tempfile, pathlib
sys.path.insert(0, "tests/protocol")
from protocol_testutil import record_stand
from rotorlink.protocol import LogWriter, StreamDecoder, batch, codec, decode_log
assert codec._FAST is None and batch._scan is None and StreamDecoder.__bases__ == (object,)
stream = record_stand(300)
d = StreamDecoder()
n = sum(len(d.feed(stream[i:i + 8])) for i in range(0, len(stream), 8))
assert n == d.frames_ok > 300 and d._expected >= 0 and "_pend" in vars(d)
with tempfile.TemporaryDirectory() as tmp:
    log = pathlib.Path(tmp) / "can.rlog"
    with LogWriter(log, max_block=100) as w:
        for i in range(0, len(stream), 8):
            w.write(stream[i:i + 8], t_ns=i)
    cap = decode_log(log)
    assert cap.counters == d.counters() and cap.host_time
    print(len(cap), n)
"""


def test_without_the_helper_the_python_paths_decode_streams_and_logs() -> None:
    """An interpreter that cannot import the helper: the decoder's state is plain
    attributes and decode_log the numpy passes, giving the same counts."""
    import sys
    res = subprocess.run([sys.executable, "-c", _WITHOUT_HELPER], capture_output=True,
                         text=True, check=False, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    total, n = map(int, res.stdout.split())
    assert total == n

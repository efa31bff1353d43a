"""Encoder, typed messages and their checks; the codec against the independent encoder."""

from __future__ import annotations

import math
import random
import struct
import subprocess
import sys
import zlib
from typing import Any

import pytest
from protocol_testutil import ROOT, load_make_vectors
from rotorlink.errors import RotorlinkError
from rotorlink.protocol import (
    CATALOGUE_HASH,
    MESSAGES,
    PROTOCOL_VERSION,
    CatalogueMismatch,
    DecodeError,
    Encoder,
    FieldCountError,
    FieldRangeError,
    FieldTypeError,
    MessageSpec,
    MissingFieldError,
    Outcome,
    ProtocolError,
    SequenceError,
    StreamDecoder,
    UnexpectedFieldError,
    UnknownMessageError,
    check_hello,
    decode_frame,
    encode_frame,
    encode_message,
    message_spec,
    messages,
)

MV = load_make_vectors()


def random_fields(spec: MessageSpec, rnd: random.Random, kind: str = "rand") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in spec.fields:
        if f.is_tail:
            n = {"min": 0, "max": f.count}.get(kind, rnd.randint(0, f.count))
            out[f.name] = bytes(rnd.randrange(256) for _ in range(n))
            continue

        def one(f: Any = f) -> Any:
            if f.is_float:
                v = {"min": -3.4028234663852886e38, "max": 3.4028234663852886e38}.get(
                    kind, rnd.uniform(-1e6, 1e6))
                return struct.unpack("<f", struct.pack("<f", v))[0]
            return {"min": int(f.lo), "max": int(f.hi)}.get(
                kind, rnd.choice([int(f.lo), int(f.hi), 0, rnd.randint(int(f.lo), int(f.hi))]))

        out[f.name] = tuple(one() for _ in range(f.count)) if f.is_array else one()
    return out


@pytest.mark.parametrize("name", list(MESSAGES))
def test_round_trip_every_message(name: str) -> None:
    spec = MESSAGES[name]
    cls = messages.BY_NAME[name]
    rnd = random.Random(name)
    enc = Encoder(first_seq=250)
    dec = StreamDecoder()
    sent = []
    wire = b""
    for kind in ("min", "max", "rand", "rand", "rand", "rand", "rand", "rand"):
        fields = random_fields(spec, rnd, kind)
        sent.append((enc.next_seq, fields))
        wire += enc.encode(name, **fields)
    got = dec.feed(wire)
    assert dec.counters()["frames_ok"] == len(sent)
    assert dec.seq_gaps == 0
    for (seq, fields), msg in zip(sent, got, strict=True):
        assert isinstance(msg, cls)
        assert msg.name == name and msg.msg_id == spec.msg_id and msg.seq == seq
        assert msg.to_dict() == fields
        for f in spec.fields:
            assert getattr(msg, f.attr) == fields[f.name]
            assert msg.field(f.name) == fields[f.name]
        assert cls.create(seq, **fields) == msg
        assert encode_message(msg) == encode_frame(name, seq, **fields)


@pytest.mark.parametrize("name", list(MESSAGES))
def test_encoder_matches_the_independent_encoder(name: str) -> None:
    spec = MESSAGES[name]
    rnd = random.Random("ind" + name)
    for _ in range(20):
        fields = random_fields(spec, rnd)
        seq = rnd.randrange(256)
        plain = {k: (list(v) if isinstance(v, tuple) else v) for k, v in fields.items()}
        assert encode_frame(name, seq, **fields) == MV.msg_wire(name, seq, plain)


def test_wire_sizes() -> None:
    enc = Encoder()
    imu = enc.encode("IMU", t_us=1, accel=(1, 2, 3), gyro=(4, 5, 6), temp=7)
    assert len(imu) == 26
    batch = enc.encode("IMU_BATCH", t0_us=0, dt_us=250, temp=0, accel=[1] * 24, gyro=[2] * 24)
    assert len(batch) == 112 and len(batch) / 8 == 14
    assert imu[-1] == 0 and 0 not in imu[:-1]


def test_crc_is_zlib_over_the_implicit_version_byte() -> None:
    wire = encode_frame("ARM", 9, magic=0x214D5241)
    raw = MV.cobs_decode(wire[:-1])
    body = raw[:-4]
    assert body == bytes([9, 0x21]) + b"ARM!"
    assert int.from_bytes(raw[-4:], "little") == zlib.crc32(body, zlib.crc32(b"\x01"))


def test_encoder_owns_seq_and_wraps() -> None:
    enc = Encoder(first_seq=254)
    seqs = []
    for _ in range(4):
        seqs.append(enc.next_seq)
        enc.encode(messages.DISARM)
    assert seqs == [254, 255, 0, 1]
    # an explicit seq leaves the encoder's own alone
    assert decode_frame(enc.encode_frame("DISARM", 77)).seq == 77
    assert enc.next_seq == 2
    msg = messages.IMU.build(5, t_us=1, accel=(0, 0, 0), gyro=(0, 0, 0), temp=0)
    assert decode_frame(enc.encode(msg)).seq == 2


def test_reserved_names_get_an_underscore() -> None:
    ack = decode_frame(encode_frame("ACK", 40, msg_id=0x21, seq=7))
    assert isinstance(ack, messages.ACK)
    assert (ack.seq, ack.msg_id, ack.seq_, ack.msg_id_) == (40, 0x03, 7, 0x21)
    assert ack.to_dict() == {"msg_id": 0x21, "seq": 7}
    assert messages.ACK.build(40, msg_id=0x21, seq=7) == ack


def test_scaled_values() -> None:
    m = messages.IMU.build(0, t_us=5, accel=(2048, -2048, 0), gyro=(164, 0, -164), temp=-13248)
    acc = m.scaled("accel")
    assert isinstance(acc, tuple)
    ax, ay, az = acc
    assert math.isclose(ax, 9.80665) and math.isclose(ay, -9.80665) and az == 0.0
    gyro = m.scaled("gyro")
    assert isinstance(gyro, tuple) and math.isclose(gyro[0], math.radians(10.0))
    temp = m.scaled("temp")
    assert isinstance(temp, float) and math.isclose(temp, -100.0 + 25.0)
    assert m.scaled("t_us") == 5.0
    with pytest.raises(UnexpectedFieldError, match=r"IMU\.nope"):
        m.scaled("nope")
    text = messages.TEXT.build(0, severity=6, text=b"hi")
    with pytest.raises(UnexpectedFieldError, match="bytes tail"):
        text.scaled("text")
    assert "IMU(seq=0, t_us=5, accel=(2048, -2048, 0)" in repr(m)


@pytest.mark.parametrize(("fields", "exc", "match"), [
    ({"t_us": -1}, FieldRangeError, r"IMU\.t_us: -1 out of range for u32 \(0\.\.4294967295\)"),
    ({"t_us": 2**32}, FieldRangeError, r"IMU\.t_us: 4294967296 out of range"),
    ({"accel": (0, 32768, 0)}, FieldRangeError, r"IMU\.accel\[1\]: 32768 out of range for i16"),
    ({"accel": (0, 0)}, FieldCountError, r"IMU\.accel: 2 values, 3 expected"),
    ({"accel": 5}, FieldTypeError, r"IMU\.accel: 5 is not a sequence"),
    ({"temp": 1.5}, FieldTypeError, r"IMU\.temp: 1\.5 is not an integer \(i16\)"),
    ({"temp": True}, FieldTypeError, r"IMU\.temp: True is not an integer"),
    ({"temp": None}, FieldTypeError, r"IMU\.temp"),
    ({"bogus": 1}, UnexpectedFieldError, r"IMU\.bogus: no such field \(has: t_us, accel"),
])
def test_encode_rejects_bad_values(fields: dict[str, Any], exc: type[Exception],
                                   match: str) -> None:
    base: dict[str, Any] = {"t_us": 1, "accel": (1, 2, 3), "gyro": (4, 5, 6), "temp": 7}
    base.update(fields)
    enc = Encoder()
    with pytest.raises(exc, match=match) as info:
        enc.encode("IMU", **base)
    assert isinstance(info.value, ProtocolError) and isinstance(info.value, RotorlinkError)
    assert enc.next_seq == 0     # nothing was sent


def test_encode_rejects_missing_tail_and_float_errors() -> None:
    with pytest.raises(MissingFieldError, match=r"IMU\.temp: missing value \(i16\)"):
        encode_frame("IMU", 0, t_us=1, accel=(1, 2, 3), gyro=(4, 5, 6))
    with pytest.raises(FieldRangeError, match=r"TEXT\.text: 201 bytes, at most 200"):
        encode_frame("TEXT", 0, severity=6, text=b"x" * 201)
    with pytest.raises(FieldTypeError, match=r"TEXT\.text: str is not bytes"):
        encode_frame("TEXT", 0, severity=6, text="hello")
    with pytest.raises(FieldRangeError, match=r"CONFIG_LOADCELL\.scale: 1e\+39 is too large"):
        encode_frame("CONFIG_LOADCELL", 0, channel=0, scale=1e39)
    with pytest.raises(FieldTypeError, match=r"RPM\.rpm\[0\]: 'a' is not a number"):
        encode_frame("RPM", 0, t_us=0, rpm=("a", 1.0), stale=0)
    # f32 values are rounded to what the wire carries
    m = messages.RPM.build(0, t_us=0, rpm=(0.1, 1e-50), stale=0)
    assert m.rpm == (struct.unpack("<f", struct.pack("<f", 0.1))[0], 0.0)


def test_unknown_messages_and_bad_seq() -> None:
    with pytest.raises(UnknownMessageError, match=r"no message 'IMU2' in catalogue 0x"):
        encode_frame("IMU2", 0)
    with pytest.raises(UnknownMessageError, match=r"id 0x7f"):
        message_spec(0x7F)
    with pytest.raises(UnknownMessageError, match="not a message name or message class"):
        encode_frame(int, 0)  # type: ignore[arg-type]
    for bad in (-1, 256, 1.0, True):
        with pytest.raises(SequenceError, match=r"not an integer in 0\.\.255"):
            encode_frame("DISARM", bad)  # type: ignore[arg-type]
    with pytest.raises(SequenceError):
        Encoder(first_seq=300)
    with pytest.raises(SequenceError):
        messages.DISARM.create(-1)


def test_decode_frame_single() -> None:
    w = encode_frame("RANGE", 3, t_us=10, distance=1234, quality=90, status=0)
    m = decode_frame(w)
    assert isinstance(m, messages.RANGE) and m.distance == 1234
    assert decode_frame(w[:-1]) == m
    bad = bytearray(w)
    bad[-2] ^= 0x40
    err = decode_frame(bytes(bad))
    assert isinstance(err, DecodeError) and err.kind == Outcome.CRC and err.kind == "CRC"
    with pytest.raises(ProtocolError, match="empty frame"):
        decode_frame(b"\0")
    with pytest.raises(ProtocolError, match="0x00 at offset"):
        decode_frame(w + w)


def test_errors_that_know_the_frame_carry_seq_and_id() -> None:
    d = StreamDecoder()
    ev = d.feed(MV.wire(MV.frame(9, 0x7F, b"")) + MV.wire(MV.frame(10, 0x11, b"\x01"))
                + MV.wire(MV.frame(11, 0x22, b"", version=3)))
    errs = [e for e in ev if isinstance(e, DecodeError)]
    assert len(errs) == len(ev)
    assert [(e.kind, e.seq, e.msg_id, e.version) for e in errs] == [
        (Outcome.UNKNOWN_ID, 9, 0x7F, None), (Outcome.BAD_LENGTH, 10, 0x11, None),
        (Outcome.WRONG_VERSION, 11, 0x22, 3)]


def test_check_hello_names_both_hashes() -> None:
    fields: dict[str, Any] = {f.name: 0 for f in MESSAGES["HELLO"].fields}
    ok = messages.HELLO.create(0, **{**fields, "proto_version": PROTOCOL_VERSION,
                                     "catalogue_hash": CATALOGUE_HASH})
    check_hello(ok)
    bad = messages.HELLO.create(0, **{**fields, "proto_version": PROTOCOL_VERSION,
                                      "catalogue_hash": 0xDEADBEEF})
    with pytest.raises(CatalogueMismatch) as info:
        check_hello(bad)
    text = str(info.value)
    assert f"{CATALOGUE_HASH:#010x}" in text and "0xdeadbeef" in text
    assert info.value.theirs_hash == 0xDEADBEEF and isinstance(info.value, ProtocolError)


def test_catalogue_hash_is_the_documented_one() -> None:
    assert CATALOGUE_HASH == MV.CHASH


def test_generated_messages_module_is_current() -> None:
    r = subprocess.run([sys.executable, "-m", "rotorlink.protocol.codegen", "--check"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr


def test_generated_messages_hold_no_doc_text() -> None:
    """A doc-string edit in the catalogue must not make messages.py stale."""
    from rotorlink.protocol import codegen

    text = codegen.render()
    docs = [m.doc for m in MESSAGES.values() if m.doc]
    docs += [f.doc for m in MESSAGES.values() for f in m.fields if len(f.doc) > 12]
    assert docs and not [d for d in docs if d in text]
    assert f"{CATALOGUE_HASH:#010x}" in text


def test_messages_are_immutable_and_picklable() -> None:
    import pickle

    m = messages.GPS.create(1, **{f.name: 1 for f in MESSAGES["GPS"].fields})
    with pytest.raises(AttributeError):
        m.lat = 5  # type: ignore[misc]
    assert pickle.loads(pickle.dumps(m)) == m
    assert type(pickle.loads(pickle.dumps(m))) is messages.GPS


def test_encode_message_object_checks_again() -> None:
    bare = messages.IMU((1, 0x11, 5, 1, 2, 3, 4, 5, 6, 70000))   # temp out of i16 range
    with pytest.raises(FieldRangeError, match=r"IMU\.temp: 70000 out of range"):
        encode_message(bare)
    with pytest.raises(ProtocolError, match="not a message tuple"):
        encode_message(messages.IMU((1, 0x12)))
    ok = messages.IMU.build(3, t_us=5, accel=(1, 2, 3), gyro=(4, 5, 6), temp=7)
    with pytest.raises(ProtocolError, match="not both"):
        Encoder().encode(ok, temp=1)


def test_crc_residue_and_feed_types() -> None:
    from rotorlink.protocol.codec import CRC_INIT, CRC_RESIDUE

    rnd = random.Random(3)
    for n in (0, 1, 7, 100, 246):
        body = bytes(rnd.randrange(256) for _ in range(n))
        crc = zlib.crc32(body, CRC_INIT).to_bytes(4, "little")
        assert zlib.crc32(body + crc, CRC_INIT) == CRC_RESIDUE
    d = StreamDecoder()
    with pytest.raises(ProtocolError, match="takes bytes, not str"):
        d.feed("abc")  # type: ignore[arg-type]
    assert d.feed(bytearray(b"\x01\x00")) == [DecodeError(Outcome.TOO_SHORT, b"\x01")]

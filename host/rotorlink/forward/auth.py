"""Authentication of command datagrams from the network.

Key file (`--key FILE`): one line, either 64 hex digits (the 32-byte key
itself) or a passphrase whose SHA-256 is the key (what MAVProxy's
`signing setup PASSPHRASE` and Mission Planner do for MAVLink 2 signing).
The file must not be readable by group or others.

Raw command datagram (`--format raw`), all little-endian::

    "RLC1" | u64 timestamp_us (sender's Unix time) | u64 counter | frames | HMAC[32]

where HMAC is HMAC-SHA256(key) over everything before it and `frames` are
whole encoded frames of host-to-board messages (protocol/SPEC.md 1). A
datagram is accepted when the HMAC checks out, its timestamp is within
`window_s` of the receiver's clock (else *stale*) and its counter is above
the last accepted one (else *replay*; a sender starts at any value and
counts up).

MAVLink 2 (`--format mavlink`): the message must be signed (incompat flag
0x01) with the same key, and is judged by the MAVLink 2 signing rules
(mavlink.io, "Message Signing", "Accepting Signed Packets"), which is what
pymavlink's `setup_signing`, MAVProxy and Mission Planner implement:

- the signature (first 48 bits of SHA-256 over key, the frame and the
  link id and timestamp) must match (else *bad_signature*);
- a *link* is the (link id, system id, component id) of the sender; its
  48-bit timestamps (10 µs units since 2015-01-01 00:00 UTC) must increase
  strictly (else *replayed*). Signers advance the timestamp by one unit per
  message and resync to their clock only now and then, so an established
  link's timestamp may fall far behind the wall clock: that is normal, and
  only the order is checked;
- a link not seen before is accepted only if its timestamp is within
  NEW_LINK_WINDOW_S (one minute) of this PC's clock, either way (else
  *stale*): a capture older than that cannot be replayed to a freshly
  started forwarder.

The signature is checked before any timestamp is recorded, so a forged
message cannot advance a link's timestamp and lock its sender out.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import stat
import struct
import time
from dataclasses import dataclass
from pathlib import Path

from rotorlink.forward.errors import KeyFileError

RAW_MAGIC = b"RLC1"
_RAW_HEAD = struct.Struct("<4sQQ")
RAW_HEAD_SIZE = _RAW_HEAD.size
HMAC_SIZE = 32
DEFAULT_WINDOW_S = 2.0
"""Raw commands: largest accepted clock difference between sender and
forwarder (our own format stamps every datagram with the sender's clock): NTP
keeps two PCs on a LAN within milliseconds; two seconds covers a PC without it."""
NEW_LINK_WINDOW_S = 60.0
"""MAVLink: how far from this PC's clock a new link's first timestamp may be
(the signing spec's one minute, 6,000,000 units of 10 µs)."""
MAVLINK_EPOCH_S = 1420070400
"""2015-01-01 00:00:00 UTC, the MAVLink 2 signing timestamp's epoch."""
_SIG_LEN = 13
_INCOMPAT_SIGNED = 0x01


def load_key(path: str | Path) -> bytes:
    """The 32-byte shared key from a key file (see module docstring)."""
    p = Path(path)
    try:
        st = p.stat()
        text = p.read_text("utf-8")
    except FileNotFoundError:
        raise KeyFileError(f"key file {str(p)!r} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise KeyFileError(f"cannot read key file {str(p)!r}: {exc}") from None
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise KeyFileError(
            f"key file {str(p)!r} is readable by others (mode {stat.S_IMODE(st.st_mode):o}): "
            f"chmod 600 {p}"
        )
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise KeyFileError(f"key file {str(p)!r} is empty")
    if len(lines) > 1:
        raise KeyFileError(f"key file {str(p)!r} must hold one line, it has {len(lines)}")
    line = lines[0]
    if len(line) == 64:
        try:
            return bytes.fromhex(line)
        except ValueError:
            pass
    if len(line) < 8:
        raise KeyFileError(
            f"key file {str(p)!r}: a passphrase needs at least 8 characters (or give 64 hex digits)"
        )
    return hashlib.sha256(line.encode("utf-8")).digest()


def write_key(path: str | Path, key: bytes | None = None) -> bytes:
    """Write a key file (mode 600) holding `key` or a new random one; returns the key."""
    key = os.urandom(32) if key is None else key
    if len(key) != 32:
        raise KeyFileError(f"a key is 32 bytes, got {len(key)}")
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(key.hex() + "\n")
    os.chmod(path, 0o600)
    return key


def seal_raw(key: bytes, frames: bytes, counter: int, timestamp_us: int | None = None) -> bytes:
    """A raw command datagram carrying `frames` (the sender's side)."""
    ts = time.time_ns() // 1000 if timestamp_us is None else timestamp_us
    body = _RAW_HEAD.pack(RAW_MAGIC, ts, counter) + frames
    return body + hmac.new(key, body, hashlib.sha256).digest()


@dataclass
class AuthCounters:
    accepted: int = 0
    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0
    stale: int = 0
    malformed: int = 0


class RawVerifier:
    """Checks raw command datagrams; `verify(d)` returns the frames or None (counted)."""

    def __init__(self, key: bytes, window_s: float = DEFAULT_WINDOW_S) -> None:
        self.key = key
        self.window_us = int(window_s * 1e6)
        self.last_counter = -1
        self.counters = AuthCounters()

    def verify(self, datagram: bytes, now_us: int | None = None) -> bytes | None:
        c = self.counters
        if len(datagram) < RAW_HEAD_SIZE + HMAC_SIZE:
            if datagram[:4] == RAW_MAGIC:
                c.malformed += 1
            else:
                c.unsigned += 1
            return None
        magic, ts, counter = _RAW_HEAD.unpack_from(datagram)
        if magic != RAW_MAGIC:
            c.unsigned += 1
            return None
        body, tag = datagram[:-HMAC_SIZE], datagram[-HMAC_SIZE:]
        if not hmac.compare_digest(hmac.new(self.key, body, hashlib.sha256).digest(), tag):
            c.bad_signature += 1
            return None
        now = time.time_ns() // 1000 if now_us is None else now_us
        if abs(now - ts) > self.window_us:
            c.stale += 1
            return None
        if counter <= self.last_counter:
            c.replayed += 1
            return None
        self.last_counter = counter
        c.accepted += 1
        return body[RAW_HEAD_SIZE:]


def mavlink_now() -> int:
    """The current MAVLink 2 signing timestamp (10 µs units since 2015)."""
    return (time.time_ns() // 1000 - MAVLINK_EPOCH_S * 1_000_000) // 10


class MavlinkVerifier:
    """Checks the MAVLink 2 signature of one whole message buffer (the rules
    are in the module docstring)."""

    def __init__(self, key: bytes, new_link_window_s: float = NEW_LINK_WINDOW_S) -> None:
        self.key = key
        self.new_link_window = int(new_link_window_s * 100_000)
        self.streams: dict[tuple[int, int, int], int] = {}
        """Last accepted timestamp per link (link id, system, component)."""
        self.counters = AuthCounters()

    def verify(self, msgbuf: bytes, now: int | None = None) -> bool:
        """True if `msgbuf` (one whole MAVLink 2 message) is signed with our key,
        in order on its link; `now` is the local signing time (default: the clock)."""
        c = self.counters
        if len(msgbuf) < 12 or msgbuf[0] != 0xFD or not msgbuf[2] & _INCOMPAT_SIGNED:
            c.unsigned += 1
            return False
        if len(msgbuf) < 10 + _SIG_LEN + 2:
            c.malformed += 1
            return False
        link_id = msgbuf[-13]
        tlow, thigh = struct.unpack_from("<IH", msgbuf, len(msgbuf) - 12)
        ts = tlow | thigh << 32
        digest = hashlib.sha256(self.key + msgbuf[:-6]).digest()[:6]
        if not hmac.compare_digest(digest, msgbuf[-6:]):
            c.bad_signature += 1
            return False
        stream = (link_id, msgbuf[5], msgbuf[6])
        last = self.streams.get(stream)
        if last is None:
            t_now = mavlink_now() if now is None else now
            if abs(t_now - ts) > self.new_link_window:
                c.stale += 1
                return False
        elif ts <= last:
            c.replayed += 1
            return False
        self.streams[stream] = ts
        c.accepted += 1
        return True

"""`rotorlink forward --format raw` from the emulator (a real subprocess)
to real UDP listeners: every datagram checked."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from fwd_helpers import UdpListener, free_udp_port, run_cli, start_cli, wait_until
from rotorlink.forward.core import frame_id
from rotorlink.forward.dest import BURST_S, MAX_DATAGRAM
from rotorlink.protocol.codec import DecodeError, StreamDecoder, encode_frame


def decode_datagrams(datagrams: list[bytes]) -> tuple[Counter[str], StreamDecoder]:
    """Every datagram must hold whole valid frames; counts by message name."""
    dec = StreamDecoder()
    names: Counter[str] = Counter()
    for d in datagrams:
        assert d.endswith(b"\x00"), "a datagram must end with a frame delimiter"
        assert len(d) <= MAX_DATAGRAM
        for ev in dec.feed(d):
            assert not isinstance(ev, DecodeError), ev
            names[ev.name] += 1
        assert dec.buffered == 0, "a frame was split across datagrams"
    return names, dec


def test_raw_to_three_listeners_every_datagram(coaxial: Any, listeners: list[UdpListener],
                                               tmp_path: Path) -> None:
    a, b, c, _ = listeners
    stats = tmp_path / "stats.json"
    r = run_cli(["forward", coaxial.url, "--to", a.addr, "--to", b.addr, "--to", c.addr,
                 "--duration", "3", "--stats-json", str(stats)])
    assert r.returncode == 0, r.stderr
    assert f"to {a.addr}, {b.addr}, {c.addr}" in r.stderr
    st = json.loads(stats.read_text())
    for lis in (a, b, c):  # the listeners' threads read what is in their sockets
        n = st["destinations"][lis.addr]["datagrams"]
        wait_until(lambda lis=lis, n=n: len(lis.received) >= n, f"{n} datagrams at {lis.addr}")
    # all three saw the same datagrams, in the same order, and all that were sent
    assert a.datagrams == b.datagrams == c.datagrams
    for lis in (a, b, c):
        counters = st["destinations"][lis.addr]
        assert counters["datagrams"] == len(lis.datagrams)
        assert counters["unreachable"] == counters["dropped_full"] == 0
    names, dec = decode_datagrams(a.datagrams)
    assert dec.seq_gaps == 0
    assert st["frames"] == sum(names.values())
    # the coaxial rig's streams in their board-time ratio (IMU 1 kHz, STATUS 10 Hz):
    # how many arrive in 3 s of wall time depends on the emulator's pace, not checked
    assert names["IMU"] > 100, names
    assert 80 <= names["IMU"] / names["STATUS"] <= 125, names
    for stream in ("STATUS", "GPS", "RANGE", "POWER", "OUTPUTS", "RC_INPUT", "RPM"):
        assert names[stream] > 0, f"no {stream}: {names}"
    assert st["inbound"]["datagrams"] == 0


def test_down_destination_counted_others_unaffected(coaxial: Any, tmp_path: Path) -> None:
    live = UdpListener()
    dead = free_udp_port()
    stats = tmp_path / "stats.json"
    try:
        r = run_cli(["forward", coaxial.url, "--to", f"127.0.0.1:{dead}", "--to", live.addr,
                     "--duration", "2", "--stats-json", str(stats)])
        assert r.returncode == 0, r.stderr
        st = json.loads(stats.read_text())
        down = st["destinations"][f"127.0.0.1:{dead}"]
        up = st["destinations"][live.addr]
        wait_until(lambda: len(live.received) >= up["datagrams"], "every datagram read")
        # every ICMP port unreachable is reported once, on the next send or receive:
        # which of the two comes first is the scheduler's choice (the inbound
        # thread's recv takes the report, or the reader's next send fails with
        # it), so the datagrams refused at send time may be any number, 0 too
        assert down["unreachable"] > 100
        assert down["datagrams"] + down["not_sent"] == up["datagrams"]
        assert up["datagrams"] == len(live.datagrams)
        names, dec = decode_datagrams(live.datagrams)
        assert dec.seq_gaps == 0 and names["IMU"] > 100
    finally:
        live.close()


def test_viewer_that_starts_late_gets_the_stream(coaxial: Any) -> None:
    port = free_udp_port()
    proc = start_cli(["forward", coaxial.url, "--to", f"127.0.0.1:{port}", "--duration", "3"])
    try:
        time.sleep(1.5)
        late = UdpListener(port)
        late.wait_for(200, timeout=5)
        assert proc.wait(timeout=20) == 0
        names, dec = decode_datagrams(late.datagrams)
        assert names["IMU"] > 100 and dec.seq_gaps == 0
        late.close()
    finally:
        proc.kill()
        proc.wait()


def test_rate_limits_per_destination(coaxial: Any, listeners: list[UdpListener],
                                     tmp_path: Path) -> None:
    a, b, _, _ = listeners
    stats = tmp_path / "s.json"
    r = run_cli(["forward", coaxial.url, "--to", f"{a.addr},IMU=100,RC_INPUT=0", "--to", b.addr,
                 "--rate", "RPM=10", "--duration", "3", "--stats-json", str(stats)])
    assert r.returncode == 0, r.stderr
    st = json.loads(stats.read_text())
    sent = st["destinations"]
    for lis in (a, b):
        n = sent[lis.addr]["datagrams"]
        wait_until(lambda lis=lis, n=n: len(lis.received) >= n, f"{n} datagrams at {lis.addr}")
    na, _ = decode_datagrams(a.datagrams)
    nb, _ = decode_datagrams(b.datagrams)
    # limits count host time: at most hz * (T + BURST_S) + 1 in the T seconds the
    # board was attached, whatever the board's pace; from below only "limited, not off"
    span = st["attached_s"]
    assert 0 < span < 10
    assert nb["IMU"] > 2 * na["IMU"] > 0, (na, nb)
    assert na["IMU"] <= 100 * (span + BURST_S) + 1, (na, span)
    assert na["RC_INPUT"] == 0 and nb["RC_INPUT"] > 10
    assert 0 < na["RPM"] <= 10 * (span + BURST_S) + 1
    assert 0 < nb["RPM"] <= 10 * (span + BURST_S) + 1
    assert na["STATUS"] == nb["STATUS"] > 0
    assert sent[a.addr]["rate_limited"] > 0


class StderrLines:
    """A subprocess's stderr lines, read by a thread as they come."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        assert proc.stderr is not None
        self.lines: list[str] = []
        self._stream = proc.stderr
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        for line in self._stream:
            self.lines.append(line)

    def has(self, text: str) -> bool:
        return any(text in ln for ln in self.lines)

    @property
    def text(self) -> str:
        return "".join(self.lines)

    def join(self) -> None:
        self._thread.join(timeout=30)


def test_board_reset_and_link_loss_are_survived(coaxial: Any, tmp_path: Path) -> None:
    """Each step waits for the forwarder to report the last one (its stderr),
    so the faults land where they are meant to however slow the machine is;
    the CLI is stopped with Ctrl-C (SIGINT) once it has forwarded again."""
    lis = UdpListener()
    stats = tmp_path / "s.json"
    proc = start_cli(["forward", coaxial.url, "--to", lis.addr, "--stats-json", str(stats)])
    err = StderrLines(proc)
    try:
        # the reset must come while forwarding, not during the CLI's start-up
        wait_until(lambda: len(lis.received) >= 200, "datagrams from the forwarder")
        coaxial.fault("brownout")
        wait_until(lambda: err.has("session re-opened after the board reset"),
                   f"the session re-opened: {err.text}")
        coaxial.fault("link_drop", duration_ms=3000)
        wait_until(lambda: err.has(f"reconnected to {coaxial.url}"), f"a reconnect: {err.text}")
        after = len(lis.received)
        wait_until(lambda: len(lis.received) >= after + 200, "datagrams after the reconnect")
        proc.send_signal(signal.SIGINT)
        # 130: the exit status of a program stopped by Ctrl-C (rotorlink.cli), after
        # the forwarder wrote its counters
        assert proc.wait(timeout=60) == 130, err.text
        err.join()
    finally:
        proc.kill()
        lis.close()
    text = err.text
    assert "board reset (reset cause BROWNOUT)" in text, text
    assert "reconnecting" in text, text
    st = json.loads(stats.read_text())
    assert st["board_resets"] == 1
    # whole, valid frames kept flowing after the reconnect
    names, dec = decode_datagrams([d for _, d, _ in lis.received[after:]])
    assert names["IMU"] > 100 and dec.seq_gaps == 0, names


def test_frame_id_of_every_message() -> None:
    from rotorlink.protocol.catalogue import MESSAGES

    for name, spec in MESSAGES.items():
        for seq in (0, 1, 255):
            fields = {f.name: (b"" if f.is_tail else (0,) * f.count if f.is_array else 0)
                      for f in spec.fields}
            frame = encode_frame(name, seq, **fields)
            assert frame_id(frame) == spec.msg_id, (name, seq)
    assert frame_id(b"\x00") == -1
    assert frame_id(b"\x02\x05\x00") == -1


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--to", "nohostport"], "expected HOST:PORT"),
        (["--to", "127.0.0.1:99999"], "outside 1..65535"),
        (["--to", "127.0.0.1:x"], "is not a number"),
        (["--to", "no.such.host.invalid:5000"], "cannot resolve"),
        (["--to", "127.0.0.1:5000,FOO=3"], "'FOO' is not a stream"),
        (["--to", "127.0.0.1:5000,IMU=fast"], "is not a number"),
        (["--to", "127.0.0.1:5000,IMU"], "is not STREAM=HZ"),
        (["--to", "127.0.0.1:5000", "--rate", "IMU=-1"], "must be >= 0 Hz"),
        (["--to", "127.0.0.1:5000", "--format", "mavlink", "--rate", "IMU=5"],
         "'IMU' is not a stream"),
        (["--to", "127.0.0.1:5000", "--allow-commands"], "--allow-commands needs --key"),
        (["--to", "127.0.0.1:5000", "--allow-arm"], "--allow-arm needs --allow-commands"),
        (["--to", "127.0.0.1:5000", "--bind", "203.0.113.7:40000"], "cannot send to"),
        (["--to", "127.0.0.1:5000", "--duration", "0"], "--duration must be > 0"),
        (["--to", "127.0.0.1:5000", "--system-id", "0"], "--system-id must be 1..255"),
    ],
)
def test_bad_arguments_are_clear_errors(args: list[str], message: str) -> None:
    r = run_cli(["forward", "socket://127.0.0.1:9", *args])
    assert r.returncode == 1, r.stderr
    assert message in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_bad_key_files(tmp_path: Path) -> None:
    cases: list[tuple[str, int, str]] = [
        ("", 0o600, "is empty"),
        ("short\n", 0o600, "at least 8 characters"),
        ("one line\ntwo lines\n", 0o600, "must hold one line"),
        ("a good passphrase\n", 0o644, "readable by others"),
    ]
    for i, (text, mode, message) in enumerate(cases):
        key = tmp_path / f"k{i}"
        key.write_text(text)
        os.chmod(key, mode)
        r = run_cli(["forward", "socket://127.0.0.1:9", "--to", "127.0.0.1:5000",
                     "--allow-commands", "--key", str(key)])
        assert r.returncode == 1 and message in r.stderr, (text, r.stderr)
    r = run_cli(["forward", "socket://127.0.0.1:9", "--to", "127.0.0.1:5000",
                 "--allow-commands", "--key", str(tmp_path / "missing")])
    assert r.returncode == 1 and "does not exist" in r.stderr


def test_no_board_is_a_clear_error() -> None:
    port = free_udp_port()
    r = run_cli(["forward", f"socket://127.0.0.1:{port}", "--to", "127.0.0.1:5000",
                 "--duration", "1"])
    assert r.returncode == 1 and "rotorlink: error:" in r.stderr
    assert "Traceback" not in r.stderr


def test_rate_limit_catches_up_after_a_starved_read() -> None:
    """100 Hz limits: a steady 1 kHz stream, the same stream read in 50 ms
    bursts (a starved host), and a burst after a long pause (no banked credit)."""
    from rotorlink.forward.dest import RateLimiter

    r = RateLimiter(100)
    assert sum(r.allow(t * 1_000_000) for t in range(3000)) == 300
    r = RateLimiter(100)
    passed = sum(r.allow(b * 50_000_000 + k * 1000) for b in range(60) for k in range(50))
    assert 290 <= passed <= 100 * (3 + BURST_S) + 1
    r = RateLimiter(100)
    assert r.allow(0)
    after = sum(r.allow(10_000_000_000 + k * 1000) for k in range(1000))
    assert after == round(100 * BURST_S) + 1
    off = RateLimiter(0)
    assert not any(off.allow(t * 1_000_000) for t in range(100))

"""The Board on a busy host (issue 12): a reader that reads late still gets
its ACK (no deadline runs while bytes wait unread), a truly silent link
still fails; the handshake discards a backlog; socket:// sets TCP_NODELAY
and names a busy endpoint; a board reset mid-session is reported with its
cause (watchdog, brown-out on the real emulator)."""

from __future__ import annotations

import os
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
import rotorlink
from conftest import CLI
from peer import PtyPeer
from rotorlink.errors import BoardReset, CommandTimeout, PortBusy
from rotorlink.rx import RxBatch
from rotorlink.transport import open_transport


class _LateReader:
    """Makes the Board's reader sleep `delay` s before each of its next
    `count` reads, or inside its batch callbacks: a host starved of CPU."""

    def __init__(self, board: rotorlink.Board, delay: float) -> None:
        self.delay = delay
        self.count = 0
        self.slept = 0.0
        self.sleeping = threading.Event()
        t = board.transport
        orig = t._read_chunk

        def late() -> bytes:
            if self.count > 0:
                self.count -= 1
                self.sleeping.set()
                time.sleep(self.delay)
                self.slept += self.delay
            return orig()

        t._read_chunk = late  # type: ignore[method-assign]


def test_ack_arrives_while_the_reader_reads_late() -> None:
    with PtyPeer() as peer, rotorlink.connect(peer.path, timeout=0.2) as board:
        late = _LateReader(board, 0.6)  # three times the command timeout
        late.count = 3
        assert late.sleeping.wait(5.0)  # the reader sleeps now, before its next read
        t0 = time.monotonic()
        board.configure_failsafe(100, 300)  # ACK waits in the pty while the reader sleeps
        took = time.monotonic() - t0
        assert took >= 0.3  # the reply waited unread past the 0.2 s timeout
        names = [m.name for m in peer.received]
        assert "CONFIG_FAILSAFE" in names


def test_ack_arrives_while_a_tap_holds_the_reader() -> None:
    with PtyPeer() as peer, rotorlink.connect(peer.path, timeout=0.2) as board:
        slow = {"n": 0}

        def tap(batch: RxBatch) -> None:
            if slow["n"] < 2 and batch.messages:
                slow["n"] += 1
                time.sleep(0.5)  # the reader works through a read: no time passes

        board.add_batch_tap(tap)
        peer.send("RANGE", t_us=1, distance=1, quality=1, status=0)
        board.configure_failsafe(100, 300)
        assert slow["n"] >= 1


def test_a_silent_link_still_times_out_with_the_clear_error() -> None:
    with PtyPeer(ignore=frozenset({"CONFIG_FAILSAFE"})) as peer, \
            rotorlink.connect(peer.path, timeout=0.3) as board:
        with pytest.raises(CommandTimeout, match=r"CONFIG_FAILSAFE \(seq \d+\) got no ACK or "
                           r"NACK within 300 ms"):
            board.configure_failsafe(100, 300)
        assert board.transport.in_waiting() == 0


def test_handshake_discards_the_backlog_on_the_line() -> None:
    with PtyPeer() as peer:
        board = rotorlink.Board(open_transport(peer.path), timeout=0.5, handshake=False)
        try:
            late = _LateReader(board, 0.5)
            late.count = 1
            assert late.sleeping.wait(5.0)
            # the line fills while the host does not read, as a board
            # streaming into a busy host's port does; the peer then only answers
            os.set_blocking(peer.master, False)
            frame = peer.encoder.encode("IMU", t_us=5, accel=[1, 2, 3], gyro=[4, 5, 6], temp=7)
            queued = 0
            try:
                while queued < 1 << 20:
                    queued += os.write(peer.master, frame)
            except BlockingIOError:
                pass
            os.set_blocking(peer.master, True)
            for _ in range(500):  # the pty hands bytes to the reader side asynchronously
                if board.transport.in_waiting() >= 100 * len(frame):
                    break
                time.sleep(0.01)
            assert board.transport.in_waiting() >= 100 * len(frame), queued  # the backlog
            info = board.handshake()
            assert info.firmware == "1.2.3"
            # nothing of what was queued before HELLO_REQ was taken for telemetry
            assert board.counters.by_message.get("IMU", 0) == 0
            assert board.counters.by_message["HELLO"] == 1
        finally:
            board.close()


# ------------------------------------------------------------------- TCP


@pytest.fixture
def tcp_server() -> Iterator[tuple[socket.socket, list[socket.socket]]]:
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    conns: list[socket.socket] = []
    yield srv, conns
    for c in conns:
        c.close()
    srv.close()


def test_socket_links_set_tcp_nodelay(tcp_server: Any) -> None:
    srv, conns = tcp_server
    port = srv.getsockname()[1]
    accepted = threading.Thread(target=lambda: conns.append(srv.accept()[0]))
    accepted.start()
    t = open_transport(f"socket://127.0.0.1:{port}")
    try:
        accepted.join()
        sock = t._sock  # type: ignore[attr-defined]
        assert sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY) == 1
        conns[0].sendall(b"\x01\x02\x00")
        deadline = time.monotonic() + 120  # a hang guard, not a deadline
        while t.in_waiting() < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert t.in_waiting() == 3
        assert t.read() == b"\x01\x02\x00"
    finally:
        t.close()


def test_a_busy_tcp_endpoint_is_reported_as_in_use(still: Any) -> None:
    first = rotorlink.connect(still.url)
    try:
        with pytest.raises(PortBusy, match="is in use: it accepted the connection and closed "
                                           "it at once"):
            rotorlink.connect(still.url)
        first.configure_failsafe(100, 300)  # the first client is untouched
    finally:
        first.close()


def test_a_lost_command_times_out_while_telemetry_streams(still: Any) -> None:
    """A command that never reaches the board (its frame is lost on the way) on a link
    that keeps delivering telemetry: the link never goes quiet, yet the command times
    out (within its busy-link bound) instead of waiting for ever."""
    from rotorlink.board import BUSY_LINK_FACTOR, BUSY_LINK_MIN_S

    with rotorlink.connect(still.url) as board:
        board.configure_stream("IMU", 1000)
        real_write = board.transport.write
        lost: list[bytes] = []
        board.transport.write = lost.append  # type: ignore[method-assign]
        t0 = time.monotonic()
        try:
            with pytest.raises(CommandTimeout, match="CONFIG_FAILSAFE"):
                board.command("CONFIG_FAILSAFE", timeout=0.5, hold_ms=100, failsafe_ms=300)
        finally:
            board.transport.write = real_write  # type: ignore[method-assign]
        waited = time.monotonic() - t0
        assert lost, "the command's frame was written (and lost)"
        assert waited < 0.5 + max(BUSY_LINK_FACTOR * 0.5, BUSY_LINK_MIN_S) + 5.0
        assert board.counters.frames_ok > 0  # telemetry flowed meanwhile
        board.configure_failsafe(100, 300)  # the session is fine


# ------------------------------------------------------------------ resets


def _wait_reset(board: rotorlink.Board, limit_s: float = 30.0) -> BoardReset:
    end = time.monotonic() + limit_s  # a bound for a broken build, not a timing
    while time.monotonic() < end:
        try:
            board.check()
        except BoardReset as exc:
            return exc
        time.sleep(0.02)
    raise AssertionError("no BoardReset")


@pytest.mark.parametrize(("fault", "cause"), [("brownout", "BROWNOUT"),
                                              ("loop_hang", "WATCHDOG")])
def test_a_reset_mid_session_raises_board_reset_with_its_cause(fault: str, cause: str) -> None:
    from rotorlink import sim

    with sim.launch(rig="still", seed=31, speed="real") as emu, \
            rotorlink.connect(emu.url) as board:
        board.configure_failsafe(100, 300)
        if fault == "loop_hang":  # the watchdog must be armed first (STATUS flags bit3)
            sub = board.subscribe("STATUS")
            while (s := sub.get(timeout=5.0)) is not None and not s.msg.flags & 8:
                pass
            sub.close()
        emu.fault(fault)
        err = _wait_reset(board)
        assert err.cause == cause and err.cause_code == {"BROWNOUT": 3, "WATCHDOG": 1}[cause]
        assert not err.reopened and "reset mid-session" in str(err)
        assert board.counters.board_resets == 1
        with pytest.raises(BoardReset):
            board.set_outputs({0: 1500})  # nothing more goes into a closed session
        with pytest.raises(BoardReset):
            board.configure_failsafe(100, 300)
        assert emu.truth()["boots"] == 2


def test_reopen_on_reset_opens_a_new_session_once() -> None:
    from rotorlink import sim

    with sim.launch(rig="still", seed=32, speed="real") as emu, \
            rotorlink.connect(emu.url, reopen_on_reset=True) as board:
        board.configure_failsafe(100, 300)
        emu.fault("brownout")
        err = _wait_reset(board)
        assert err.reopened and err.cause == "BROWNOUT"
        board.check()  # raised once; the new session works
        board.configure_failsafe(100, 300)
        assert board.info.reset_cause == "BROWNOUT"
        assert board.counters.board_resets == 1


def test_a_requested_reboot_is_no_board_reset() -> None:
    from rotorlink import sim

    with sim.launch(rig="still", seed=33, speed="real") as emu, \
            rotorlink.connect(emu.url) as board:
        board.reboot("NORMAL")
        emu.wait_board_time(emu.board_time() + 300_000)
        board.check()  # our own REBOOT: the session ended, nothing to report
        assert board.counters.board_resets == 0


def test_monitor_shows_a_reset_as_an_alert_and_goes_on() -> None:
    import io

    from rich.console import Console
    from rotorlink import sim
    from rotorlink.monitor import monitor

    with sim.launch(rig="still", seed=34, speed="real") as emu, \
            rotorlink.connect(emu.url) as board:
        emu.fault("brownout")
        for _ in range(1500):  # until the reader saw it (a bound for a broken build)
            if board.counters.board_resets:
                break
            time.sleep(0.02)
        out = io.StringIO()
        stats = monitor(board, duration=1.0, console=Console(file=out, width=200), live=False)
        text = out.getvalue()
        assert "ALERT" in text and "reset cause BROWNOUT" in text
        assert len(stats.alerts) == 1
        assert "STATUS" in stats.streams  # it went on showing the board
        board.configure_failsafe(100, 300)  # in the new session


def _log_hellos(path: Any) -> list[tuple[int, int, int]]:
    """(offset, session_open, reset_cause) of every HELLO recorded in the log, in order.
    A brown-out stops the board's UART mid-frame; the firmware starts with a lone
    0x00 (board/core/link.c link_init), so its boot HELLO decodes on its own and
    the cut fragment before it is one rejected frame."""
    from rotorlink.protocol.batch import decode_log

    cap = decode_log(path)
    return sorted((int(h["offset"]), int(h["session_open"]), int(h["reset_cause"]))
                  for h in cap["HELLO"])


def test_log_records_a_reset_as_an_event_and_goes_on(tmp_path: Any) -> None:
    """`rotorlink log` through a brown-out: the log holds the session's HELLO, the
    board's boot HELLO, then the HELLO of the session the log opened anew, in that
    order, and the reset is reported as one event."""
    import signal

    from rotorlink import sim

    path = tmp_path / "reset.rlog"
    with sim.launch(rig="still", seed=35, speed="real") as emu:
        proc = subprocess.Popen([*CLI, "log", emu.url, "-o", str(path)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        err_lines: list[str] = []

        def read_stderr() -> None:
            assert proc.stderr is not None
            for line in proc.stderr:
                err_lines.append(line)

        stderr_reader = threading.Thread(target=read_stderr, daemon=True)
        stderr_reader.start()
        # until the session is open in the log (its HELLO is recorded): a reset from
        # then on is one of this session, which the log must report and go on after.
        # (A reset before it only means the session opens on the rebooted board.)
        for _ in range(6000):  # a bound for a broken build, not a timing
            if path.exists() and path.stat().st_size > 32 \
                    and any(h[1] == 1 for h in _log_hellos(path)):
                break
            assert proc.poll() is None, "".join(err_lines)
            time.sleep(0.02)
        emu.fault("brownout")
        # until the tool reports the reset: it says so once the new session is open
        # (a Ctrl-C before that would stop it inside the reopening handshake)
        for _ in range(6000):  # a bound for a broken build, not a timing
            if any(line.startswith("event: ") for line in err_lines):
                break
            assert proc.poll() is None, "".join(err_lines)
            time.sleep(0.02)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)  # its stdout is the one summary line: no pipe fills up
        assert proc.stdout is not None
        out = proc.stdout.read()
        proc.stdout.close()
        stderr_reader.join(timeout=60)
        assert proc.stderr is not None
        proc.stderr.close()
        err = "".join(err_lines)
    assert proc.returncode == 130, err
    assert "event: the board on" in err and "reset cause BROWNOUT" in err
    assert "1 board reset(s)" in out and "stopped by Ctrl-C" in out
    hellos = [(session_open, cause) for _, session_open, cause in _log_hellos(path)]
    # a HELLO_REQ the handshake sent again (its answer was late) is answered again
    seen = [h for i, h in enumerate(hellos) if not (h[0] == 1 and i and hellos[i - 1] == h)]
    # the session's HELLO (power-on), the boot HELLO (no session, BROWNOUT), the new
    # session's HELLO (BROWNOUT), in this order and nothing else
    assert seen == [(1, 0), (0, 3), (1, 3)], hellos


def test_a_waiting_get_sees_the_reset_and_goes_on_in_the_new_session() -> None:
    from rotorlink import sim

    with sim.launch(rig="still", seed=36, speed="real") as emu, \
            rotorlink.connect(emu.url, reopen_on_reset=True) as board:
        sub = board.subscribe(["HELLO", "STATUS"], maxlen=100_000)
        sub.drain()
        emu.fault("brownout")
        seen: list[BoardReset] = []
        for _ in range(3000):  # a bound for a broken build, not a timing
            try:
                s = sub.get(timeout=0.05)
            except BoardReset as exc:  # raised once, after the new session opened
                seen.append(exc)
                continue
            if seen and s is not None and s.name == "STATUS" and s.msg.flags & 2:
                break  # a STATUS of the new session reached the waiting reader
        assert len(seen) == 1 and seen[0].reopened
        board.configure_failsafe(100, 300)


def test_a_reset_while_the_handshake_finishes_is_reported_and_reopened(tmp_path: Any) -> None:
    """The board resets after its HELLO opened the session and before handshake()
    returned (during the handshake's TIMESYNC rounds): the reset belongs to the new
    session and must be reported, not lost in the handshake. Made certain, not likely:
    a batch tap injects the brown-out in the reader thread on the batch that holds
    the session's HELLO, so the reader reads nothing more (no TIMESYNC answer, no boot
    HELLO) until the fault is in, and handshake() cannot finish before the board's
    boot HELLO is read: it precedes every answer to a TIMESYNC_REQ sent after the
    fault."""
    from rotorlink import sim
    from rotorlink.protocol.batch import decode_log

    path = tmp_path / "handshake-reset.rlog"
    with sim.launch(rig="still", seed=37, speed="real") as emu:
        board = rotorlink.Board(open_transport(emu.url), handshake=False, reopen_on_reset=True)
        with board, rotorlink.record(board, path):
            fired: list[int] = []

            def brownout_on_open(batch: RxBatch) -> None:
                if not fired and any(m.name == "HELLO" and m.field("session_open")
                                     for m in batch.messages):
                    fired.append(emu.fault("brownout")["board_time_us"])

            remove = board.add_batch_tap(brownout_on_open)
            info = board.handshake()
            remove()
            assert fired and info.reset_cause != "BROWNOUT"  # the session opened before it
            at_return: BoardReset | None = None
            try:
                board.check()  # the first look after the handshake
            except BoardReset as exc:
                at_return = exc
            reset = at_return or _wait_reset(board)
            assert reset.reopened and reset.cause == "BROWNOUT"
            board.check()  # raised once; the new session works
            board.configure_failsafe(100, 300)
            assert board.info.reset_cause == "BROWNOUT"
            assert board.counters.board_resets == 1
    cap = decode_log(path)
    if any(h["session_open"] == 0 for h in cap["HELLO"]):
        # the boot HELLO reached the host whole: the reader judged it as part of the
        # session it had opened, so the reset was known when handshake() returned
        assert at_return is not None and "the HELLO it sends at boot" in str(at_return)
    # else the reset cut a frame and the boot HELLO went with it (the firmware sends
    # no delimiter before it; see _log_hellos): only STATUS can tell the host, later
    hellos = [(session_open, cause) for _, session_open, cause in _log_hellos(path)]
    # the session's HELLO, the boot HELLO, the reopened session's HELLO, in order
    seen = [h for i, h in enumerate(hellos) if not (h[0] == 1 and i and hellos[i - 1] == h)]
    assert seen == [(1, 0), (0, 3), (1, 3)], hellos


def test_a_new_session_fits_the_clock_on_its_own_rounds() -> None:
    """A real board's clock starts again at a reset (the emulator's does not: it keeps
    board time across resets, so a scripted peer shows it). The new session's clock
    must come from its own TIMESYNC rounds: rounds of the clock before mixed in bend
    the fit by as much as the clock jumped."""
    with PtyPeer() as peer, rotorlink.connect(peer.path) as board:
        board.timesync(16)  # many rounds of the first clock
        peer._t0 += 1000 * 10**9  # the board's clock now reads 1000 s less: it restarted
        board.handshake()  # the session the host opens after the reset
        t0 = time.time_ns()
        b = peer.board_us()
        t1 = time.time_ns()
        c = board.clock
        # the board read its clock between t0 and t1: the fit must say so, within its
        # own uncertainty (a causal bound, not a timing)
        assert t0 - c.uncertainty_ns <= c.to_host_ns(b) <= t1 + c.uncertainty_ns, (
            (c.to_host_ns(b) - t0) / 1e6, c)
        # and a board second is a host second (the peer's clock runs at rate 1.0; a
        # fit across the jump makes it anything: -1e6 ppm was seen, every board time
        # mapped to one host instant)
        assert abs(c.skew_ppm) < 1000, c
        assert abs(c.to_host_ns(b + 1_000_000) - c.to_host_ns(b) - 10**9) < 10**6, c

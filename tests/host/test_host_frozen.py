"""The Board on a machine that stops giving the host process the CPU.

The defect: the Board's deadlines counted wall time in which the host
process itself did not run. A machine that takes the CPU from both the
board's emulator and the host (stolen vCPUs, a starved machine) and gives
it back to the host first leaves nothing unread when the host looks again,
since the board did not run either: a command's wait counted the whole gap
and raised CommandTimeout, and the reader's watchdog counted it and raised
BoardLost ("nothing valid received ... for 2.1 s"), though nothing was lost.

Here the starvation is made with SIGSTOP, so every run sees it: the process
holding the Board is a subprocess (HOST below) running the real emulator
(`sim.launch`); the test stops the emulator, then the host, for longer than
the timeout, and continues the host 50 ms before the emulator (the case
that failed). And a peer that really is silent still times out with the
same errors, frozen host or not. Before the fix the two frozen-emulator
tests failed every time they were run (see the commit message).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

HERE = Path(__file__).parent

LEAD_S = 0.1
"""Wall seconds the host runs on after the board stopped, before it is stopped too."""
FREEZE_S = 2.0
"""Wall seconds the host is stopped: longer than every timeout below."""
HOST_FIRST_S = 0.05
"""Wall seconds the host runs again before the emulator does."""
CMD_TIMEOUT_S = 1.5
"""A command's timeout (link time) in the host script."""
LINK_TIMEOUT_S = 1.0
"""The Board's link watchdog (link time) in the idle cases."""

HOST = r"""
import sys, threading, time
sys.path.insert(0, sys.argv[2])
import rotorlink
from rotorlink.errors import RotorlinkError

mode, cmd_timeout, link_timeout = sys.argv[1], float(sys.argv[3]), float(sys.argv[4])
command = mode.endswith("command")


def say(*words):
    print(*words, flush=True)


def outcome(fn):
    try:
        fn()
    except RotorlinkError as exc:
        return f"{type(exc).__name__}: {exc}"
    return "ok"


def watch(board):
    # the reader's watchdog decides: check until it has (bounded by the test's timeout)
    while True:
        board.check()
        time.sleep(0.01)


def session(board, board_pid, silence):
    say("ready", board_pid)
    sys.stdin.readline()  # the board is stopped (or silent) from here on
    silence()
    if command:
        got = []
        before = board.transport.bytes_out
        t = threading.Thread(
            target=lambda: got.append(outcome(lambda: board.disarm(timeout=cmd_timeout))))
        t.start()
        while board.transport.bytes_out == before and t.is_alive():
            time.sleep(0.001)
        say("waiting")  # the DISARM is out: its wait has begun
        t.join()
        return got[0]
    say("idle")
    sys.stdin.readline()  # both run again
    if mode == "emu-idle":
        # a round trip through the board that ran again, then the watchdog's verdict
        return outcome(lambda: (board.timesync(rounds=2), board.check()))
    return outcome(lambda: watch(board))


sync = 1000.0 if command else (0.2 if mode == "emu-idle" else 0.1)
kw = dict(timeout=1.0, link_timeout=60.0 if command else link_timeout, sync_interval=sync)
if mode.startswith("emu"):
    from rotorlink import sim
    with sim.launch(rig="still", seed=7, speed="real") as emu:
        with rotorlink.connect(emu.url, **kw) as board:
            res = session(board, emu.pid, lambda: None)
        say("loop_gap_max_s", emu.stats()["loop_gap_max_s"])
else:
    from peer import PtyPeer
    with PtyPeer() as peer:
        board = rotorlink.connect(peer.path, **kw)
        res = session(board, 0, lambda: setattr(peer, "answer", False))
        board.close(disarm=False)
say("result", res)
"""


def drive(mode: str) -> dict[str, str]:
    """Runs HOST in `mode`, stops its board (the emulator, or a peer that goes
    silent) and then the host process for FREEZE_S, continues both (the host
    first); returns what the host printed, by first word."""
    proc = subprocess.Popen(
        [sys.executable, "-c", HOST, mode, str(HERE), str(CMD_TIMEOUT_S), str(LINK_TIMEOUT_S)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert proc.stdin is not None and proc.stdout is not None
    lines: dict[str, str] = {}

    def expect(word: str) -> None:
        line = proc.stdout.readline() if proc.stdout else ""
        head, _, rest = line.strip().partition(" ")
        assert head == word, f"host said {line!r}, not {word!r}"
        lines[head] = rest

    try:
        expect("ready")
        emu = int(lines["ready"])
        if emu:
            os.kill(emu, signal.SIGSTOP)
        try:
            proc.stdin.write("go\n")
            proc.stdin.flush()
            expect("waiting" if mode.endswith("command") else "idle")
            time.sleep(LEAD_S)
            os.kill(proc.pid, signal.SIGSTOP)
            try:
                time.sleep(FREEZE_S)
            finally:  # never leave a process stopped
                os.kill(proc.pid, signal.SIGCONT)
            time.sleep(HOST_FIRST_S)
        finally:
            if emu:
                os.kill(emu, signal.SIGCONT)
        if not mode.endswith("command"):
            proc.stdin.write("go\n")
            proc.stdin.flush()
        out, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    for line in out.splitlines():
        head, _, rest = line.strip().partition(" ")
        lines[head] = rest
    assert proc.returncode == 0, out
    return lines


def test_a_frozen_machine_does_not_time_out_a_command() -> None:
    out = drive("emu-command")
    assert out["result"] == "ok", out
    # the emulator really stopped through the host's freeze (one long loop turn)
    assert float(out["loop_gap_max_s"]) >= FREEZE_S, out


def test_a_frozen_machine_does_not_lose_an_idle_board() -> None:
    out = drive("emu-idle")
    assert out["result"] == "ok", out
    assert float(out["loop_gap_max_s"]) >= FREEZE_S, out


def test_a_silent_peer_still_times_out_a_command_across_a_freeze() -> None:
    out = drive("peer-command")
    assert out["result"].startswith("CommandTimeout: DISARM (seq "), out
    assert out["result"].endswith(f"got no ACK or NACK within {CMD_TIMEOUT_S * 1000:.0f} ms"), out


def test_a_silent_peer_is_still_lost_across_a_freeze() -> None:
    out = drive("peer-idle")
    res = out["result"]
    assert res.startswith("BoardLost: board lost: nothing valid received on "), out
    # the link time it reports: the watchdog's, not the wall time with the freeze in it
    link_s = float(res.split(" for ")[1].split(" s of link time")[0])
    wall_s = float(res.split(" s of link time (")[1].split(" s of wall time")[0])
    assert LINK_TIMEOUT_S <= link_s <= LINK_TIMEOUT_S + 0.2, res
    assert wall_s >= link_s, res


@pytest.mark.parametrize("timeout", [0.2, 0.5])
def test_a_silent_peer_times_out_a_command_in_process(timeout: float) -> None:
    import rotorlink
    from peer import PtyPeer
    from rotorlink.errors import CommandTimeout

    with PtyPeer() as peer, rotorlink.connect(peer.path, timeout=1.0, link_timeout=60.0) as board:
        peer.answer = False
        with pytest.raises(CommandTimeout, match=rf"ARM \(seq \d+\) got no ACK or NACK within "
                                                 rf"{timeout * 1000:.0f} ms"):
            board.arm(timeout=timeout)
        assert board.connected  # a timeout, not a lost board

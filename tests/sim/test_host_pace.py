"""Host-paced time (the default): board time never runs more than the lead
(20 ms) past the oldest byte a link client has not read, so a host starved
of CPU sees a slower board, never a failsafe it did not cause. Strict-wall
mode (`--strict-wall`) keeps the wall clock whatever the host does. Also:
the pty and TCP unread counts the pacing rests on, a board reset that drops
what waits for the host, and flow control on the host's bytes."""

from __future__ import annotations

import contextlib
import json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from rotorlink import sim
from rotorlink.protocol import Encoder
from rotorlink.sim.link import PtyLink, TcpLink
from simlink import REBOOT_MAGIC, Link

LEAD_US = 20_000
CLIENT = Path(__file__).with_name("starved_client.py")


# ---------------------------------------------------------------- the unread counts

def _write_and_maybe_read(rng: random.Random, link: PtyLink | TcpLink, most: int,
                          p_read: float, read: Callable[[int], bytes],
                          read_most: int) -> tuple[int, int]:
    """The board writes 1..`most` bytes; with probability `p_read` the client
    then asks for 1..`read_most` (and gets what has arrived, maybe nothing):
    (bytes written, bytes read). Both unread-count tests draw in this order."""
    n = rng.randint(1, most)
    link.write(bytes(n))
    got = 0
    if rng.random() < p_read:
        with contextlib.suppress(BlockingIOError):
            got = len(read(rng.randint(1, read_most)))
    return n, got


def test_the_pty_unread_count_never_misses_a_byte_and_clears_when_all_is_read() -> None:
    link = PtyLink()
    fd = os.open(link.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    rng = random.Random(1)
    written = read = 0
    confirmed = 0
    try:
        for _ in range(3000):
            w, r = _write_and_maybe_read(rng, link, 3000, 0.6, lambda k: os.read(fd, k), 5000)
            written += w
            read += r
            link.flush()
            # never counts an unread byte as read (a reader that pauses 0.5 s with no
            # other process holding the pty counts as gone: what it misses is dropped)
            assert link.unread() + link.flushed >= written - read
            if link.unread() + link.flushed == written - read:
                confirmed += 1
        while written - link.flushed > read:  # read everything: the count must come down to 0
            with contextlib.suppress(BlockingIOError):
                read += len(os.read(fd, 65536))
            link.flush()
        link.flush()
        assert link.unread() == 0
    finally:
        os.close(fd)
        link.close()
    assert confirmed > 300  # exact whenever the client has finished a batch


def test_the_tcp_unread_count_is_exact_for_a_loopback_client() -> None:
    link = TcpLink("127.0.0.1", 0)
    cli = socket.create_connection(("127.0.0.1", link.port))
    cli.setblocking(False)
    try:
        while not link.accept():
            time.sleep(0.001)
        rng = random.Random(2)
        written = read = 0
        for _ in range(2000):
            w, r = _write_and_maybe_read(rng, link, 4000, 0.5, cli.recv, 6000)
            written += w
            read += r
            link.refresh(force=True)
            if not link.pending:
                assert link.unread() == written - read
            assert link.unread() >= written - read
        assert link.exact
    finally:
        cli.close()
        link.close()


# ---------------------------------------------------------------- a starved host

def _starve(emu: sim.EmulatorProcess, url: str, pause_s: float = 2.0) -> tuple[dict, int]:
    """Runs the client, stops it for pause_s, lets it finish; returns its
    report and the board time that passed while it was stopped."""
    p = subprocess.Popen([sys.executable, str(CLIENT), url], stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout is not None and p.stdin is not None
        line = p.stdout.readline()
        assert line.strip() == "armed", line
        emu.wait_board_time(emu.board_time() + 300_000)  # streaming for a while
        p.send_signal(signal.SIGSTOP)
        t_a = emu.board_time()
        time.sleep(pause_s)
        t_b = emu.board_time()
        p.send_signal(signal.SIGCONT)
        emu.wait_board_time(t_b + 300_000)  # and streaming again
        p.stdin.write("stop\n")
        p.stdin.flush()
        report = json.loads(p.stdout.readline())
        p.wait(timeout=30)
    finally:
        if p.poll() is None:
            p.send_signal(signal.SIGCONT)
            p.kill()
            p.wait()
    return report, t_b - t_a


@pytest.mark.parametrize("speed", ["real", "max"])
@pytest.mark.parametrize("endpoint", ["tcp", "pty"])
def test_a_starved_host_sees_a_slower_board_never_a_failsafe(speed: str, endpoint: str) -> None:
    # frame pacing off: only host pacing holds the board
    with sim.launch(rig="still", seed=3, speed=speed, extra_args=("--pace-lead-ms", "0")) as emu:
        url = emu.url if endpoint == "tcp" else emu.pty
        assert url is not None
        report, paused_us = _starve(emu, url)
        st = emu.stats()
        truth = emu.truth()
    assert report["arm_state"] == 1 and report["failsafe_events"] == 0, report
    assert report["decode_errors"] == 0
    assert truth["mode"] == "firmware" and truth["boots"] == 1
    assert paused_us <= LEAD_US, paused_us  # 2 s of a stopped host: at most the lead
    assert st["host_paced"] == 1 and st["host_stalls"] > 0
    assert 0 < st["host_lead_max_us"] <= LEAD_US
    assert st["host_stall_s"] >= 1.5  # the board waited out the stopped host


def test_strict_wall_runs_free_past_a_starved_host() -> None:
    with sim.launch(rig="still", seed=3, speed="real", strict_wall=True,
                    extra_args=("--pace-lead-ms", "0")) as emu:
        assert emu.info["time"] == "wall"
        report, paused_us = _starve(emu, emu.url)
        st = emu.stats()
    assert paused_us > 10 * LEAD_US  # the wall clock went on
    assert report["failsafe_events"] >= 1 and report["arm_state"] == 0  # as a real board would
    assert st["host_paced"] == 0 and st["host_stalls"] == 0


# ---------------------------------------------------------------- resets

STM32FLASH = shutil.which("stm32flash")


@pytest.mark.skipif(STM32FLASH is None, reason="stm32flash not installed")
@pytest.mark.parametrize("strict_wall", [True, False])
def test_a_reboot_to_the_bootloader_drops_the_queued_telemetry(strict_wall: bool) -> None:
    """The pty holds telemetry the host has not read when REBOOT arrives;
    the ROM's first answer to stm32flash's 0x7F must be 0x79 (stm32flash
    reads one byte in answer)."""
    with sim.launch(rig="stand", seed=4, speed="real", strict_wall=strict_wall) as emu:
        assert emu.pty is not None
        ln = Link(emu.pty)
        try:
            ln.hello()
            if strict_wall:
                time.sleep(1.5)  # a host that reads nothing: telemetry piles up
            queued = emu.stats()["pty_unread"]
            ln.send("REBOOT", mode=1, magic=REBOOT_MAGIC)  # BOOTLOADER
            t = emu.board_time()
            while emu.truth()["mode"] != "bootloader":
                emu.wait_board_time(t + 1000)
                t = emu.board_time()
        finally:
            ln.close()
        st = emu.stats()
        res = subprocess.run([STM32FLASH, "-b", "115200", "-m", "8n1", emu.pty],
                             capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "Device ID" in res.stdout and "0x0413" in res.stdout, res.stdout
    assert st["bootloader_entries"] == 1
    if strict_wall:  # what piled up was dropped, not replayed (but the last 20 ms: 1.8 kB)
        assert st["reset_dropped"] >= queued - 4096, (queued, st)


def test_a_brownout_ends_what_the_board_was_sending() -> None:
    """Strict wall, a pty reader that read nothing for 1.5 s (tens of kB
    waiting): after a brown-out the reader's next frames are the rebooted
    board's, not the backlog: what it sent in the 20 ms before the reset,
    then the new boot. (The frame the reader was inside when the backlog was
    cut is lost with the first new one, as on a real line.)"""
    with sim.launch(rig="stand", seed=6, speed="real", strict_wall=True) as emu:
        assert emu.pty is not None
        ln = Link(emu.pty)
        try:
            ln.hello()
            time.sleep(1.5)  # the backlog piles up
            queued = emu.stats()["pty_unread"]
            emu.fault("brownout")
            t = emu.board_time()
            while emu.truth()["boots"] < 2:
                emu.wait_board_time(t + 1000)
                t = emu.board_time()
            first = []
            t = emu.board_time()
            while not any(m.name == "STATUS" and m.reset_cause != 0 for m in first):
                first += ln.poll()
                assert emu.board_time() < t + 2_000_000, [m.name for m in first[:50]]
            st = emu.stats()
        finally:
            ln.close()
    # the rebooted board's first STATUS comes after at most the last 20 ms sent
    # before the reset (about 60 frames), not after the backlog (over 1000)
    at = next(i for i, m in enumerate(first) if m.name == "STATUS" and m.reset_cause != 0)
    assert at < 150, [m.name for m in first[:at]]
    assert queued > 4096 and st["reset_dropped"] >= queued - 4096, (queued, st["reset_dropped"])


# ---------------------------------------------------------------- flow control

@pytest.mark.parametrize("endpoint", ["tcp", "pty"])
def test_100k_host_bytes_at_once_lose_nothing(endpoint: str) -> None:
    """100,000 bytes of valid frames in one write, then a command: its ACK
    comes, and the board's link queue dropped nothing (the emulator stopped
    reading while the queue was full, as a UART with flow control)."""
    enc = Encoder()
    # SET_OUTPUTS with mask 0: valid frames that set nothing and get no reply
    blob = b"".join(enc.encode("SET_OUTPUTS", mask=0, pulse_us=(1500,) * 8) for _ in range(4000))
    assert len(blob) >= 100_000
    # real time: the board takes 1.1 s to read 100 kB at 921600 baud, so its
    # queue fills whatever the machine's speed
    with sim.launch(rig="still", seed=5, speed="real") as emu:
        url = emu.url if endpoint == "tcp" else emu.pty
        assert url is not None
        ln = Link(url)
        try:
            ln.hello()
            before = emu.stats()
            got: list[int] = []
            reader = threading.Thread(target=lambda: got.append(len(ln.messages(0.0))))
            reader.start()
            ln.port.timeout = None
            ln.port.write(blob)  # blocks while the emulator holds back
            reader.join()
            ack = ln.command("CONFIG_IMU", odr_hz=1000, timeout=60)
            st = emu.stats()
        finally:
            ln.close()
    assert ack.name == "ACK", ack
    assert st["link_queue_dropped"] == before["link_queue_dropped"] == 0
    assert st["link_bytes_in"] - before["link_bytes_in"] >= len(blob)
    assert st["link_rx_held"] > before["link_rx_held"]

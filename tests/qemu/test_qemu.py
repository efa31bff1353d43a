"""The real ARM image on QEMU (netduinoplus2, an STM32F405RG).

Boots build/fw/rotorlink.elf (building it with make if missing), talks to its
USART1 over a TCP socket with rotorlink.protocol, and checks what QEMU can
show (../shared/FACTS.md): boot with the clock set-up giving up gracefully,
SysTick time, the interrupt-driven USART, the handshake, ACK/NACK for
commands, STATUS reporting the absent sensors honestly, and ARM refused for
lack of a healthy IMU. A second image, build/fw/selftest.elf, checks the port
alone: every byte value through the USART rings and the SysTick time base.

QEMU is terminated in every case (fixture finaliser), and every serial port
QEMU offers is either read by the test or sent to `null`, so QEMU never
blocks on output nobody reads.
"""

from __future__ import annotations

import contextlib
import itertools
import shutil
import socket
import subprocess
import time
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from cobs import cobs
from rotorlink.protocol import (
    CATALOGUE_HASH,
    ENUMS,
    PROTOCOL_VERSION,
    DecodeError,
    Encoder,
    StreamDecoder,
)
from rotorlink.protocol.message import Message

# it also runs `make` on the shared build/: the worker that runs every such test
pytestmark = [pytest.mark.qemu, pytest.mark.xdist_group("make")]

ROOT = Path(__file__).resolve().parents[2]
FW_ELF = ROOT / "build" / "fw" / "rotorlink.elf"
SELFTEST_ELF = ROOT / "build" / "fw" / "selftest.elf"
QEMU = "qemu-system-arm"
SERIAL_SLOTS = 6  # USART1, USART2, USART3, UART4, UART5, USART6 (FACTS.md)

ARM_MAGIC = 0x214D5241
NACK = ENUMS["nack_error"]
REFUSE = ENUMS["refuse_reason"]
SENSOR = ENUMS["sensor_bit"]
IMAGE_STATE = ENUMS["image_state"]


def _ensure_built(target: str, elf: Path) -> None:
    if elf.is_file():
        return
    proc = subprocess.run(["make", "-C", str(ROOT), "--no-print-directory", target],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, \
        f"make {target} failed:\n{proc.stdout[-2000:]}{proc.stderr[-2000:]}"
    assert elf.is_file(), f"make {target} succeeded but {elf} is missing"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Qemu:
    """One QEMU run; `tcp_slots` serial slots become TCP servers the test reads."""

    def __init__(self, elf: Path, tcp_slots: int) -> None:
        self.ports = [_free_port() for _ in range(tcp_slots)]
        cmd = [QEMU, "-M", "netduinoplus2", "-nographic", "-monitor", "none",
               "-kernel", str(elf)]
        for i in range(SERIAL_SLOTS):
            if i < tcp_slots:
                # wait=on: the guest starts only once the test is connected, so
                # nothing it sends at boot is lost.
                cmd += ["-serial", f"tcp:127.0.0.1:{self.ports[i]},server=on,wait=on,nodelay=on"]
            else:
                cmd += ["-serial", "null"]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE)
        self.socks: list[socket.socket] = []
        try:
            for port in self.ports:
                self.socks.append(self._connect(port))
        except BaseException:
            self.close()
            raise

    def _connect(self, port: int) -> socket.socket:
        deadline = time.monotonic() + 120  # a hang guard, not a deadline
        while True:
            if self.proc.poll() is not None:
                err = self.proc.stderr.read().decode(errors="replace") if self.proc.stderr else ""
                raise AssertionError(f"qemu exited with {self.proc.returncode}: {err}")
            try:
                s = socket.create_connection(("127.0.0.1", port), timeout=1.0)
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
                continue
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            return s

    def close(self) -> None:
        for s in self.socks:
            with contextlib.suppress(OSError):
                s.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        for f in (self.proc.stdout, self.proc.stderr):
            if f is not None:
                f.close()


class Link:
    """The board's host link over USART1: frames out, decoded messages in."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.enc = Encoder()
        self.dec = StreamDecoder()
        self.seen: list[Message] = []
        self.errors: list[DecodeError] = []

    def send(self, name: str, **fields: object) -> int:
        seq = self.enc.next_seq
        self.sock.sendall(self.enc.encode(name, **fields))
        return seq

    def send_raw(self, data: bytes) -> None:
        self.sock.sendall(data)

    def _pump(self, timeout: float) -> None:
        self.sock.settimeout(timeout)
        try:
            data = self.sock.recv(65536)
        except TimeoutError:
            return
        assert data, "the board closed the link (QEMU died?)"
        for ev in self.dec.feed(data):
            if isinstance(ev, DecodeError):
                self.errors.append(ev)
            else:
                self.seen.append(ev)

    def wait_for(self, pred: Callable[[Message], bool], timeout: float = 30.0,
                 what: str = "message") -> Message:
        """The first message (already seen or arriving) matching pred; consumed."""
        deadline = time.monotonic() + timeout
        while True:
            for i, m in enumerate(self.seen):
                if pred(m):
                    del self.seen[i]
                    return m
            left = deadline - time.monotonic()
            if left <= 0:
                names = sorted({m.name for m in self.seen})
                raise AssertionError(f"no {what} within {timeout} s (seen: {names})")
            self._pump(min(left, 0.2))

    def reply_to(self, msg_id: int, seq: int, timeout: float = 30.0) -> Message:
        """The ACK or NACK answering command (msg_id, seq)."""
        return self.wait_for(
            lambda m: m.name in ("ACK", "NACK") and m.msg_id_ == msg_id and m.seq_ == seq,
            timeout, f"ACK/NACK for id 0x{msg_id:02X} seq {seq}")

    def open_session(self) -> Message:
        seq = self.send("HELLO_REQ", proto_version=PROTOCOL_VERSION,
                        catalogue_hash=CATALOGUE_HASH)
        assert seq >= 0
        return self.wait_for(lambda m: m.name == "HELLO" and m.session_open == 1,
                             what="HELLO with session_open=1")


@pytest.fixture(scope="module")
def qemu_fw() -> Iterator[tuple[Qemu, Link, list[Message]]]:
    if shutil.which(QEMU) is None:
        pytest.fail(f"{QEMU} is not installed (tools/bootstrap.sh installs qemu-system-arm)")
    _ensure_built("firmware", FW_ELF)
    q = Qemu(FW_ELF, tcp_slots=1)
    try:
        link = Link(q.socks[0])
        hello = link.wait_for(lambda m: m.name == "HELLO", 10.0, "boot HELLO")
        # The TEXTs the board sends at boot, in order, until the first STATUS.
        link.wait_for(lambda m: m.name == "STATUS", 30.0, "first STATUS")
        boot_texts = [m for m in link.seen if m.name == "TEXT"]
        yield q, link, [hello, *boot_texts]
    finally:
        q.close()


def test_boot_hello_identifies_the_stm32_image(qemu_fw: tuple[Qemu, Link, list[Message]]) -> None:
    _, _, boot = qemu_fw
    hello = boot[0]
    assert hello.proto_version == PROTOCOL_VERSION
    assert hello.catalogue_hash == CATALOGUE_HASH
    assert hello.session_open == 0
    assert hello.board_id == 0x0405
    assert hello.platform == ENUMS["platform"]["STM32F405"]
    assert (hello.fw_major, hello.fw_minor, hello.fw_patch) == (0, 1, 0)
    # The stamped header at 0x08000200 carries the same build id the board reports.
    header = FW_ELF.with_suffix(".bin").read_bytes()[0x200:0x220]
    assert header[:4] == b"RLIM"
    assert hello.build_id == int.from_bytes(header[20:24], "little") != 0
    assert hello.image_state == IMAGE_STATE["VALID"]
    # QEMU has no unique-id area and no RCC reset flags: reported as such.
    assert hello.board_serial == 0
    assert hello.reset_cause == ENUMS["reset_cause"]["UNKNOWN"]


def test_clock_fallback_is_reported(qemu_fw: tuple[Qemu, Link, list[Message]]) -> None:
    _, _, boot = qemu_fw
    texts = [bytes(m.text).decode() for m in boot[1:]]
    notes = [t for t in texts if t.startswith("clock:")]
    assert notes, f"no clock TEXT at boot; boot TEXTs: {texts}"
    assert "HSE failed" in notes[0] and "CAN absent" in notes[0]
    assert "GPIO silent" in notes[0]


def test_commands_before_a_session_are_refused(qemu_fw: tuple[Qemu, Link, list[Message]]) -> None:
    _, link, _ = qemu_fw
    seq = link.send("CONFIG_STREAMS", msg_id=0x10, rate_hz=20)
    r = link.reply_to(0x25, seq)
    assert r.name == "NACK" and r.error == NACK["NO_SESSION"]
    seq = link.send("DISARM")
    assert link.reply_to(0x22, seq).name == "ACK"  # always accepted (SPEC 3.3)
    seq = link.send("ARM", magic=ARM_MAGIC)
    r = link.reply_to(0x21, seq)
    assert r.name == "NACK" and r.error == NACK["NO_SESSION"]


def test_wrong_catalogue_hash_keeps_the_session_closed(
        qemu_fw: tuple[Qemu, Link, list[Message]]) -> None:
    _, link, _ = qemu_fw
    link.send("HELLO_REQ", proto_version=PROTOCOL_VERSION,
              catalogue_hash=(CATALOGUE_HASH ^ 0x1) & 0xFFFFFFFF)
    hello = link.wait_for(lambda m: m.name == "HELLO", what="HELLO to a wrong hash")
    assert hello.session_open == 0 and hello.catalogue_hash == CATALOGUE_HASH


def test_session_commands_ack_and_nack(qemu_fw: tuple[Qemu, Link, list[Message]]) -> None:
    _, link, _ = qemu_fw
    assert link.open_session().session_open == 1
    seq = link.send("CONFIG_STREAMS", msg_id=0x10, rate_hz=20)
    assert link.reply_to(0x25, seq).name == "ACK"
    # min > max is refused, naming the command.
    seq = link.send("CONFIG_OUTPUTS", channel=0, kind=0, min_us=2000, max_us=1000,
                    neutral_us=1500, failsafe_us=1500, disarmed_us=1500, rate_group=0)
    r = link.reply_to(0x23, seq)
    assert r.name == "NACK" and r.error == NACK["OUT_OF_RANGE"]
    seq = link.send("ARM", magic=0x12345678)
    r = link.reply_to(0x21, seq)
    assert r.name == "NACK" and r.error == NACK["BAD_MAGIC"]
    # An id the catalogue does not have, with a valid CRC: NACK UNKNOWN_MESSAGE.
    raw = bytes([200, 0x7E])
    crc = zlib.crc32(raw, zlib.crc32(bytes([PROTOCOL_VERSION])))
    link.send_raw(cobs.encode(raw + crc.to_bytes(4, "little")) + b"\x00")
    r = link.reply_to(0x7E, 200)
    assert r.name == "NACK" and r.error == NACK["UNKNOWN_MESSAGE"]
    # A known id with a wrong length: NACK BAD_LENGTH.
    raw = bytes([201, 0x25, 0x10])  # CONFIG_STREAMS needs 3 payload bytes
    crc = zlib.crc32(raw, zlib.crc32(bytes([PROTOCOL_VERSION])))
    link.send_raw(cobs.encode(raw + crc.to_bytes(4, "little")) + b"\x00")
    r = link.reply_to(0x25, 201)
    assert r.name == "NACK" and r.error == NACK["BAD_LENGTH"]


def test_timesync_runs_on_the_systick_clock(qemu_fw: tuple[Qemu, Link, list[Message]]) -> None:
    """Board time between two TIMESYNC stamps against the wall time that surely
    contains it: each stamp was taken between its request's send and its reply's
    arrival, so however late a loaded host reads the replies, the board's interval
    lies within [send_b - recv_a, recv_b - send_a]. A SysTick taken from the HSI
    fallback instead of SYST_CALIB would run 10.5x fast: far outside."""
    _, link, _ = qemu_fw
    rounds: list[tuple[float, float, Message]] = []
    for k in range(2):
        tag = 0x1122334455667700 + k

        def is_reply(m: Message, tag: int = tag) -> bool:
            return m.name == "TIMESYNC" and m.host_time_ns == tag

        sent = time.monotonic()
        link.send("TIMESYNC_REQ", host_time_ns=tag)
        reply = link.wait_for(is_reply, what="TIMESYNC")
        rounds.append((sent, time.monotonic(), reply))
        time.sleep(1.0)
    (s0, r0, a), (s1, r1, b) = rounds
    board_s = (b.board_time_us - a.board_time_us) / 1e6
    # QEMU's virtual clock follows the host's, but a starved QEMU can coalesce SysTick
    # interrupts (board time then runs slow): the band below still tells 1x from 10.5x
    assert 0.3 * (s1 - r0) <= board_s <= 2.0 * (r1 - s0), (board_s, s1 - r0, r1 - s0)


def test_status_reports_absent_sensors_and_arm_is_refused(
        qemu_fw: tuple[Qemu, Link, list[Message]]) -> None:
    _, link, _ = qemu_fw
    link.open_session()
    link.seen.clear()
    status = link.wait_for(lambda m: m.name == "STATUS", what="STATUS")
    imu = 1 << SENSOR["IMU"]
    assert status.sensors_present & imu == 0, "QEMU has no IMU on SPI1, yet STATUS says present"
    assert status.sensors_healthy & imu == 0
    assert status.sensors_healthy & (1 << SENSOR["CAN"]) == 0  # no bxCAN in QEMU
    # No HX711 answers (DOUT reads its pull-up: never ready), no GPS bytes.
    for name in ("LOADCELL", "GPS", "RANGE", "RPM"):
        assert status.sensors_present & (1 << SENSOR[name]) == 0, f"{name} reported present"
    assert status.arm_state == ENUMS["arm_state"]["DISARMED"]
    assert status.flags & 0x1, "STATUS.flags bit0: the stamped image checks out"
    assert status.flags & 0x2, "STATUS.flags bit1: session open"
    # A live link (the SET_OUTPUTS just before), motors at their disarmed
    # value (the defaults), session open: only the IMU is missing.
    link.send("SET_OUTPUTS", mask=0, pulse_us=(0,) * 8)
    seq = link.send("ARM", magic=ARM_MAGIC)
    r = link.reply_to(0x21, seq)
    assert r.name == "NACK"
    assert r.error == NACK["REFUSED_SAFETY"]
    assert r.detail == REFUSE["SENSOR_UNHEALTHY"]
    status = link.wait_for(lambda m: m.name == "STATUS", what="STATUS after ARM")
    assert status.arm_state == ENUMS["arm_state"]["DISARMED"]
    assert link.errors == [], f"the board sent undecodable frames: {link.errors[:3]}"


def test_outputs_read_back_from_the_timers_and_fail_safe(
        qemu_fw: tuple[Qemu, Link, list[Message]]) -> None:
    """SET_OUTPUTS reaches TIM3/TIM4's compare registers (QEMU keeps them), motors
    stay at their disarmed value, and link loss drives the failsafe values."""
    _, link, _ = qemu_fw
    link.open_session()
    wanted = (1100, 1200, 1300, 1400, 1500, 1600, 1700, 1800)
    for _ in range(3):
        link.send("SET_OUTPUTS", mask=0xFF, pulse_us=wanted)
        time.sleep(0.02)
    link.seen.clear()
    host = ENUMS["output_source"]["HOST"]
    out = link.wait_for(lambda m: m.name == "OUTPUTS" and m.source == host,
                        what="OUTPUTS driven by the host")
    # Outputs 1-2 are ESCs by default: disarmed, they ignore the command.
    assert out.pulse_us[:2] == (1000, 1000), out
    assert out.pulse_us[2:] == wanted[2:], out
    # No more SET_OUTPUTS: hold, then failsafe (SPEC 4), decided on SysTick time.
    fs = link.wait_for(lambda m: m.name == "OUTPUTS"
                       and m.source == ENUMS["output_source"]["FAILSAFE"], 30.0,
                       "OUTPUTS in FAILSAFE after link loss")
    assert fs.pulse_us[:2] == (1000, 1000) and fs.armed == 0


@pytest.mark.parametrize("mode", ["NORMAL", "BOOTLOADER"])
def test_reboot_paths(mode: str) -> None:
    """REBOOT resets the chip and the board boots again. BOOTLOADER goes through
    the .noinit request word and Reset_Handler's jump; QEMU maps no system
    memory, so reading the ROM's stack pointer faults, the fault handler
    resets, and the next boot reports BOOTLOADER_RETURN and the fault."""
    _ensure_built("firmware", FW_ELF)
    q = Qemu(FW_ELF, tcp_slots=1)
    try:
        link = Link(q.socks[0])
        link.wait_for(lambda m: m.name == "HELLO", 10.0, "boot HELLO")
        link.open_session()
        seq = link.send("REBOOT", mode=ENUMS["reboot_mode"][mode], magic=0x544F4F42)
        assert link.reply_to(0x2D, seq).name == "ACK"
        link.seen.clear()
        hello = link.wait_for(lambda m: m.name == "HELLO" and m.seq == 0, 10.0,
                              "HELLO after the reboot")
        assert hello.session_open == 0
        note = link.wait_for(lambda m: m.name == "TEXT" and bytes(m.text).startswith(b"clock:"),
                             30.0, "boot notice after the reboot")
        if mode == "NORMAL":
            assert hello.reset_cause == ENUMS["reset_cause"]["UNKNOWN"]  # no RCC flags in QEMU
            assert b"after a fault" not in bytes(note.text)
        else:
            assert hello.reset_cause == ENUMS["reset_cause"]["BOOTLOADER_RETURN"]
            # A HardFault (exception 3) at the jump's read of 0x1FFF0000, a
            # precise bus error (CFSR BFARVALID|PRECISERR = 0x8200).
            text = bytes(note.text).decode()
            assert "reset after a fault, exception 3 at pc 0x80" in text, text
            assert text.endswith("cfsr 0x8200"), text
        # The session is closed again: commands need a new HELLO_REQ.
        seq = link.send("CONFIG_STREAMS", msg_id=0x10, rate_hz=10)
        r = link.reply_to(0x25, seq)
        assert r.name == "NACK" and r.error == NACK["NO_SESSION"]
    finally:
        q.close()


def test_port_selftest_echo_and_time_base() -> None:
    """The port alone: USART1 rings pass all 256 byte values, SysTick keeps time."""
    if shutil.which(QEMU) is None:
        pytest.fail(f"{QEMU} is not installed")
    _ensure_built("fw-selftest", SELFTEST_ELF)
    q = Qemu(SELFTEST_ELF, tcp_slots=2)
    try:
        host, gps = q.socks
        host.settimeout(30.0)
        buf = b""
        while b"\n" not in buf:
            chunk = host.recv(4096)
            assert chunk, "self-test image closed USART1"
            buf += chunk
        line, _, rest = buf.partition(b"\n")
        report = dict(kv.split("=", 1) for kv in line.decode().split(" ")[1:5])
        assert report["clock_source"] == "2" and report["hse_failed"] == "1"
        assert report["hclk"] == "168000000"  # QEMU's SysTick reference, from SYST_CALIB
        assert b"note=clock: HSE failed" in line and line.endswith(b"; CAN absent")
        assert rest == b""
        payload = bytes(range(256)) * 4
        host.sendall(payload)
        got = b""
        while len(got) < len(payload):
            chunk = host.recv(4096)
            assert chunk, "self-test image closed USART1 mid-echo"
            got += chunk
        assert got == payload
        # USART2 prints board time every 100 ms of board time. Twelve lines, however
        # long a loaded host takes to deliver them (the timeout only catches a dead
        # port): how board time relates to wall time is QEMU's business, not the
        # port's, and belongs in a benchmark.
        gps.settimeout(30.0)
        lines: list[int] = []
        pending = b""
        while len(lines) < 12:
            chunk = gps.recv(4096)
            assert chunk, "self-test image closed USART2"
            pending += chunk
            *done, pending = pending.split(b"\n")
            lines += [int(x[2:]) for x in done if x.startswith(b"t=")]
        # Each line is printed on the first loop pass at or after its 100 ms
        # slot, so one line may come late (QEMU descheduled by a loaded
        # host) and the next on time: single steps vary, the mean does not.
        stamps = lines
        steps = [b - a for a, b in itertools.pairwise(stamps)]
        assert all(s > 0 for s in steps), steps
        mean = (stamps[-1] - stamps[0]) / len(steps)
        assert 95_000 <= mean <= 105_000, (mean, steps)
    finally:
        q.close()

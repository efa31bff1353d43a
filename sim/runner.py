"""The emulator process: the C engine stepped in chunks, the link endpoints
(pty, TCP, CAN), the fault schedule, pacing, and the control channel."""

from __future__ import annotations

import bisect
import contextlib
import json
import math
import os
import select
import signal
import socket
import sys
import time
from dataclasses import dataclass, field
from typing import Any, TextIO

from rotorlink.sim import image as image_mod
from rotorlink.sim.bootloader import BoardRom
from rotorlink.sim.errors import ControlError, LinkError, ParamsError, SimError
from rotorlink.sim.faults import KINDS, ONE_SHOT, Fault, PilotStep, make_fault
from rotorlink.sim.lib import MODE_BOOTLOADER, RIGS, Engine
from rotorlink.sim.link import CanLink, PtyLink, TcpLink

RESET_BOOTLOADER_RETURN = 5
START_PREFIX = "rotorlink-sim:"
# Host-to-board bytes the emulator hands the engine's 64 KiB link queue at most
# (estimated from the board time its last byte arrives): beyond it the link
# endpoints are not read, as a UART with flow control would stop the sender.
RX_QUEUE_LIMIT = 32 * 1024
# At a reset, what the board sent this long (board time) before it is kept:
# still on the wire, as the answer to a REBOOT the firmware flushes first.
RESET_KEEP_US = 20_000
# Records of (bytes sent, board time) kept for host pacing (about 2 min at 1 ms chunks).
CLOCK_RECORDS = 1 << 17


@dataclass
class Options:
    """Everything `python -m rotorlink.sim` takes; see sim/README.md."""

    rig: str = "still"
    seed: int = 1
    speed: float | None = 1.0  # None: as fast as possible
    params: dict[str, float] = field(default_factory=dict)
    faults: list[Fault] = field(default_factory=list)
    tcp_host: str = "127.0.0.1"
    tcp_port: int = 0
    control_port: int = 0
    pty: bool = True
    can: str | None = None
    pace_lead_ms: float = 20.0
    pace_wait_s: float = 0.25  # wall seconds pacing waits for the host's next frame
    strict_wall: bool = False  # board time follows the wall clock, read or not
    host_lead_ms: float = 20.0  # host-paced: board time past the host's oldest unread byte
    host_wait_s: float = 5.0  # host-paced: a reader that reads nothing this long is gone
    lockstep_ms: float = 0.0  # > 0: each host frame lets board time run exactly this far
    duration_s: float | None = None
    image: bytes | None = None
    flash_file: str | None = None  # --flash FILE: the flash kept in FILE across runs
    record: str | None = None
    wait_client: bool = False
    build: bool = True  # run `make sim-lib` first
    pilot: list[PilotStep] = field(default_factory=list)  # scripted pilot steps
    exit_with_parent: bool = False  # stop when the parent process is gone


def structure_truth(flat: dict[str, float], rig: str, active: list[str]) -> dict[str, Any]:
    """The flat C truth as the documented dict (sim/README.md)."""
    rotors = []
    for i in (0, 1):
        p = f"rotor{i}."
        if not flat[p + "present"]:
            continue
        omega = flat[p + "omega"]
        rotors.append({"index": i, "omega": omega, "rpm": omega * 60.0 / (2 * math.pi),
                       "thrust": flat[p + "thrust"], "torque": flat[p + "torque"],
                       "throttle": flat[p + "throttle"], "pitch": flat[p + "pitch"],
                       "failed": bool(flat[p + "failed"])})
    q = [flat["q0"], flat["q1"], flat["q2"], flat["q3"]]
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    s = max(-1.0, min(1.0, 2 * (w * y - z * x)))
    pitch = math.asin(s)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return {
        "t_us": int(flat["t_us"]), "rig": rig,
        "mode": ["firmware", "bootloader", "hung"][int(flat["mode"])],
        "boots": int(flat["boots"]), "reset_cause": int(flat["reset_cause"]),
        "rotors": rotors,
        "loadcell": [flat["load0"], flat["load1"]],
        "loadcell_counts": [flat["load_counts0"], flat["load_counts1"]],
        "position": [flat["pos0"], flat["pos1"], flat["pos2"]],
        "velocity": [flat["vel0"], flat["vel1"], flat["vel2"]],
        "attitude": [roll, pitch, yaw], "quaternion": q,
        "rates": [flat["rate0"], flat["rate1"], flat["rate2"]],
        "specific_force": [flat["f0"], flat["f1"], flat["f2"]],
        "on_ground": bool(flat["on_ground"]),
        "battery_v": flat["battery_v"], "current_a": flat["current_a"],
        "consumed_mah": flat["consumed_mah"],
        "cyclic": [flat["delta_lat"], flat["delta_lon"]],
        "outputs": [int(flat[f"pwm{i}"]) for i in range(8)],
        "sonar_range": flat["sonar_range"],
        "faults": active,
    }


class ByteClock:
    """When the board sent its bytes: per chunk of engine time, the byte
    count so far and the board time the chunk started (a byte's own time is
    at or after it, so a lead measured from it is never too short)."""

    def __init__(self) -> None:
        self.total = 0
        self.ends: list[int] = []
        self.starts: list[int] = []

    def add(self, n: int, t_start_us: int) -> None:
        self.total += n
        self.ends.append(self.total)
        self.starts.append(t_start_us)
        if len(self.ends) > 2 * CLOCK_RECORDS:
            del self.ends[:CLOCK_RECORDS]
            del self.starts[:CLOCK_RECORDS]

    def sent_before(self, t_us: int) -> int:
        """Bytes sent in chunks that started before board time t_us."""
        i = bisect.bisect_left(self.starts, t_us)
        return self.ends[i - 1] if i > 0 else (self.total if not self.ends else 0)

    def time_of(self, pos: int) -> int | None:
        """Board time byte number `pos` (from 0) was sent, at most; None if it
        has not been sent. Bytes older than the records get the oldest time."""
        if pos >= self.total:
            return None
        i = bisect.bisect_right(self.ends, pos)
        return self.starts[min(i, len(self.starts) - 1)]


class _ControlClient:
    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.buf = b""
        self.out = bytearray()


class Emulator:
    """One emulated board with its endpoints. run() until stop()."""

    def __init__(self, opts: Options, log: TextIO = sys.stderr) -> None:
        if opts.rig not in RIGS:
            raise SimError(f"unknown rig {opts.rig!r} (choose {', '.join(RIGS)})")
        self.opts = opts
        self.log = log
        self.eng = Engine(build_first=opts.build)
        for name, value in opts.params.items():
            try:
                self.eng.set_param(name, value)
            except (KeyError, ValueError) as e:
                raise ParamsError(f"parameter {name}: {e}") from e
        self.eng.start(opts.rig, opts.seed)
        self.flash_file = (image_mod.FlashFile.open(opts.flash_file, opts.image)
                           if opts.flash_file else None)
        self.eng.flash_load(self.flash_file.content if self.flash_file else
                            opts.image if opts.image is not None else image_mod.default_image())
        self.pty = PtyLink() if opts.pty else None
        self.tcp = TcpLink(opts.tcp_host, opts.tcp_port)
        for ep in (self.pty, self.tcp):
            if ep is not None:
                ep.host_paced = not opts.strict_wall
                ep.wait_s = opts.host_wait_s
        self.clock = ByteClock()
        self.link_bytes_per_us = self.eng.get_param("link.baud") / 10 / 1e6
        self.host_stalls = 0
        self.host_stall_s = 0.0
        self.host_lead_max_us = 0
        # wall seconds frame pacing held the board for the host's next frame, and
        # the longest wall gap between two turns of the run loop (its own waits
        # are a few ms at most in the paced modes: a longer gap is this process
        # not getting the CPU, which a host sees as a silent board)
        self.pace_stall_s = 0.0
        self.loop_gap_max_s = 0.0
        self.rx_held = 0
        self.reset_dropped = 0
        self.resets_seen = self._resets()
        self.control = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.control.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.control.bind((opts.tcp_host, opts.control_port))
        except OSError as e:
            self.close()
            raise LinkError(f"control port {opts.tcp_host}:{opts.control_port}: {e.strerror}"
                            " (already in use? choose another --control-port or 0)") from e
        self.control.listen(8)
        self.control.setblocking(False)
        self.control_port = self.control.getsockname()[1]
        self.can = CanLink(opts.can) if opts.can else None
        self.clients: list[_ControlClient] = []
        self.running = True
        self.rom = BoardRom(self.eng, self.flash_file.write if self.flash_file else None)
        self.last_frame_us = 0
        self.last_frame_wall = -1e9
        self.lock_until: int | None = None  # lockstep: where board time holds next
        self.lock_steps = 0
        self.lock_prev_byte = 0
        self.schedule: list[tuple[int, bool, Fault]] = []
        self.active: dict[str, Fault] = {}
        for f in opts.faults:
            self.add_fault(f)
        self.pilot_steps = sorted(opts.pilot, key=lambda s: s.at_ms)
        self.pilot_us = [1500] * 16
        self.pilot_us[2] = 1000  # throttle low
        self.pilot_us[int(self.eng.get_param("rc.takeover_channel"))] = 1000
        # a 256 KiB buffer: the engine hands over ~8 kB per call, and a write
        # system call each cost 11-25 us of CPU (issue 15: up to 8 % of a board
        # second at 1,000x); the file trails the link by at most ~8 s of
        # telemetry until the emulator stops (closed on every way out of serve)
        self.record = (open(opts.record, "wb", buffering=1 << 18)  # noqa: SIM115
                       if opts.record else None)
        self.wall0 = time.monotonic()
        self.board0 = 0
        self.stalls = 0
        self.rom_bytes_in = 0
        self.rom_bytes_out = 0

    # ---- start line ---------------------------------------------------------
    def start_line(self) -> str:
        speed = "max" if self.opts.speed is None else f"{self.opts.speed:g}"
        can = self.can.spec if self.can else "none"
        pty = self.pty.path if self.pty else "none"
        return (f"{START_PREFIX} pty={pty} tcp={self.tcp.url} "
                f"control={self.opts.tcp_host}:{self.control_port} can={can} rig={self.opts.rig} "
                f"seed={self.opts.seed} speed={speed} pid={os.getpid()} "
                f"time={'wall' if self.opts.strict_wall else 'host'}")

    # ---- faults -------------------------------------------------------------------
    def add_fault(self, f: Fault, now_us: int | None = None) -> None:
        start = int(f.at_ms * 1000) if now_us is None else now_us
        self.schedule.append((start, True, f))
        if f.duration_ms is not None and f.kind not in ONE_SHOT:
            self.schedule.append((start + int(f.duration_ms * 1000), False, f))
        self.schedule.sort(key=lambda e: (e[0], not e[1]))

    def set_pilot(self, channels: list[int] | None, takeover: bool | None,
                  failsafe: bool) -> None:
        """The scripted pilot's sticks (us), takeover switch and receiver failsafe."""
        if channels is not None:
            if not 1 <= len(channels) <= 16 or any(not 800 <= v <= 2200 for v in channels):
                raise ControlError("pilot: channels must be 1..16 pulse widths in 800..2200 us")
            self.pilot_us[: len(channels)] = channels
        if takeover is not None:
            tch = int(self.eng.get_param("rc.takeover_channel"))
            self.pilot_us[tch] = 2000 if takeover else 1000
        self.eng.pilot(self.pilot_us, failsafe)

    def _apply_due(self, now: int) -> None:
        while self.pilot_steps and self.pilot_steps[0].at_ms * 1000 <= now:
            st = self.pilot_steps.pop(0)
            self.set_pilot(None if st.channels is None else list(st.channels), st.takeover,
                           st.failsafe)
        while self.schedule and self.schedule[0][0] <= now:
            _, on, f = self.schedule.pop(0)
            slot, a, b, c, d = f.args()
            if on:
                self.eng.fault(slot, True, a, b, c, d)
                if f.kind not in ONE_SHOT:
                    self.active[f.kind] = f
                print(f"rotorlink-sim: t={now / 1e6:.3f}s fault {f.kind} on {f.params or ''}",
                      file=self.log, flush=True)
            elif self.active.get(f.kind) is f:
                self.eng.fault(slot, False)
                del self.active[f.kind]
                print(f"rotorlink-sim: t={now / 1e6:.3f}s fault {f.kind} off", file=self.log,
                      flush=True)

    def clear_faults(self) -> None:
        self.eng.clear_faults()
        self.active.clear()
        self.schedule = [e for e in self.schedule if e[1] and e[0] > self.eng.time_us()]

    # ---- link --------------------------------------------------------------------------
    def _host_bytes(self, data: bytes) -> None:
        if not data:
            return
        if self.eng.mode() == MODE_BOOTLOADER:
            self._rom_feed(data)
            return
        self.eng.link_rx(data)
        if 0 in data:
            # when the frame reaches the firmware (later under a latency fault; now if dropped)
            self.last_frame_us = max(self.eng.link_rx_done_us(), self.eng.time_us())
            self.last_frame_wall = time.monotonic()
        if self.opts.lockstep_ms > 0:
            # one step per frame (a delimiter after a non-delimiter), from where the
            # last step ended (or from now, once the board is past it): the steps end
            # at T0 + k * period however the host's frames fall into reads
            prev = self.lock_prev_byte
            frames = sum(1 for i, b in enumerate(data)
                         if b == 0 and (data[i - 1] if i else prev) != 0)
            self.lock_prev_byte = data[-1]
            if frames:
                base = max(self.lock_until or 0, self.eng.time_us())
                self.lock_until = base + frames * round(self.opts.lockstep_ms * 1000)
                self.lock_steps += frames

    def _board_bytes(self, data: bytes, t_us: int | None = None) -> None:
        if not data:
            return
        self.clock.add(len(data), self.eng.time_us() if t_us is None else t_us)
        if self.record:
            self.record.write(data)
        if self.pty:
            self.pty.write(data)
        self.tcp.write(data)

    def _rom_feed(self, data: bytes) -> None:
        # the ROM model works on the engine's own flash (sim.bootloader.BoardRom)
        out, go = self.rom.feed(data)
        self.rom_bytes_in += len(data)
        self.rom_bytes_out += len(out)
        self._board_bytes(bytes(out))
        if go is not None:
            self.eng.reset(RESET_BOOTLOADER_RETURN)
            # the ROM's answer to GO left before the jump: this reset keeps it
            self.resets_seen = self._resets()
            print("rotorlink-sim: GO: booting the flashed image", file=self.log, flush=True)

    def _rx_budget(self) -> int:
        """Host bytes the board's link queue can take now (flow control)."""
        if self.eng.mode() == MODE_BOOTLOADER:
            return 65536  # the ROM model answers at once
        queued_us = self.eng.link_rx_done_us() - self.eng.time_us()
        queued = int(queued_us * self.link_bytes_per_us) + 1 if queued_us > 0 else 0
        return max(0, min(65536, RX_QUEUE_LIMIT - queued))

    def _poll_io(self, timeout: float) -> None:
        rl: list[Any] = [self.tcp.server, self.control]
        budget = self._rx_budget()
        if budget == 0:
            self.rx_held += 1
        elif self.pty:
            rl.append(self.pty)
        if self.tcp.client is not None and budget > 0:
            rl.append(self.tcp.client)
        rl += [c.sock for c in self.clients]
        wl = [c.sock for c in self.clients if c.out]
        if self.tcp.client is not None and self.tcp.pending:
            wl.append(self.tcp.client)
        try:
            r, _w, _ = select.select(rl, wl, [], max(0.0, timeout))
        except InterruptedError:
            return
        if self.tcp.server in r and self.tcp.accept():
            print(f"rotorlink-sim: link client connected (tcp, #{self.tcp.connects})",
                  file=self.log, flush=True)
            if self.opts.wait_client and self.tcp.connects == 1:
                # board time starts with this client: its connect counts as its
                # first frame for --pace-lead-ms, so the board runs at most the
                # lead past it until the client's first frame (for --pace-wait-s).
                # Free, the board ran as far as the host's set-up took wall time
                # (0.2-5.5 board s at speed max before a lockstep flight's HELLO_REQ)
                self.last_frame_us = self.eng.time_us()
                self.last_frame_wall = time.monotonic()
        if self.control in r:
            try:
                conn, _ = self.control.accept()
                conn.setblocking(False)
                self.clients.append(_ControlClient(conn))
            except BlockingIOError:
                pass
        if self.pty and self.pty in r:
            data = self.pty.read(budget)
            budget -= len(data)
            self._host_bytes(data)
        if self.tcp.client is not None and self.tcp.client in r and budget > 0:
            had = self.tcp.client is not None
            self._host_bytes(self.tcp.read(budget))
            if had and self.tcp.client is None:
                print("rotorlink-sim: link client disconnected (tcp); still running",
                      file=self.log, flush=True)
        for c in list(self.clients):
            if c.sock in r:
                self._control_read(c)
        for c in list(self.clients):
            if c.out:
                try:
                    n = c.sock.send(c.out)
                    del c.out[:n]
                except BlockingIOError:
                    pass
                except OSError:
                    self._control_close(c)
        self.tcp.flush()
        if self.pty:
            self.pty.flush()
        if self.can:
            for data in self.can.recv_all():
                self._host_bytes_can(data)

    def _host_bytes_can(self, data: bytes) -> None:
        self.eng.can_rx(CanLink.HOST_TO_BOARD, data)
        if 0 in data:
            self.last_frame_us = self.eng.time_us()
            self.last_frame_wall = time.monotonic()

    # ---- control channel ------------------------------------------------------------------
    def _control_close(self, c: _ControlClient) -> None:
        with contextlib.suppress(OSError):
            c.sock.close()
        if c in self.clients:
            self.clients.remove(c)

    def _control_read(self, c: _ControlClient) -> None:
        try:
            data = c.sock.recv(65536)
        except BlockingIOError:
            return
        except OSError:
            self._control_close(c)
            return
        if not data:
            self._control_close(c)
            return
        c.buf += data
        while b"\n" in c.buf:
            line, c.buf = c.buf.split(b"\n", 1)
            if not line.strip():
                continue
            try:
                req = json.loads(line)
                if not isinstance(req, dict):
                    raise ControlError("a request must be a JSON object")
                reply: dict[str, Any] = {"ok": True, "result": self.handle(req)}
            except (ValueError, SimError, KeyError, TypeError) as e:
                reply = {"ok": False, "error": str(e)}
            if isinstance(req, dict) and "id" in req:
                reply["id"] = req["id"]
            c.out += (json.dumps(reply) + "\n").encode()

    def truth(self) -> dict[str, Any]:
        return structure_truth(self.eng.truth_flat(), self.opts.rig, sorted(self.active))

    def stats(self) -> dict[str, Any]:
        s: dict[str, Any] = {k: int(v) for k, v in self.eng.stats().items()}
        s["tcp_connects"] = self.tcp.connects
        s["tcp_refused"] = self.tcp.refused
        s["pty_flushed"] = self.pty.flushed if self.pty else 0
        s["pacing_stalls"] = self.stalls
        s["host_paced"] = int(not self.opts.strict_wall)
        s["host_stalls"] = self.host_stalls
        s["host_stall_s"] = self.host_stall_s
        s["host_lead_max_us"] = self.host_lead_max_us
        s["pace_stall_s"] = self.pace_stall_s
        s["loop_gap_max_s"] = self.loop_gap_max_s
        if self.pty:
            self.pty.refresh()  # a board held by frame pacing confirms nothing on its own
        self.tcp.refresh(force=True)
        s["pty_unread"] = self.pty.unread() if self.pty else 0
        s["pty_reader"] = int(self.pty is not None and self.pty.present())
        s["tcp_unread"] = self.tcp.unread()
        s["tcp_read_exact"] = int(self.tcp.exact)
        s["tcp_trimmed"] = self.tcp.trimmed
        s["link_rx_held"] = self.rx_held
        s["reset_dropped"] = self.reset_dropped
        s["lockstep_steps"] = self.lock_steps
        s["lockstep_until_us"] = -1 if self.lock_until is None else self.lock_until
        s["rom_bytes_in"] = self.rom_bytes_in
        s["rom_bytes_out"] = self.rom_bytes_out
        s["board_time_us"] = self.eng.time_us()
        s["wall_s"] = time.monotonic() - self.wall0
        return s

    def handle(self, req: dict[str, Any]) -> Any:
        cmd = req.get("cmd")
        if cmd == "truth":
            return self.truth()
        if cmd == "board_time":
            return self.eng.time_us()
        if cmd == "stats":
            return self.stats()
        if cmd == "fault":
            reserved = ("cmd", "id", "kind", "duration_ms", "at_ms")
            args = {k: v for k, v in req.items() if k not in reserved}
            kind = req.get("kind")
            if not isinstance(kind, str):
                raise ControlError("fault: 'kind' (a string) is required")
            f = make_fault(kind, args, 0.0, req.get("duration_ms"), where="control fault")
            now = self.eng.time_us()
            at = req.get("at_ms")
            self.add_fault(f, now if at is None else int(float(at) * 1000))
            self._apply_due(now)
            return {"kind": kind, "board_time_us": now}
        if cmd == "clear_faults":
            self.clear_faults()
            return None
        if cmd == "pilot":
            ch = req.get("channels")
            tko = req.get("takeover")
            self.set_pilot(None if ch is None else [int(v) for v in ch],
                           None if tko is None else bool(tko), bool(req.get("failsafe", False)))
            return None
        if cmd == "load":
            if self.opts.rig != "stand":
                raise ControlError(f"load: only the stand rig has load cells (rig {self.opts.rig})")
            thrust, torque = req.get("thrust_n", 0.0), req.get("torque_nm", 0.0)
            for name, v in (("thrust_n", thrust), ("torque_nm", torque)):
                if isinstance(v, bool) or not isinstance(v, int | float) or abs(v) > 1000:
                    raise ControlError(f"load: {name} must be a number within -1000..1000")
            self.eng.external_load(float(thrust), float(torque))
            return None
        if cmd == "speed":
            v = req.get("speed")
            if v != "max" and (isinstance(v, bool) or not isinstance(v, int | float | str)):
                raise ControlError(f"speed: expected a number or 'max', got {v!r}")
            self.set_speed(None if v == "max" else float(v))
            return None
        if cmd == "stop":
            self.running = False
            return None
        raise ControlError(f"unknown command {cmd!r} (truth, board_time, stats, fault, "
                           "clear_faults, pilot, load, speed, stop)")

    def set_speed(self, speed: float | None) -> None:
        if speed is not None and not speed > 0:
            raise ControlError(f"speed must be > 0 or 'max', got {speed}")
        self.opts.speed = speed
        self.wall0 = time.monotonic()
        self.board0 = self.eng.time_us()

    # ---- main loop ------------------------------------------------------------------------------
    def stop(self) -> None:
        self.running = False

    def _linked(self) -> bool:
        return self.tcp.client is not None or (self.pty is not None
                                               and time.monotonic() - self.pty.reader_seen < 0.5)

    # ---- resets and host pacing ---------------------------------------------------------
    def _lock_linked(self) -> bool:
        """Lockstep holds while a TCP link client is connected or a pty reader is there."""
        return self.tcp.client is not None or (self.pty is not None and self.pty.present())

    def _resets(self) -> int:
        """Boots after the first plus bootloader entries: changes whenever the
        board resets, not at power-on (the first engine call boots the
        firmware; a host's first bytes may already wait then). (The raw stats
        call: the dict of Engine.stats() costs half a 1 ms chunk.)"""
        lib, buf = self.eng._lib, self.eng._stats_buf
        n = lib.sim_stats(buf, len(buf))
        names = self.eng.stats_names
        if not hasattr(self, "_reset_idx"):
            self._reset_idx = [names.index("boots"), names.index("bootloader_entries")]
        boots, entries = (int(buf[i]) if i < n else 0 for i in self._reset_idx)
        return max(boots, 1) - 1 + entries

    def step(self, chunk_us: int) -> None:
        """One engine call of chunk_us of board time and what it sent, without
        the run loop's pacing and I/O (a test drives a reset through it)."""
        now = self.eng.time_us()
        self.eng.run(chunk_us)
        self._after_call(now)

    def _after_call(self, start_us: int) -> None:
        """Hands what the engine call that started at start_us sent to the
        links, then acts on a reset in that call. In that order: the
        firmware's last bytes before a REBOOT (its ACK and its "rebooting to
        the ROM bootloader" LOG, flushed before the reset) can come out of the
        same call as the reset, and they must be on the line when the reset
        ends what waits there. Handed over after the reset, they stayed
        queued behind telemetry a reader had left unread until a client that
        opened and flushed its input emptied the kernel, and stm32flash read
        one of them in answer to its 0x7F."""
        self._board_bytes(self.eng.link_tx(), start_us)
        resets = self._resets()
        if resets != self.resets_seen:
            self.resets_seen = resets
            self._board_reset(start_us)

    def _board_reset(self, start_us: int) -> None:
        """A reset ends what the board was sending: what still waits for the
        host is dropped, but for what the board sent in the last RESET_KEEP_US
        before the engine call in which the reset happened and in that call
        (the answer to a REBOOT, flushed before the reset, among it; a new
        boot's first bytes after it)."""
        keep = self.clock.total - self.clock.sent_before(start_us - RESET_KEEP_US)
        for ep in (self.pty, self.tcp):
            if ep is not None:
                self.reset_dropped += ep.reset_line(keep)

    def _readers(self) -> list[int]:
        """Unread byte counts of the link clients that pace the board."""
        out = []
        if self.pty is not None and self.pty.present():
            out.append(self.pty.unread())
        if self.tcp.present():
            out.append(self.tcp.unread())
        return out

    def _host_limit(self, readers: list[int]) -> int | None:
        """Board time the slowest present reader allows: its oldest unread
        byte's board time plus the lead; None when nothing waits."""
        lim: int | None = None
        lead = int(self.opts.host_lead_ms * 1000)
        for unread in readers:
            if unread <= 0:
                continue
            t = self.clock.time_of(self.clock.total - unread)
            if t is not None and (lim is None or t + lead < lim):
                lim = t + lead
        return lim

    def _note_lead(self, limit: int | None, start_us: int) -> None:
        """The lead a chunk that ran from start_us reached: past the oldest byte
        unread when it started (its limit), or past its own first bytes."""
        lead_us = int(self.opts.host_lead_ms * 1000)
        base = start_us if limit is None else limit - lead_us
        self.host_lead_max_us = max(self.host_lead_max_us, self.eng.time_us() - base)

    def run(self) -> None:
        opts = self.opts
        end_us = None if opts.duration_s is None else int(opts.duration_s * 1e6)
        # board time per engine call: 20 ms at full speed (the pacing below shortens it
        # while a host is talking), 1 ms when keeping to the wall clock
        chunk_max = 20000 if opts.speed is None else 1000
        lead_us = int(opts.pace_lead_ms * 1000)
        host_paced = not opts.strict_wall
        # a quarter of the lead per call, so a host that reads keeps the board busy
        host_chunk = max(250, int(opts.host_lead_ms * 250))
        self.wall0 = time.monotonic()
        self.board0 = self.eng.time_us()
        parent = os.getppid()
        next_parent_check = time.monotonic() + 0.5
        stall_wait = 0.0002
        turn = time.monotonic()
        while self.running:
            turn_prev, turn = turn, time.monotonic()
            self.loop_gap_max_s = max(self.loop_gap_max_s, turn - turn_prev)
            if opts.exit_with_parent and time.monotonic() >= next_parent_check:
                next_parent_check = time.monotonic() + 0.5
                if os.getppid() != parent:
                    print("rotorlink-sim: the parent process is gone; stopping", file=self.log,
                          flush=True)
                    break
            now = self.eng.time_us()
            if end_us is not None and now >= end_us:
                break
            self._poll_io(0.0)
            if opts.wait_client and self.tcp.connects == 0:
                self._poll_io(0.05)
                self.wall0 = time.monotonic()
                continue
            self._apply_due(now)
            chunk = chunk_max
            if opts.speed is None and not self._linked():
                # nobody on the link: longer calls, same bytes (fixed pass grid). 250 ms:
                # the Python turn around each call (~30 us measured at load 5) is then 0.1 ms per
                # board second (issue 15), the control socket is still served every
                # 0.25 ms of wall time at 1,000x, and the 23 kB the link can carry in
                # one call at the default 921600 baud stay far inside the engine's 64 KiB
                # output queue (a faster line: shorter calls, so it holds half of it)
                chunk = min(250_000, int(32768 / self.link_bytes_per_us))
            if self.schedule:
                chunk = max(1, min(chunk, self.schedule[0][0] - now))
            if self.pilot_steps:
                chunk = max(1, min(chunk, int(self.pilot_steps[0].at_ms * 1000) - now))
            if end_us is not None:
                chunk = min(chunk, end_us - now)
            fast = opts.speed is None or opts.speed > 1
            if not host_paced and fast and (self.tcp.backlogged()
                                            or (self.pty is not None and self.pty.backlogged())):
                # strict wall, fast modes: a reader that is behind holds the board
                self.stalls += 1
                self._poll_io(0.002)
                continue
            # pacing on the host's frames: stay within lead_us of the last one
            if self.lock_until is not None:
                # lockstep: hold at the step's end for as long as the host stays linked
                if not self._lock_linked():
                    self.lock_until = None
                elif now >= self.lock_until:
                    self.stalls += 1
                    self._poll_io(0.0005)
                    continue
                else:
                    chunk = min(chunk, self.lock_until - now)
            elif lead_us > 0 and fast and opts.lockstep_ms <= 0 \
                    and time.monotonic() - self.last_frame_wall < opts.pace_wait_s:
                limit = self.last_frame_us + lead_us
                if now >= limit:
                    self.stalls += 1
                    t0 = time.monotonic()
                    self._poll_io(0.001)
                    self.pace_stall_s += time.monotonic() - t0
                    continue
                chunk = min(chunk, limit - now)
            # host pacing: never more than the lead past the oldest byte a reader has not
            # read (not while the host's own bytes wait for the board: a sender blocked on
            # a flow-controlled line sees the board run)
            paced = False
            limit = None
            if host_paced and self._rx_budget() > 0:
                readers = self._readers()
                paced = bool(readers)
                if readers:
                    chunk = min(chunk, host_chunk)
                limit = self._host_limit(readers)
                if limit is not None and now >= limit:
                    self.tcp.refresh(force=True)
                    readers = self._readers()
                    paced = bool(readers)
                    limit = self._host_limit(readers)
                if limit is not None and now >= limit:
                    self.host_stalls += 1
                    t0 = time.monotonic()
                    self._poll_io(stall_wait)
                    self.host_stall_s += time.monotonic() - t0
                    stall_wait = min(0.002, stall_wait * 2)
                    continue
                stall_wait = 0.0002
                if limit is not None:
                    chunk = min(chunk, limit - now)
            self.eng.run(chunk)
            self._after_call(now)
            if host_paced:
                self.tcp.refresh()
                if not self.tcp.present():
                    self.tcp.trim()  # a client gone quiet: keep the newest bytes only
                if paced:
                    self._note_lead(limit, now)
            if self.can:
                for _, data in self.eng.can_tx():
                    self.can.send(CanLink.BOARD_TO_HOST, data)
            if opts.speed is not None:
                if not host_paced and self.tcp.client is not None:
                    self.tcp.trim()
                target = self.wall0 + (self.eng.time_us() - self.board0) / 1e6 / opts.speed
                wait = target - time.monotonic()
                if wait > 0:
                    self._poll_io(wait)
                elif wait < -0.5:
                    # fell behind (a slow host): do not try to catch up in a burst
                    self.wall0 = time.monotonic()
                    self.board0 = self.eng.time_us()
        self._poll_io(0.0)

    def close(self) -> None:
        for c in list(getattr(self, "clients", [])):
            self._control_close(c)
        for attr in ("pty", "tcp", "can"):
            ep = getattr(self, attr, None)
            if ep is not None:
                ep.close()
        ctl = getattr(self, "control", None)
        if ctl is not None:
            ctl.close()
        rec = getattr(self, "record", None)
        if rec:
            rec.close()
        flash_file = getattr(self, "flash_file", None)
        if flash_file is not None:
            flash_file.close()


def serve(opts: Options, out: TextIO = sys.stdout, log: TextIO = sys.stderr) -> int:
    """Starts the emulator, prints the start line, runs until stopped."""
    emu = Emulator(opts, log)
    try:
        def _stop(signum: int, frame: Any) -> None:
            emu.stop()

        signal.signal(signal.SIGTERM, _stop)
        signal.signal(signal.SIGINT, _stop)
        print(emu.start_line(), file=out, flush=True)
        emu.run()
        st = emu.stats()
        print(f"rotorlink-sim: stopped at board time {st['board_time_us'] / 1e6:.3f} s after "
              f"{st['wall_s']:.3f} s wall ({st['boots']} boot(s), {st['watchdog_resets']} watchdog "
              "reset(s))", file=log, flush=True)
    finally:
        emu.close()
    return 0


__all__ = ["KINDS", "Emulator", "Options", "serve", "structure_truth"]

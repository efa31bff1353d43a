"""The closed loop through the board: `fly(url, mission, ...)`.

One control step per `period_ms` of *board* time. A step waits until the
board's IMU stream has reached the step's time, feeds every sample stamped
up to the step's cutoff to the estimator in board-time order, asks guidance
for the reference and the controller for a Command, mixes it and sends one
SET_OUTPUTS. Everything that decides the flight comes from board timestamps,
so a run is a function of the board's data.

Lockstep (`lockstep=True`, for the emulator at `--speed max`): the emulator
runs at most `--pace-lead-ms` of board time past the arrival of the host's
last frame (sim/README.md). With the lead set to `lockstep_lead_ms(period)`
(the period less the SET_OUTPUTS frame's time on the 921600 baud link) each
frame lets the emulator run exactly one period and stop, and the host sends
the next frame only once it has that period's data: every frame reaches the
board at a board time fixed by the data alone, and the same seed gives the
same flight, bit for bit (`FlightResult.flight_sha256`). Nothing in it
depends on the wall clock: the step clock starts from the board's own stamp
on a TIMESYNC_REQ (`sync`), every set-up command waits for its ACK (which
the emulator sends only from the run that ends at its stall, so the next
frame lands at the stall), and the wall-clock waits (`lockstep_wait_s`) are
hang guards. `rotorlink.fly.simfly` starts the emulator for it
(`sim_options()` lists its options and why).

Faults end the run safely and are logged (`events.jsonl`): GPS lost (no 3D
fix for `gps_timeout_s`) -> level attitude and a blind descent until the
sonar sees the ground, then a sonar landing; link lost (no telemetry for
`link_timeout_s` wall) -> DISARM attempted, the board's own failsafe does
the rest; the board reporting HOLD/FAILSAFE or disarming on its own -> logged
with its board times, commands stop; the controller raising -> commands stop
(as if it hung) and the host watches the board's failsafe take over (hold,
then failsafe values and disarm), logs those times, then DISARMs.

Outputs in `log_dir`: `flight.csv` (one row per step: board time, phase,
estimate, reference, commands, pulses; deterministic), `timing.csv` (wall
clock per step), `truth.csv` (when a `truth` callable is given, e.g. the
emulator's), `events.jsonl`, `summary.json`, `board.rlog` (every byte the
board sent, `rotorlink decode` reads it) and the plots (rotorlink.fly.plots).
"""

from __future__ import annotations

import bisect
import contextlib
import csv
import gc
import hashlib
import itertools
import json
import logging
import math
import statistics
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, cast

from rotorlink.board import Board, Sample, connect, enum_name
from rotorlink.errors import CommandTimeout, NoBoardAnswer, RotorlinkError
from rotorlink.fly.control import Command, Controller, PidController, Reference
from rotorlink.fly.errors import FlightAborted, FlyError
from rotorlink.fly.estimator import Estimator, EstimatorConfig, State
from rotorlink.fly.guidance import Guidance, GuidanceConfig
from rotorlink.fly.mission import Mission
from rotorlink.fly.mixer import Mixer, load_mixer
from rotorlink.protocol.log import LogWriter

log = logging.getLogger("rotorlink.fly")

LINK_BAUD = 921600
BYTE_NS = 10_000_000_000 // LINK_BAUD
"""Link byte time in ns as the emulator counts it (10 bits per byte, truncated)."""
SONAR_MIN_M = 0.2
"""MB1240 minimum range: nearer targets read 20 cm (MaxBotix MB1240 datasheet,
"range" section; the emulator's model reports them OUT_OF_RANGE at 200 mm)."""
BOARD_PASS_US = 250
"""The firmware's loop pass on the emulator (engine.tick_us): the link is
polled at least once per pass, so a frame is taken at most this long after
its last byte arrived."""
SET_OUTPUTS_WIRE = 25
"""Wire bytes of one SET_OUTPUTS frame (2 + 17 + 4, COBS +1, delimiter)."""


def frame_time_us(nbytes: int) -> int:
    """Board microseconds until the last of `nbytes` host bytes has arrived."""
    return -(-nbytes * BYTE_NS // 1000)


def lockstep_lead_ms(period_ms: float = 20.0) -> str:
    """The emulator's `--pace-lead-ms` for lockstep at `period_ms`."""
    lead_us = round(period_ms * 1000) - frame_time_us(SET_OUTPUTS_WIRE)
    return f"{lead_us / 1000 + 0.0005:.4f}"


@dataclass
class FlyConfig:
    period_ms: float = 20.0
    lockstep: bool = False
    start_at_s: float | None = None
    """Board time to start the mission at (reproducible runs); None: now."""
    preflight_s: float = 1.0
    """Seconds of still data averaged before arming (gyro bias, level, GPS origin)."""
    max_home_offset_m: float = 15.0
    hold_ms: int = 100
    failsafe_ms: int = 300
    gps_timeout_s: float = 1.0
    link_timeout_s: float = 0.5
    """Outside lockstep: no telemetry for this long (wall) is a lost link."""
    lockstep_wait_s: float = 30.0
    """In lockstep the emulator waits for our frame and we for its period's
    data: this long (wall) without it means the emulator is gone. A hang
    guard, not a timing check: generous, because a loaded machine may starve
    the emulator for seconds, which in lockstep only slows the flight."""
    command_timeout_s: float = 3.0
    """ACK wait of the set-up commands (generous: a loaded host or emulator)"""
    max_flight_s: float = 600.0
    arming_sensors: tuple[str, ...] = ("IMU",)
    """CONFIG_ARMING. Not GPS: the board puts a required sensor lost while armed
    into failsafe (board/core/app.c), which would drop the helicopter on a GPS
    loss the host can land through; the host checks the GPS fix before ARM."""
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)


@dataclass
class FlightResult:
    ok: bool
    outcome: str
    log_dir: str
    steps: int
    flight_sha256: str
    events: list[dict[str, Any]]
    timing: dict[str, Any]
    plots: list[str]
    landed_from_home_m: float | None = None
    """Horizontal distance from the mission's home where the flight ended
    (the emulator's true position when a `truth` callable was given, else
    the estimate); None without a single step."""
    height_rms_m: list[float | None] = field(default_factory=list)
    """One per NAV_WAYPOINT, in mission order: RMS of true (else estimated)
    height minus the reference height while holding there; None for a
    waypoint the flight never held at."""
    figures_from: str = "estimate"
    """"truth" or "estimate": where the two figures above come from."""
    truth_final: dict[str, Any] | None = None
    """The emulator's state when the flight ended (with a `truth` callable)."""


LOG_FILES = ("flight.csv", "timing.csv", "truth.csv", "events.jsonl", "summary.json",
             "board.rlog", "track.png", "height.png", "attitude.png")
CSV_COLS = (
    "t_us", "phase", "leg", "north", "east", "down", "vn", "ve", "vd", "roll", "pitch", "yaw",
    "ref_north", "ref_east", "ref_down", "ref_yaw", "ref_roll", "ref_pitch",
    "u_lat", "u_lon", "u_thr", "u_ped", "pwm0", "pwm1", "pwm2", "pwm3", "gps_ok", "sonar_ok",
    "age_imu_us", "age_gps_us", "age_range_us",
)


class _Run:
    def __init__(self, board: Board, mission: Mission, controller: Controller, mixer: Mixer,
                 cfg: FlyConfig, log_dir: Path,
                 truth: Callable[[], dict[str, Any]] | None) -> None:
        self.b = board
        self.m = mission
        self.ctl = controller
        self.mix = mixer
        self.cfg = cfg
        self.dir = log_dir
        self.truth = truth
        self.frame = mission.frame
        self.est = Estimator(cfg.estimator)
        self.gd = Guidance(mission, cfg.guidance)
        self.events: list[dict[str, Any]] = []
        self.rows: list[str] = []
        self.timing_rows: list[str] = []
        self.truth_rows: list[str] = []
        self.pending: list[Sample] = []
        self.newest_imu = -1
        self.last = {"IMU": -1, "GPS": -1, "RANGE": -1}
        self.gps_h0: float | None = None
        self.armed = False
        self.outputs_source = "DISARMED"
        self.failsafe_seen: dict[str, int] = {}
        self.last_cmd_t: int | None = None
        self.t_armed: int | None = None
        self.board_armed = False
        self.frames_lost = False
        """the board reports HOLD/FAILSAFE while we send it outputs"""
        self.commands_stopped = False
        """an OUTPUTS sample after our ARM said armed"""
        self.period_us = round(cfg.period_ms * 1000)
        self.sub = board.subscribe(["IMU", "GPS", "RANGE", "OUTPUTS", "STATUS", "TEXT",
                                    "TIMESYNC"], maxlen=200_000)
        self.sync_token = 0
        self.timesyncs: dict[int, int] = {}
        self.pre: list[tuple[int, str, tuple[float, ...]]] = []
        self.wall_send: list[int] = []
        self.compute_ns: list[int] = []
        self.ages: dict[str, list[int]] = {"IMU": [], "GPS": [], "RANGE": []}
        self.stall_us: int | None = None
        self.lapses = 0
        self.last_pulses: dict[int, int] | None = None
        self.truth_every = 5
        self.bytes_out = 0

    # ----------------------------------------------------------- helpers
    def event(self, t_us: int, kind: str, text: str, **extra: Any) -> None:
        self.events.append({"t_us": t_us, "kind": kind, "text": text, **extra})

    def _pull(self, wait_until: int, timeout_s: float) -> bool:
        """Queue samples until an IMU sample stamped >= wait_until arrived."""
        deadline = time.monotonic() + timeout_s
        while self.newest_imu < wait_until:
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            s = self.sub.get(timeout=min(left, 0.05))
            if s is None:
                continue
            self._queue(s)
        for s in self.sub.drain():
            self._queue(s)
        return True

    def _queue(self, s: Sample) -> None:
        if s.name == "TEXT":
            text = bytes(s.msg.field("text")).decode("utf-8", "replace")
            self.event(self.newest_imu, "board_text", text)
            return
        if s.name == "STATUS":
            return
        if s.name == "TIMESYNC":
            echo = int(s.msg.field("host_time_ns"))
            if echo == self.sync_token:  # not the keep-alives of a stopped controller
                self.timesyncs[echo] = int(s.msg.field("board_time_us"))
            return
        if s.name == "IMU" and s.t_board_us is not None:
            self.newest_imu = max(self.newest_imu, s.t_board_us)
        self.pending.append(s)

    def _send(self, pulses: dict[int, int] | None) -> None:
        """One frame: SET_OUTPUTS, or a TIMESYNC_REQ keep-alive (commands stopped)."""
        before = self.b.transport.bytes_out
        if pulses is None:
            self.b.send("TIMESYNC_REQ", host_time_ns=time.time_ns())
        else:
            self.b.set_outputs(pulses)
        self._note_frames(self.b.transport.bytes_out - before)

    def _note_frames(self, nbytes: int) -> None:
        self._advance(nbytes)
        self.wall_send.append(time.monotonic_ns())

    def _advance(self, nbytes: int) -> None:
        """Lockstep: where the emulator stops after our frame of `nbytes`: one
        lead after its arrival, or after the board time it was read if the
        board is not getting our frames (the board says so: HOLD/FAILSAFE
        while we command; the emulator then drops them, and paces without
        their wire time)."""
        if self.stall_us is not None:
            wire = 0 if self.frames_lost else frame_time_us(nbytes)
            self.stall_us += wire + self._lead_us()

    def _lead_us(self) -> int:
        return self.period_us - frame_time_us(SET_OUTPUTS_WIRE)

    def _command(self, fn: Callable[[], None]) -> None:
        before = self.b.transport.bytes_out
        fn()
        self._advance(self.b.transport.bytes_out - before)

    # ----------------------------------------------------------- sample feed
    def _feed(self, cutoff: int) -> None:
        ready = sorted((s for s in self.pending if (s.t_board_us or 0) <= cutoff),
                       key=lambda s: (s.t_board_us or 0, s.msg.msg_id))
        self.pending = [s for s in self.pending if (s.t_board_us or 0) > cutoff]
        for s in ready:
            t = s.t_board_us or 0
            name = s.name
            m = s.msg
            if name == "IMU":
                a = cast(tuple[float, ...], m.scaled("accel"))
                g = cast(tuple[float, ...], m.scaled("gyro"))
                acc, gyr = (a[0], a[1], a[2]), (g[0], g[1], g[2])
                self.last["IMU"] = t
                if self.gps_h0 is None or not self.armed:
                    self.pre.append((t, "IMU", (*acc, *gyr)))
                self.est.imu(t, acc, gyr)
            elif name == "GPS":
                fix = m.field("fix_type") >= 3 and m.field("flags") & 1
                if fix:
                    self.last["GPS"] = t
                    lat, lon, h = (_scalar(m, f) for f in ("lat", "lon", "height"))
                    n, e, _ = self.frame.to_ned(lat, lon)
                    vel = (_scalar(m, "vel_n"), _scalar(m, "vel_e"), _scalar(m, "vel_d"))
                    if not self.armed:
                        self.pre.append((t, "GPS", (n, e, h, float(m.field("source")))))
                    if self.gps_h0 is not None:
                        self.est.gps(t, (n, e, -(h - self.gps_h0)), vel)
                elif self.gps_h0 is not None:
                    self.est.gps(t, None, None)
            elif name == "RANGE":
                status = m.field("status")
                dist = _scalar(m, "distance")
                ok = status == 0
                # OUT_OF_RANGE at the minimum range: nearer than the sonar can see
                low = status == 1 and dist <= SONAR_MIN_M
                if ok:
                    self.last["RANGE"] = t
                self.est.sonar(t, dist if ok or low else None, below_min=low)
            elif name == "OUTPUTS":
                self._outputs(t, m)

    def _outputs(self, t: int, m: Any) -> None:
        src = enum_name("output_source", m.field("source"))
        armed = bool(m.field("armed"))
        if not self.board_armed:
            # Until the board itself reports armed, its OUTPUTS describe the time
            # before our ARM reached it (the ARM's ACK may come well after the
            # step that sent it, in board time): nothing it did on its own yet.
            self.outputs_source = src
            self.board_armed = self.armed and armed
            return
        if src != self.outputs_source:
            self.event(t, "board_outputs", f"board output source {self.outputs_source} -> {src}"
                       + (f", {(t - self.last_cmd_t) / 1000:.0f} ms after the last command was "
                          "sent" if self.last_cmd_t is not None else ""),
                       source=src, pulses=list(m.field("pulse_us")), armed=armed)
            if src in ("HOLD", "FAILSAFE") and src not in self.failsafe_seen:
                self.failsafe_seen[src] = t
            self.frames_lost = src in ("HOLD", "FAILSAFE") and not self.commands_stopped
            self.outputs_source = src
        if self.armed and not armed and "disarmed" not in self.failsafe_seen:
            self.failsafe_seen["disarmed"] = t

    # ----------------------------------------------------------- phases
    def setup(self) -> None:
        b, cfg = self.b, self.cfg
        b.configure_failsafe(cfg.hold_ms, cfg.failsafe_ms)
        for ch in self.mix.channels:
            b.configure_output(ch.channel, ch.kind.upper(), ch.min_us, ch.max_us, ch.neutral_us,
                               ch.failsafe_us, ch.disarmed_us)
        b.configure_output_rate(0, self.mix.output_rate_hz)
        for name, hz in (("IMU", 1000), ("GPS", 10), ("RANGE", 20), ("OUTPUTS", 50),
                         ("STATUS", 10), ("RPM", 0), ("LOADCELL", 0), ("RC_INPUT", 0),
                         ("POWER", 0)):
            b.configure_stream(name, hz)
        b.configure_arming(cfg.arming_sensors)

    def sync(self, pulses: dict[int, int] | None = None) -> int:
        """Start the step clock; returns the first step's board time.

        Outside lockstep: one SET_OUTPUTS (`pulses`, default the disarmed
        values), then the first step is one period after the newest IMU
        sample. In lockstep: one TIMESYNC_REQ. The board stamps the board
        time it took the request (at most one 250 us pass after its last
        byte arrived), and the emulator, paced on our frames, stops one lead
        after that arrival: the stall is known from board data alone, never
        from how long the line stayed quiet on the wall clock."""
        if not self.cfg.lockstep:
            self._send(pulses if pulses is not None else self.mix.disarmed())
            if not self._pull(0, self._wait_s()):
                raise FlightAborted("link_lost",
                                    "no IMU data from the board (is the IMU stream on?)")
            return self.newest_imu + self.period_us
        self.sync_token += 1
        token = self.sync_token
        before = self.b.transport.bytes_out
        self.b.send("TIMESYNC_REQ", host_time_ns=token)
        self.wall_send.append(time.monotonic_ns())
        self.bytes_out += self.b.transport.bytes_out - before
        deadline = time.monotonic() + self._wait_s()
        while token not in self.timesyncs:
            left = deadline - time.monotonic()
            if left <= 0:
                raise FlightAborted("link_lost", f"no TIMESYNC answer from the board in "
                                    f"{self._wait_s():.0f} s (wall)")
            s = self.sub.get(timeout=min(left, 0.05))
            if s is not None:
                self._queue(s)
        took = self.timesyncs.pop(token)
        self.stall_us = took - BOARD_PASS_US + self._lead_us()
        # that stall's data (the emulator runs to it in one call after taking the frame)
        if not self._pull(self.stall_us - 3000, self._wait_s()):
            raise FlightAborted("link_lost", "no IMU data from the board (is the IMU stream on?)")
        return self.stall_us

    def _wait_s(self) -> float:
        return self.cfg.lockstep_wait_s if self.cfg.lockstep else max(self.cfg.link_timeout_s,
                                                                       2.0)

    def run(self) -> FlightResult:
        cfg = self.cfg
        self.setup()
        t_step = self.sync()
        lock = cfg.lockstep
        start_at = None if cfg.start_at_s is None else int(cfg.start_at_s * 1e6)
        if start_at is not None and t_step > start_at:
            self.event(t_step, "late_start", f"board time {t_step / 1e6:.3f} s is already past "
                       f"--start-at {cfg.start_at_s} s: starting now (not reproducible)")
            start_at = None
        outcome = "incomplete"
        stopped_at: int | None = None  # controller stopped (exception)
        state = State()
        flying = False
        t_fly0 = 0
        dt = self.period_us / 1e6
        k = 0
        missed = 0
        try:
            while True:
                if lock:
                    assert self.stall_us is not None
                    t_step = self.stall_us
                    # wait for the stall's lower bound: a frame the emulator drops (a link
                    # fault) paces board time from when it was read, without its wire time
                    wait_until = t_step - 3000 - frame_time_us(SET_OUTPUTS_WIRE)
                    cutoff = t_step - 4000
                    timeout = cfg.lockstep_wait_s
                else:
                    # the same margins: an emulator paced on our frames stops one lead
                    # after the last one, and the newest bytes may still be on the wire
                    wait_until, cutoff = t_step - 3000, t_step - 4000
                    timeout = cfg.link_timeout_s
                got = self._pull(wait_until, timeout)
                lapse = None
                if lock and not got and self.newest_imu > t_step - self.period_us:
                    lapse = "stopped short of"
                elif lock and got and self.newest_imu > t_step + 2000:
                    lapse = "ran past"
                if lapse is not None:
                    # the emulator's pacing gave up waiting for us (its --pace-wait-s, wall)
                    # and ran free for a while: its stall is no longer where we expect it
                    self.lapses += 1
                    self.event(t_step, "lockstep_lapse", f"the emulator {lapse} board time "
                               f"{t_step / 1e6:.3f} s (newest sample {self.newest_imu / 1e6:.3f} "
                               "s): its pacing stopped waiting for the host; re-synchronising, "
                               "this run is not reproducible")
                    self.pending = [s for s in self.pending if (s.t_board_us or 0) > cutoff]
                    self.stall_us = None
                    self.stall_us = self.sync(self.last_pulses)
                    continue
                if not got:
                    self.event(t_step, "link_lost", f"no telemetry for {timeout:.1f} s (wall) "
                               f"waiting for board time {wait_until / 1e6:.3f} s; newest sample "
                               f"{self.newest_imu / 1e6:.3f} s")
                    outcome = "link_lost"
                    with contextlib.suppress(RotorlinkError):
                        self.b.disarm(timeout=0.3)
                    break
                if not lock and self.newest_imu >= t_step + self.period_us:
                    late = (self.newest_imu - t_step) // self.period_us
                    missed += late
                    t_step += late * self.period_us
                    cutoff = t_step - 4000
                c0 = time.monotonic_ns()
                self._feed(cutoff)
                # --- board-side safety reports
                if flying and stopped_at is None and (
                        "FAILSAFE" in self.failsafe_seen or "disarmed" in self.failsafe_seen):
                    what = ", ".join(f"{k2} at {v / 1e6:.3f} s" for k2, v in
                                     sorted(self.failsafe_seen.items(), key=lambda kv: kv[1]))
                    self.event(cutoff, "board_failsafe", f"the board took over the outputs: "
                               f"{what}; commands stopped", **self.failsafe_seen)
                    outcome = "board_failsafe"
                    with contextlib.suppress(RotorlinkError):
                        self.b.disarm(timeout=0.3)
                    break
                if stopped_at is not None:
                    if "disarmed" in self.failsafe_seen or cutoff - stopped_at > 3_000_000:
                        self.event(cutoff, "controller_stopped_result",
                                   "after the controller stopped, the board: " + ", ".join(
                                       f"{k2} {(v - stopped_at) / 1000:.0f} ms after the last "
                                       "command" for k2, v in sorted(self.failsafe_seen.items(),
                                                                     key=lambda kv: kv[1])),
                                   **{f"{k2}_after_ms": (v - stopped_at) / 1000
                                      for k2, v in self.failsafe_seen.items()})
                        with contextlib.suppress(RotorlinkError):
                            self.b.disarm(timeout=0.3)
                        break
                    self._send(None)
                    if lock:
                        assert self.stall_us is not None
                    k += 1
                    if not lock:
                        t_step += self.period_us
                    continue
                state = self.est.state(cutoff)
                # --- mission phases
                if not flying:
                    if start_at is not None and cutoff < start_at:
                        self._step_idle(cutoff, state)
                        k += 1
                        if not lock:
                            t_step += self.period_us
                        continue
                    if not self._preflight_ok(cutoff):
                        if cutoff > (start_at or 0) + 30_000_000:
                            raise FlightAborted("no_gps", "no 3D GPS fix within 30 s")
                        self._step_idle(cutoff, state)
                        k += 1
                        if not lock:
                            t_step += self.period_us
                        continue
                    self._level(cutoff)
                    state = self.est.state(cutoff)
                    if not lock:
                        self._send(self.mix.disarmed())  # a fresh frame: ARM needs a live link
                    self._command(self.b.arm)
                    self.armed = True
                    self.t_armed = max(self.newest_imu, cutoff)
                    self.event(cutoff, "armed", "armed; spooling up")
                    self.gd.start(cutoff, state)
                    flying = True
                    t_fly0 = cutoff
                    if lock:
                        continue  # the ARM frame moved the emulator on: re-sync to it
                # --- fly
                if (self.gd.phase.name not in ("land", "done") and self.last["GPS"] >= 0
                        and cutoff - self.last["GPS"] > cfg.gps_timeout_s * 1e6
                        and "gps_lost" not in {e["kind"] for e in self.events}):
                    self.event(cutoff, "gps_lost", f"no 3D GPS fix since "
                               f"{self.last['GPS'] / 1e6:.3f} s: levelling and landing "
                               "(blind descent until the sonar sees the ground)")
                    self.gd.phase.name = "land"
                    self.est.gps_ok = False
                    state.gps_ok = False
                    outcome = "gps_lost"
                ref = self.gd.update(cutoff, state, dt)
                for t_ev, kind, text in self.gd.events:
                    self.event(t_ev, kind, text)
                self.gd.events.clear()
                if self.gd.phase.name == "done":
                    if outcome == "incomplete":
                        outcome = "completed"
                    self._send({ch: self.mix.disarmed()[ch] for ch in self.mix.motors}
                               | self._servo_neutral())
                    self._command(self.b.disarm)
                    self.armed = False
                    self.event(cutoff, "disarmed", "motors stopped and disarmed")
                    break
                if outcome == "gps_lost" and not state.sonar_ok:
                    ref = Reference(state.north, state.east, state.down, 0.0, 0.0,
                                    cfg.guidance.sink_mps, ref.yaw, "blind")
                if cutoff - t_fly0 > cfg.max_flight_s * 1e6:
                    raise FlightAborted("timeout", f"mission not done after {cfg.max_flight_s} s")
                try:
                    cmd = self.ctl.update(state, ref, dt)
                    pulses = self.mix.pulses(_finite(cmd))
                except Exception as exc:  # a user's controller: any failure stops it
                    self.event(cutoff, "controller_error", f"controller raised "
                               f"{type(exc).__name__}: {exc}; commands stopped, watching the "
                               "board's failsafe", traceback=traceback.format_exc(limit=4))
                    outcome = "controller_error"
                    stopped_at = self.last_cmd_t if self.last_cmd_t is not None else cutoff
                    self.commands_stopped = True
                    self._send(None)
                    continue
                self.compute_ns.append(time.monotonic_ns() - c0)
                self._send(pulses)
                self.last_pulses = pulses
                self.last_cmd_t = t_step
                self._record(cutoff, state, ref, cmd, pulses, t_step)
                k += 1
                if not lock:
                    t_step += self.period_us
        except FlightAborted as exc:
            self.event(t_step, exc.reason, str(exc))
            outcome = exc.reason
            with contextlib.suppress(RotorlinkError):
                self.b.disarm(timeout=0.3)
        except RotorlinkError as exc:
            self.event(t_step, "link_lost", f"{type(exc).__name__}: {exc}")
            outcome = "link_lost"
        finally:
            self.sub.close()
        self.timing = self._timing(missed)
        return self._finish(outcome)

    def _servo_neutral(self) -> dict[int, int]:
        return {ch.channel: ch.neutral_us for ch in self.mix.channels if ch.kind == "servo"}

    def _step_idle(self, cutoff: int, state: State) -> None:
        self._send(self.mix.disarmed())

    def _preflight_ok(self, cutoff: int) -> bool:
        w0 = cutoff - int(self.cfg.preflight_s * 1e6)
        self.pre = [p for p in self.pre if p[0] > w0 - 1_000_000]
        imu = [p for p in self.pre if p[1] == "IMU" and p[0] > w0]
        gps = [p for p in self.pre if p[1] == "GPS" and p[0] > w0]
        # a receiver still being configured answers NMEA first (heights above mean
        # sea level), then UBX (above the ellipsoid): average only a settled one
        sources = {p[2][3] for p in self.pre if p[1] == "GPS"}
        return (len(imu) > 100 and len(gps) >= 0.8 * self.cfg.preflight_s * 10
                and len(sources) == 1 and self.pre[0][0] <= w0)

    def _level(self, cutoff: int) -> None:
        w0 = cutoff - int(self.cfg.preflight_s * 1e6)
        imu = [p[2] for p in self.pre if p[1] == "IMU" and p[0] > w0]
        gps = [p[2][:3] for p in self.pre if p[1] == "GPS" and p[0] > w0]
        acc = tuple(statistics.fmean(v[i] for v in imu) for i in range(3))
        gyr = tuple(statistics.fmean(v[i] for v in imu) for i in range(3, 6))
        n, e, h = (statistics.fmean(v[i] for v in gps) for i in range(3))
        off = math.hypot(n, e)
        if off > self.cfg.max_home_offset_m:
            raise FlightAborted("not_at_home", f"the vehicle is {off:.1f} m from the mission's "
                                f"home (limit {self.cfg.max_home_offset_m:g} m): wrong mission "
                                "or GPS not settled")
        # On the ground at home: position 0, and what the GPS says is its error.
        # Height: against the mission's home altitude (the GPS's height above the
        # ellipsoid, the emulator's site.height), so the GPS error state is the
        # receiver's error, which wanders around zero; a home altitude that is
        # off by more than 3 sigma (e.g. given above mean sea level) falls back
        # to the GPS's own mean at rest.
        dh = h - self.m.home_alt
        if abs(dh) <= 3 * self.cfg.estimator.gps_v_sigma:
            self.gps_h0 = self.m.home_alt
            datum = f"home altitude {self.m.home_alt:.2f} m (GPS reads {dh:+.2f} m)"
        else:
            self.gps_h0 = h
            dh = 0.0
            datum = (f"GPS mean {h:.2f} m (the mission's home altitude {self.m.home_alt:.2f} m "
                     "is too far off to be the GPS's)")
        self.est.level(cutoff, (acc[0], acc[1], acc[2]), (gyr[0], gyr[1], gyr[2]), (0.0, 0.0, 0.0))
        for axis, b0 in zip(self.est.axes, (n, e, -dh), strict=True):
            axis.x[2] = b0
            axis.P[2][2] = 0.05
        self.event(cutoff, "preflight", f"levelled: gyro bias {[round(g, 5) for g in gyr]} rad/s; "
                   f"GPS {off:.2f} m from home; height datum {datum}")
        self.pre.clear()

    def _record(self, t: int, s: State, ref: Reference, cmd: Command,
                pulses: dict[int, int], t_step: int) -> None:
        # age of the newest sample of each sensor the step used, at the step's
        # board time (in lockstep: when its command reaches the board)
        ages = {k: (t_step - v if v >= 0 else -1) for k, v in self.last.items()}
        if not s.sonar_ok:
            ages["RANGE"] = -1
        for k2, v in ages.items():
            if v >= 0:
                self.ages[k2].append(v)
        p = [pulses.get(i, 0) for i in range(4)]
        self.rows.append(",".join([
            str(t), self.gd.phase.name, str(self.gd.phase.leg),
            *(f"{x:.4f}" for x in (s.north, s.east, s.down, s.vn, s.ve, s.vd)),
            *(f"{x:.5f}" for x in (s.roll, s.pitch, s.yaw)),
            *(f"{x:.4f}" for x in (ref.north, ref.east, ref.down)),
            *(f"{x:.5f}" for x in (ref.yaw, *getattr(self.ctl, "attitude_ref", (math.nan,) * 2))),
            *(f"{x:.5f}" for x in (cmd.u_lat, cmd.u_lon, cmd.u_thr, cmd.u_ped)),
            *(str(x) for x in p), str(int(s.gps_ok)), str(int(s.sonar_ok)),
            str(ages["IMU"]), str(ages["GPS"]), str(ages["RANGE"])]))
        if self.truth is not None and len(self.rows) % self.truth_every == 1:
            tr = self.truth()
            pos, att = tr["position"], tr["attitude"]
            self.truth_rows.append(",".join([str(t), str(tr["t_us"]),
                                             *(f"{x:.4f}" for x in pos),
                                             *(f"{x:.5f}" for x in att),
                                             str(int(tr["on_ground"]))]))

    def _timing(self, missed: int) -> dict[str, Any]:
        ws = self.wall_send
        periods = [(b - a) / 1e6 for a, b in itertools.pairwise(ws)]
        out: dict[str, Any] = {
            "steps": len(self.rows),
            "board_period_ms": self.period_us / 1000,
            "board_rate_hz": 1e6 / self.period_us,
            "missed_steps": missed,
            "lockstep": self.cfg.lockstep,
            "lockstep_lapses": self.lapses,
        }
        if periods:
            ps = sorted(periods)
            out["wall_period_ms"] = {"mean": statistics.fmean(ps), "std": statistics.pstdev(ps),
                                     "p50": ps[len(ps) // 2], "p99": ps[int(len(ps) * 0.99)],
                                     "max": ps[-1]}
            out["wall_rate_hz"] = 1000 / statistics.fmean(ps)
        if self.compute_ns:
            cs = sorted(self.compute_ns)
            out["compute_us"] = {"p50": cs[len(cs) // 2] / 1000,
                                 "p99": cs[int(len(cs) * 0.99)] / 1000, "max": cs[-1] / 1000}
        for k2, v in self.ages.items():
            if v:
                sv = sorted(v)
                out[f"age_{k2.lower()}_ms"] = {"mean": statistics.fmean(sv) / 1000,
                                               "p99": sv[int(len(sv) * 0.99)] / 1000,
                                               "max": sv[-1] / 1000}
        return out

    def _finish(self, outcome: str) -> FlightResult:
        d = self.dir
        text = ",".join(CSV_COLS) + "\n" + "\n".join(self.rows) + "\n"
        (d / "flight.csv").write_text(text)
        digest = hashlib.sha256(text.encode()).hexdigest()
        ws = self.wall_send
        (d / "timing.csv").write_text("wall_send_ns\n" + "\n".join(str(w - ws[0]) for w in ws)
                                      + "\n" if ws else "wall_send_ns\n")
        if self.truth_rows:
            (d / "truth.csv").write_text("t_us,truth_t_us,north,east,down,roll,pitch,yaw,"
                                         "on_ground\n" + "\n".join(self.truth_rows) + "\n")
        with open(d / "events.jsonl", "w") as f:
            for e in self.events:
                f.write(json.dumps(strict_json(e), allow_nan=False) + "\n")
        final = None
        if self.truth is not None:
            with contextlib.suppress(Exception):  # an emulator already gone: no final state
                final = self.truth()
        figures = flight_figures(self.m, _read_rows(d / "flight.csv"),
                                 _read_rows(d / "truth.csv") if self.truth_rows else None, final)
        from rotorlink.fly.plots import plot_flight
        plots = plot_flight(d, self.m)
        result = FlightResult(outcome == "completed", outcome, str(d), len(self.rows), digest,
                              self.events, self.timing, plots,
                              landed_from_home_m=figures["landed_from_home_m"],
                              height_rms_m=figures["height_rms_m"],
                              figures_from=figures["figures_from"], truth_final=final)
        (d / "summary.json").write_text(json.dumps(strict_json(asdict(result)), indent=1,
                                                   allow_nan=False))
        return result


def strict_json(obj: Any) -> Any:
    """`obj` for strict JSON: a non-finite number becomes None (null)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    return obj


def _read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def flight_figures(mission: Mission, flight: Sequence[dict[str, str]],
                   truth: Sequence[dict[str, str]] | None = None,
                   final: dict[str, Any] | None = None) -> dict[str, Any]:
    """The flight's two figures from its log rows (`flight.csv`, `truth.csv`
    as dicts): `landed_from_home_m` and `height_rms_m` (one per NAV_WAYPOINT;
    a settled hold: the rows whose step and the next step both hold there),
    and `figures_from` ("truth" when the emulator's truth is given)."""
    waypoints = [str(i) for i, leg in enumerate(mission.legs) if leg.command == "NAV_WAYPOINT"]
    errs: dict[str, list[float]] = {w: [] for w in waypoints}
    times = [int(r["t_us"]) for r in flight]

    def holding(i: int) -> str | None:
        r = flight[i]
        nxt = flight[min(i + 1, len(flight) - 1)]
        return r["leg"] if r["phase"] == "hold" and nxt["phase"] == "hold" else None

    if truth:
        for t in truth:
            # the step in force at the truth's own board time (the emulator may be ahead)
            i = bisect.bisect_right(times, int(t["truth_t_us"])) - 1
            leg = holding(i) if i >= 0 else None
            if leg in errs:
                errs[leg].append(float(flight[i]["ref_down"]) - float(t["down"]))
    else:
        for i, r in enumerate(flight):
            leg = holding(i)
            if leg in errs:
                errs[leg].append(float(r["ref_down"]) - float(r["down"]))
    rms = [math.sqrt(math.fsum(e * e for e in v) / len(v)) if v else None
           for v in (errs[w] for w in waypoints)]
    landed: float | None = None
    if final is not None:
        landed = math.hypot(final["position"][0], final["position"][1])
    elif truth:
        landed = math.hypot(float(truth[-1]["north"]), float(truth[-1]["east"]))
    elif flight:
        landed = math.hypot(float(flight[-1]["north"]), float(flight[-1]["east"]))
    return {"landed_from_home_m": landed, "height_rms_m": rms,
            "figures_from": "truth" if (truth or final is not None) else "estimate"}


def _connect(url: str, cfg: FlyConfig, attempts: int = 3) -> Board:
    """connect(), again on a failed handshake: an emulator at --speed max that
    ran ahead while the host was slow to answer its HELLO buries the replies
    under megabytes of telemetry in the socket; a new connection starts clean."""
    for attempt in range(attempts):
        try:
            if cfg.lockstep:
                # an emulator that waits for us: every wait is a hang guard only
                return connect(url, timeout=max(cfg.command_timeout_s, cfg.lockstep_wait_s),
                               sync_interval=1e9, link_timeout=cfg.lockstep_wait_s)
            return connect(url, timeout=cfg.command_timeout_s, sync_interval=1e9,
                           link_timeout=max(2.0, cfg.link_timeout_s * 4))
        except (NoBoardAnswer, CommandTimeout) as exc:
            if attempt == attempts - 1:
                raise
            log.warning("handshake with %s failed (%s); connecting again", url, exc)
    raise AssertionError("unreachable")


def _scalar(m: Any, name: str) -> float:
    return float(cast(float, m.scaled(name)))


def _finite(cmd: Command) -> Command:
    vals = (cmd.u_lat, cmd.u_lon, cmd.u_thr, cmd.u_ped)
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals):
        raise FlyError(f"controller returned a non-finite command {cmd}")
    return Command(*(float(v) for v in vals))


def fly(url: str, mission: Mission, log_dir: str | Path, *, controller: Controller | None = None,
        mixer: Mixer | None = None, config: FlyConfig | None = None,
        truth: Callable[[], dict[str, Any]] | None = None,
        overwrite: bool = False, forward_to: Sequence[str] = (),
        forward_format: str = "raw") -> FlightResult:
    """Fly `mission` through the board at `url`; writes the log into `log_dir`
    (refused if it holds a previous flight, unless `overwrite`). `forward_to`
    (HOST:PORT destinations) also sends the board's telemetry to a second PC
    through `rotorlink.forward`, one-way, for the whole flight."""
    cfg = config or FlyConfig()
    d = Path(log_dir)
    d.mkdir(parents=True, exist_ok=True)
    old = [d / n for n in LOG_FILES if (d / n).exists()]
    if old and not overwrite:
        raise FlyError(f"{d} already holds a flight log ({old[0].name}); choose another "
                       "directory or overwrite it (--force)")
    for p in old:
        p.unlink()
    board = _connect(url, cfg)
    writer = LogWriter(d / "board.rlog")
    forwarder = None
    if forward_to:
        from rotorlink.forward import attach

        forwarder = attach(board, list(forward_to), forward_format)
    # a full collection of the sample objects can stall the loop for longer than
    # the emulator's pacing waits (0.25 s wall): collect before, not during
    gc.collect()
    gc.freeze()
    gc_was = gc.isenabled()
    gc.disable()
    try:
        board.add_tap(lambda data, t_ns: writer.write(data, t_ns), frames=False)
        run = _Run(board, mission, controller or PidController(), mixer or load_mixer(), cfg, d,
                   truth)
        return run.run()
    finally:
        if gc_was:
            gc.enable()
        gc.unfreeze()
        if forwarder is not None:
            forwarder.close()
        board.close()
        writer.close()

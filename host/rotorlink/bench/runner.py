"""The bench runner: runs a validated `Profile` on a `rotorlink.Board`.

Everything is timed by the board's own timestamps: each LOADCELL sample
(80 Hz, the HX711's rate) is one bench sample; it advances the schedule,
feeds the steady-state detector, is checked against every limit and written
to the CSV, and answers with one SET_OUTPUTS (so the stream never stops while
armed, and the board's link-loss failsafe backs the host up). There is no
wall-clock sleep: a run on the emulator at any speed is the same run. The
only wall-clock figure is the link watchdog (`link_timeout_s` of link time
without a sample: the link is lost; time in which bytes waited unread, or
in which this process did not run, does not count, and the Board's own
watchdog may say so first).

Order of a run: configure outputs (ESCs as MOTOR with the profile's max
throttle as the channel's max, so the board clamps too), RPM, streams ->
the confirmation -> a zero-throttle bracket disarmed (load-cell zero and the
reference voltage) -> ARM -> each segment followed by a zero bracket (drift
correction) -> DISARM. On a limit breach, a stalled or silent RPM sensor
while commanded, a lost link, Ctrl-C or any error: throttle to zero at once,
DISARM, record the spin-down for `tail_s`, write the summary, raise
`RunAborted` (its `.result` holds the paths and the figures).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rotorlink import jsonutil
from rotorlink.bench.calibration import (
    Calibration,
    SampleWait,
    quiet_streams,
    timesync_keepalive,
)
from rotorlink.bench.errors import BenchError, RunAborted
from rotorlink.bench.profile import Profile, Rotor, Segment, Settle
from rotorlink.bench.record import (
    BracketStat,
    Row,
    RunWriter,
    bracket_stat,
    check_output_path,
    zero_agreement,
)
from rotorlink.board import enum_name
from rotorlink.errors import RotorlinkError

STREAMS = {"LOADCELL": 80, "RPM": 200, "POWER": 100, "OUTPUTS": 400, "STATUS": 10}
"""Telemetry rates a run sets (Hz). LOADCELL at the HX711's 80 Hz is the sample clock."""


GAP_S = 0.1
"""Board seconds without a LOADCELL sample while armed that count as a lost
link (the board's own hold stage starts at 100 ms)."""
FRESH_S = 0.05
"""Board seconds within which OUTPUTS (400 Hz) and RPM (200 Hz) must have
reported for a load sample to count as taken at rest."""
ARM_SHOW_S = 0.5
"""Board seconds of OUTPUTS received after ARM's ACK within which one must
say armed (more than the board's transmit queue can hold)."""


@dataclass
class Progress:
    """What a progress display shows, updated every sample."""

    label: str
    t_board_s: float
    time_left_s: float
    throttle: dict[str, float]
    thrust: float
    torque: float
    rpm: dict[str, float]
    voltage: float
    current: float
    margins: dict[str, float]
    """limit name -> remaining fraction of the limit (1 = idle, 0 = at the limit)."""
    rows: int


@dataclass
class RunResult:
    csv_path: Path
    summary_path: Path
    rows: int
    settle: list[dict[str, Any]]
    summary: dict[str, Any]
    aborted: dict[str, Any] | None = None
    zero_check: dict[str, Any] | None = None
    """record.zero_agreement of the brackets (None with fewer than two);
    `zero_check["ok"]` False: the brackets disagree, the fit will refuse."""

    @property
    def zero_ok(self) -> bool:
        return self.zero_check is None or bool(self.zero_check["ok"])


VIBRATION_WINDOW_S = 0.25


class VibrationMeter:
    """RMS of the acceleration magnitude about its mean over the last
    VIBRATION_WINDOW_S of 1 kHz samples: gravity and a steady tilt cancel,
    what the rotor shakes does not."""

    def __init__(self, samples: int = int(VIBRATION_WINDOW_S * 1000)) -> None:
        self._win: deque[float] = deque(maxlen=samples)
        self._sum = 0.0
        self._sumsq = 0.0

    def add(self, ax: float, ay: float, az: float) -> None:
        m = math.sqrt(ax * ax + ay * ay + az * az)
        if len(self._win) == self._win.maxlen:
            old = self._win[0]
            self._sum -= old
            self._sumsq -= old * old
        self._win.append(m)
        self._sum += m
        self._sumsq += m * m

    def rms(self) -> float:
        """0 until the window is full (no verdict on a few samples)."""
        n = len(self._win)
        if n < (self._win.maxlen or 1):
            return 0.0
        mean = self._sum / n
        return math.sqrt(max(0.0, self._sumsq / n - mean * mean))


@dataclass
class _State:
    rpm: list[float] = field(default_factory=lambda: [0.0, 0.0])
    rpm_stale: int = 3
    rpm_t: float = -1.0
    voltage: float = math.nan
    current: float = 0.0
    outputs: tuple[int, ...] = ()
    outputs_t: float = -1.0
    armed: bool = False
    thrust: float = 0.0
    torque: float = 0.0
    vibration: float = 0.0


class _Abort(Exception):
    def __init__(self, reason: str, detail: str, extra: dict[str, Any] | None = None) -> None:
        super().__init__(detail)
        self.reason = reason
        self.detail = detail
        self.extra = extra or {}


def _iso() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


class _Schedule:
    """The profile as tasks, advanced by board time: zero brackets around
    the segments; inside a step or grid, settle then sample per point."""

    def __init__(self, profile: Profile) -> None:
        self.profile = profile
        self.tasks: list[tuple[str, Segment | None, int]] = []
        if profile.run.zero_s > 0:
            self.tasks.append(("zero", None, -1))
        for i, s in enumerate(profile.segments):
            self.tasks.append(("seg", s, i))
            if profile.run.zero_s > 0:
                self.tasks.append(("zero", None, -1))
        self.k = 0
        self.t0: float | None = None
        self.point = 0
        self.phase = ""
        self.phase_t0 = 0.0
        self.window: deque[tuple[float, float, tuple[float, ...]]] = deque()
        self.settle_log: list[dict[str, Any]] = []
        self.settled = False
        self.profile_settle = profile.settle

    @property
    def done(self) -> bool:
        return self.k >= len(self.tasks)

    def current(self) -> tuple[str, Segment | None, int]:
        return self.tasks[self.k]

    def next_task(self, t: float) -> None:
        self.k += 1
        self.t0 = t
        self.point = 0
        self.phase = ""
        self.window.clear()

    def time_left(self, t: float) -> float:
        left = 0.0
        for j in range(self.k, len(self.tasks)):
            kind, seg, _ = self.tasks[j]
            # a bracket: spin-down (the RPM input's 0.5 s timeout), the rest window, the zero
            d = (self.profile.run.zero_s + self.profile.settle.window_s + 0.5 if kind == "zero"
                 else seg.board_seconds())  # type: ignore[union-attr]
            if j == self.k and self.t0 is not None:
                d = max(0.0, d - (t - self.t0))
            left += d
        return left

    def command(self, t: float, thrust: float, rpm: dict[str, float]
                ) -> tuple[dict[str, float], dict[str, float], int, int, str] | None:
        """Throttle (%) and pitch per rotor for a sample at board time `t`,
        with segment id, step id and phase; None when the profile is done."""
        while not self.done:
            kind, seg, si = self.current()
            if self.t0 is None:
                self.t0 = t
            el = t - self.t0
            if kind == "zero":
                # the runner's _Bracket decides when the zero is measured
                return {}, {}, si, 0, "bracket"
            assert seg is not None
            if seg.kind in ("step", "grid"):
                out = self._point(seg, si, t, thrust, rpm)
                if out is not None:
                    return out
                self.next_task(t)
                continue
            if seg.kind == "ramp":
                total = seg.duration_s * (2 if seg.up_and_down else 1)
                if el >= total:
                    self.next_task(t)
                    continue
                a, b = seg.ramp_from, seg.ramp_to
                if el < seg.duration_s:
                    v, ph, step = a + (b - a) * el / seg.duration_s, "ramp_up", 0
                else:
                    v, ph, step = b + (a - b) * (el - seg.duration_s) / seg.duration_s, \
                        "ramp_down", 1
                return {r: v for r in seg.rotors}, dict(seg.pitch), si, step, ph
            if el >= seg.duration_s:
                self.next_task(t)
                continue
            return {r: seg.hold_throttle for r in seg.rotors}, dict(seg.pitch), si, 0, "hold"
        return None

    def _point(self, seg: Segment, si: int, t: float, thrust: float, rpm: dict[str, float]
               ) -> tuple[dict[str, float], dict[str, float], int, int, str] | None:
        while self.point < len(seg.points):
            pt = seg.points[self.point]
            if self.phase == "":
                self.phase, self.phase_t0 = "settle", t
                self.window.clear()
                self.settled = False
            if self.phase == "settle":
                active = tuple(rpm.get(r, 0.0) for r in pt.throttle)
                self.window.append((t, thrust, active))
                st = seg.settle
                if self._steady(st, t) or t - self.phase_t0 >= st.timeout_s:
                    ok = self._steady(st, t)
                    self.settle_log.append({
                        "segment": si, "step": self.point, "throttle": dict(pt.throttle),
                        "pitch": dict(pt.pitch), "settled": ok,
                        "settle_s": round(t - self.phase_t0, 6) if ok else None,
                        "timeout_s": st.timeout_s})
                    self.settled = ok
                    self.phase, self.phase_t0 = "sample", t
                else:
                    return dict(pt.throttle), dict(pt.pitch), si, self.point, "settle"
            if self.phase == "sample":
                if t - self.phase_t0 < seg.sample_s:
                    return dict(pt.throttle), dict(pt.pitch), si, self.point, "sample"
                self.point += 1
                self.phase = ""
        return None

    def _steady(self, st: Settle, t: float) -> bool:
        w = self.window
        while w and w[0][0] < t - st.window_s:
            w.popleft()
        if not w or t - self.phase_t0 < st.window_s or len(w) < 6:
            return False
        mid = t - st.window_s / 2
        first = [x for x in w if x[0] < mid]
        second = [x for x in w if x[0] >= mid]
        if len(first) < 3 or len(second) < 3:
            return False

        def mean(vals: list[float]) -> float:
            return sum(vals) / len(vals)

        a, b = mean([x[1] for x in first]), mean([x[1] for x in second])
        if abs(b - a) > max(st.tolerance * abs(b), st.thrust_abs_n):
            return False
        for i in range(len(w[0][2])):
            a, b = mean([x[2][i] for x in first]), mean([x[2][i] for x in second])
            if abs(b - a) > max(st.tolerance * abs(b), st.rpm_abs):
                return False
        return True


class _Bracket:
    """One zero-throttle bracket. Its zero is measured only at rest: every
    rotor below `run.rest_rpm`, every ESC at its zero value in the board's
    own OUTPUTS, both fresh, and the thrust steady over `settle.window_s`
    (a stop command that reaches the board late keeps the rotor turning,
    and a zero read then would scale every point of the run). Rest lost
    during the zero: the readings so far are discarded (kept in the CSV as
    `spindown`) and the wait starts again. No rest within
    `run.rest_timeout_s`: the run aborts (reason `bracket`)."""

    def __init__(self, profile: Profile, index: int, t: float, writer: RunWriter) -> None:
        self.profile = profile
        self.writer = writer
        self.index = index
        self.t0 = t
        self.phase = "spindown"
        self.rest_since: float | None = None
        self.window: deque[tuple[float, float]] = deque()
        self.zero_t0 = 0.0
        self.retries = 0
        self.rows: list[Row] = []
        self.readings: list[tuple[float, float]] = []
        self.voltages: list[float] = []

    def step(self, t: float, thrust: float, rest: str | None) -> str:
        """The phase of the sample at `t` ("spindown", "zero" or "done");
        `rest` is None at rest, else why not."""
        run, st = self.profile.run, self.profile.settle
        if self.phase == "zero":
            if rest is not None:
                self.retries += 1
                self._wait()
            elif t - self.zero_t0 >= run.zero_s:
                return "done"
            else:
                return "zero"
        if rest is not None:
            self._wait()
        else:
            if self.rest_since is None:
                self.rest_since = t
            self.window.append((t, thrust))
            while self.window and self.window[0][0] < t - st.window_s:
                self.window.popleft()
            if t - self.rest_since >= st.window_s and self._steady(st):
                self.phase, self.zero_t0 = "zero", t
                return "zero"
        if t - self.t0 >= run.rest_timeout_s:
            why = rest or "the thrust is not steady"
            raise _Abort("bracket", f"zero bracket {self.index}: the stand did not come to rest "
                         f"within {run.rest_timeout_s:g} s of board time ({why}) at board time "
                         f"{t:.4f} s; no zero was taken",
                         {"bracket": self.index, "why": why})
        return "spindown"

    def _wait(self) -> None:
        self.phase = "spindown"
        self.rest_since = None
        self.window.clear()
        self.readings.clear()
        self.voltages.clear()
        for r in self.rows:  # the readings so far were not at rest: kept, not as a zero
            r.phase = "spindown"
            self.writer.write(r)
        self.rows.clear()

    def _steady(self, st: Settle) -> bool:
        w = self.window
        if len(w) < 6:
            return False
        mid = (w[0][0] + w[-1][0]) / 2
        first = [x[1] for x in w if x[0] < mid]
        second = [x[1] for x in w if x[0] >= mid]
        if len(first) < 3 or len(second) < 3:
            return False
        a, b = sum(first) / len(first), sum(second) / len(second)
        # a change the cell's own scatter explains is no change (raw counts too)
        se = math.sqrt(_var(first) / len(first) + _var(second) / len(second))
        return abs(b - a) <= max(st.tolerance * abs(b), st.thrust_abs_n, 4 * se)


def _var(x: list[float]) -> float:
    m = sum(x) / len(x)
    return sum((v - m) ** 2 for v in x) / (len(x) - 1)


def configure_board(board: Any, profile: Profile) -> None:
    """Outputs, RPM inputs and streams for the profile (refused while armed)."""
    quiet_streams(board)
    max_pct = profile.limits.max_throttle_pct
    groups: set[int] = set()
    for r in profile.stand.rotors:
        board.configure_output(r.esc_channel, "MOTOR", r.esc_min_us, r.esc_us(max_pct),
                               r.esc_min_us, r.esc_min_us, r.esc_min_us)
        groups.add(r.esc_channel // 4)
        if r.pitch_channel is not None:
            lo = r.servo_neutral_us - r.servo_half_range_us
            hi = r.servo_neutral_us + r.servo_half_range_us
            n = r.servo_neutral_us
            board.configure_output(r.pitch_channel, "SERVO", lo, hi, n, n, n)
            groups.add(r.pitch_channel // 4)
        board.configure_rpm(r.rpm_channel, r.pulses_per_rev)
    for g in sorted(groups):
        board.configure_output_rate(g, profile.stand.pwm_rate_hz)
    board.configure_arming(["LOADCELL"])
    fs = profile.run.failsafe_ms
    board.configure_failsafe(max(10, fs // 3), fs)
    for name, hz in STREAMS.items():
        board.configure_stream(name, hz)
    if math.isfinite(profile.limits.vibration_ms2):
        board.configure_stream("IMU", 1000)  # the vibration limit's input


def _pulses(profile: Profile, throttle: dict[str, float], pitch: dict[str, float]
            ) -> dict[int, int]:
    out: dict[int, int] = {}
    for r in profile.stand.rotors:
        out[r.esc_channel] = r.esc_us(throttle.get(r.name, 0.0))
        if r.pitch_channel is not None:
            out[r.pitch_channel] = r.servo_us(pitch.get(r.name, 0.0))
    return out


def _zero_pulses(profile: Profile) -> dict[int, int]:
    return _pulses(profile, {}, {})


def run_profile(
    board: Any,
    profile: Profile,
    csv_path: str | Path,
    *,
    calibration: Calibration | None,
    confirm: bool | Callable[[str], bool] = False,
    progress: Callable[[Progress], None] | None = None,
    rcbenchmark: bool = False,
    link_timeout_s: float = 1.0,
    tail_s: float = 0.25,
) -> RunResult:
    """Run `profile` on `board`, streaming every sample to `csv_path` and a
    summary next to it (`.json`). `calibration=None` records raw counts.
    `confirm` True (`--yes`) or a callable asked with a description of what
    will spin; anything else and nothing moves. Raises RunAborted (with
    `.result`) if the run stops early, BenchError if it never started."""
    raw = calibration is None
    if calibration is not None:
        calibration.require((0, 1))
    csv_path = check_output_path(csv_path)
    summary_path = csv_path.with_suffix(".json")
    rotors = profile.stand.rotors
    names = [r.name for r in rotors]
    scales: tuple[float, float] = (1.0, 1.0)
    offsets: list[float] = [0.0, 0.0]
    if calibration is not None:
        c0, c1 = calibration.cells[0], calibration.cells[1]
        assert c0.scale is not None and c1.scale is not None
        assert c0.offset_counts is not None and c1.offset_counts is not None
        scales = (c0.scale, c1.scale)
        offsets = [c0.offset_counts, c1.offset_counts]

    configure_board(board, profile)
    top = profile.max_throttle() or profile.limits.max_throttle_pct
    what = (f"{profile.name}: {len(profile.segments)} segment(s) on rotors "
            f"{', '.join(names)} up to {top:g} % throttle, about "
            f"{profile.board_seconds():.0f} s")
    ok = confirm if isinstance(confirm, bool) else bool(confirm(what))
    if not ok:
        raise BenchError(f"not confirmed, nothing moved ({what}); pass --yes to confirm "
                         "that the stand is clear and the propeller is secured")

    meta = {
        "profile": profile.name, "source": profile.source, "raw": raw,
        "stand": {"name": profile.stand.name, "pwm_rate_hz": profile.stand.pwm_rate_hz,
                  "rotors": [vars(r) for r in rotors]},
        "limits": vars(profile.limits),
        "run": vars(profile.run),
        "calibration": None if calibration is None else {
            "path": str(calibration.path),
            "scale": list(scales), "tare_offset_counts": list(offsets),
            "scale_rel_se": [calibration.cells[0].scale_rel_se,
                             calibration.cells[1].scale_rel_se]},
        "board": None if board.info is None else {
            "firmware": board.info.firmware, "platform": board.info.platform,
            "serial": board.info.board_serial},
        "started": _iso(),
    }
    writer = RunWriter(csv_path, names, meta, rcbenchmark)
    sched = _Schedule(profile)
    st = _State()
    lim = profile.limits
    brackets: list[dict[str, Any]] = []
    bracket: _Bracket | None = None
    v_ref: float | None = None
    cmd_on: dict[str, float | None] = {r.name: None for r in rotors}
    last_rpm_ok: dict[str, float] = {r.name: -math.inf for r in rotors}
    aborted: dict[str, Any] | None = None
    zero_check: dict[str, Any] | None = None
    t_first: float | None = None
    t_last = 0.0
    t_seen = 0.0  # the newest board time the host has seen
    host0 = time.time()
    throttle: dict[str, float] = {}
    pitch: dict[str, float] = {}
    seg_id, step_id, phase = -1, 0, "spindown"
    arm = _ArmWatch()

    watch_vibration = math.isfinite(lim.vibration_ms2)
    streams = ["LOADCELL", "RPM", "POWER", "OUTPUTS"]
    if watch_vibration:  # 1 kHz more to read: only when the profile sets the limit
        streams += ["IMU", "IMU_BATCH"]
    # a closed loop: the reader wakes for every read while the runner waits (no
    # 5 ms coalescing; a paced emulator moves one lead per round trip)
    sub = board.subscribe(streams, maxlen=100000, low_latency=True)
    vib = VibrationMeter()

    sent_t = [-math.inf]
    sent: dict[int, int] = _zero_pulses(profile)

    def send(pulses: dict[int, int], t: float, force: bool = False) -> None:
        """SET_OUTPUTS when the command changed or 20 ms of board time passed."""
        if force or pulses != sent or t - sent_t[0] >= 0.02:
            board.set_outputs(pulses)
            sent_t[0] = t
            sent.clear()
            sent.update(pulses)

    tsync = timesync_keepalive(board)

    def keepalive() -> None:
        if st.armed:
            board.set_outputs(dict(sent))
        else:
            tsync()

    def stop_motors() -> None:
        with contextlib.suppress(RotorlinkError, OSError):
            board.set_outputs(_zero_pulses(profile))
            sent.clear()
            sent.update(_zero_pulses(profile))
        with contextlib.suppress(RotorlinkError, OSError):
            board.disarm(timeout=0.5)
        st.armed = False

    def make_row(t: float, t_host: float, raw_c: tuple[int, int], thrust: float, torque: float,
                 settled: bool) -> Row:
        return Row(
            t, t_host, seg_id, step_id, phase,
            [throttle.get(n, 0.0) for n in names],
            [r.esc_us(throttle.get(r.name, 0.0)) for r in rotors],
            [pitch.get(n, 0.0) for n in names],
            [r.servo_us(pitch.get(r.name, 0.0)) if r.pitch_channel is not None else 0
             for r in rotors],
            [st.rpm[r.rpm_channel] for r in rotors],
            thrust, torque, raw_c[0], raw_c[1],
            st.voltage if math.isfinite(st.voltage) else 0.0, st.current, settled)

    def row(t: float, t_host: float, raw_c: tuple[int, int], thrust: float, torque: float,
            settled: bool) -> None:
        writer.write(make_row(t, t_host, raw_c, thrust, torque, settled))

    def flush_bracket() -> None:
        """Rows of an unfinished bracket go to the CSV as spin-down, not as a zero."""
        if bracket is not None:
            for r in bracket.rows:
                r.phase = "spindown"
                writer.write(r)
            bracket.rows.clear()

    def rest_state(t: float) -> str | None:
        """None when the stand is at rest by the board's own readings, else why not."""
        if st.outputs_t < t - FRESH_S:
            return "no fresh OUTPUTS from the board"
        for r in rotors:
            if st.outputs[r.esc_channel] > r.esc_min_us:
                return (f"the board drives ESC {r.esc_channel} at "
                        f"{st.outputs[r.esc_channel]} us (zero is {r.esc_min_us} us)")
        if st.rpm_t < t - FRESH_S:
            return "no fresh RPM from the board"
        for r in rotors:
            if st.rpm[r.rpm_channel] > profile.run.rest_rpm:
                return (f"rotor {r.name} turns at {st.rpm[r.rpm_channel]:.0f} rpm "
                        f"(rest is below {profile.run.rest_rpm:g})")
        return None

    def check_limits(t: float, thrust: float, torque: float) -> None:
        checks: list[tuple[str, float, float, str]] = [
            ("thrust_n", abs(thrust), lim.thrust_n, "N"),
            ("torque_nm", abs(torque), lim.torque_nm, "N*m"),
            ("current_a", st.current, lim.current_a, "A"),
            ("power_w", st.voltage * st.current if math.isfinite(st.voltage) else 0.0,
             lim.power_w, "W"),
        ]
        for r in rotors:
            checks.append(("rpm", st.rpm[r.rpm_channel], lim.rpm, f"rpm ({r.name})"))
        if v_ref is not None and math.isfinite(st.voltage):
            checks.append(("voltage_sag_v", v_ref - st.voltage, lim.voltage_sag_v,
                           f"V below {v_ref:.3f} V"))
        if watch_vibration:
            checks.append(("vibration_ms2", st.vibration, lim.vibration_ms2, "m/s^2 RMS"))
        for name, value, limit, unit in checks:
            if raw and name in ("thrust_n", "torque_nm"):
                continue
            if value > limit:
                raise _Abort("limit", f"limit {name} exceeded: {value:.4g} {unit} > "
                             f"{limit:g} at board time {t:.4f} s",
                             {"limit": name, "value": value, "threshold": limit,
                              "t_board_s": t})

    def check_stall(t: float) -> None:
        for r in rotors:
            on = cmd_on[r.name]
            if on is None:
                continue
            quiet_since = max(on, last_rpm_ok[r.name])
            if t - quiet_since >= profile.run.stall_s:
                raise _Abort("stall", f"rotor {r.name}: RPM sensor {r.rpm_channel} silent for "
                             f"{t - quiet_since:.3f} s while commanded "
                             f"{throttle.get(r.name, 0.0):.1f} % (motor stalled or sensor "
                             f"lost) at board time {t:.4f} s",
                             {"rotor": r.name, "silent_s": t - quiet_since})

    def do_arm() -> None:
        send(_zero_pulses(profile), t_seen, force=True)
        arm.sent()
        board.arm()
        arm.acked(time.time_ns())
        st.armed = True

    stall_us = {r.name: r.esc_us(profile.run.stall_throttle_pct) for r in rotors}
    wait = SampleWait(board, sub, link_timeout_s)

    try:
        try:
            while True:
                s = wait.next(keepalive)
                if s is None:
                    board.check()
                    raise _Abort("link", wait.silence())
                name = s.name
                if s.t_board_us is None:
                    continue
                t = s.t_board_us / 1e6
                if st.armed and t - t_seen > GAP_S:
                    # any stream: the first frame after a link that came back
                    raise _Abort("link", f"{t - t_seen:.3f} s of board time without a frame "
                                 f"(link dropped) before board time {t:.4f} s")
                t_seen = max(t_seen, t)
                if st.armed and t_last > 0 and t - t_last > 2 * GAP_S:
                    # the link works (other streams arrive) but the sample clock stopped
                    raise _Abort("board", f"no LOADCELL sample for {t - t_last:.3f} s of board "
                                 f"time while other telemetry arrives (at board time {t:.4f} s)")
                if name == "RPM":
                    st.rpm = list(s.msg.field("rpm"))
                    st.rpm_stale = s.msg.field("stale")
                    st.rpm_t = t
                    for r in rotors:
                        if not st.rpm_stale >> r.rpm_channel & 1 and st.rpm[r.rpm_channel] > 0:
                            last_rpm_ok[r.name] = t
                    if st.armed:  # checked as it arrives, not at the next load sample
                        check_limits(t, st.thrust, st.torque)
                    continue
                if name in ("IMU", "IMU_BATCH"):
                    accel = s.msg.scaled("accel")
                    for k in range(0, len(accel), 3):
                        vib.add(accel[k], accel[k + 1], accel[k + 2])
                    st.vibration = vib.rms()
                    if st.armed:
                        check_limits(t, st.thrust, st.torque)
                    continue
                if name == "POWER":
                    st.voltage = s.msg.scaled("voltage")
                    st.current = s.msg.scaled("current")
                    if st.armed:
                        check_limits(t, st.thrust, st.torque)
                    continue
                if name == "OUTPUTS":
                    st.outputs = tuple(s.msg.field("pulse_us"))
                    st.outputs_t = t
                    board_armed = bool(s.msg.field("armed"))
                    if st.armed:
                        why = arm.check(t, board_armed, s.t_host_ns)
                        if why is not None:
                            src = enum_name("output_source", s.msg.field("source"))
                            raise _Abort("link" if src in ("HOLD", "FAILSAFE") else "board",
                                         f"{why} (outputs driven by {src})")
                    # the stall clock starts when the board drives the ESC, not when the
                    # host asked (a late command would otherwise read as a stall)
                    for r in rotors:
                        if not (board_armed and st.outputs[r.esc_channel] >= stall_us[r.name]):
                            cmd_on[r.name] = None
                        elif cmd_on[r.name] is None:
                            cmd_on[r.name] = t
                    continue
                if name != "LOADCELL":
                    continue
                raw_c = (int(s.msg.field("raw")[0]), int(s.msg.field("raw")[1]))
                thrust = scales[0] * (raw_c[0] - offsets[0])
                torque = scales[1] * (raw_c[1] - offsets[1])
                st.thrust, st.torque = thrust, torque
                t_host = s.t_host_ns / 1e9 - host0
                if t_first is None:
                    t_first = t
                if st.armed and t - t_last > GAP_S:
                    raise _Abort("link", f"{t - t_last:.3f} s of board time without a sample "
                                 f"(link dropped) before board time {t:.4f} s")
                t_last = t
                rpm_by = {r.name: st.rpm[r.rpm_channel] for r in rotors}
                while True:
                    cmd = sched.command(t, thrust, rpm_by)
                    if cmd is None:
                        break
                    throttle, pitch, seg_id, step_id, phase = cmd
                    if phase != "bracket":
                        break
                    if bracket is None:
                        bracket = _Bracket(profile, len(brackets), t, writer)
                    phase = bracket.step(t, thrust, rest_state(t))
                    if phase != "done":
                        break
                    b = bracket
                    for zrow in b.rows:
                        writer.write(zrow)
                    bracket = None
                    brackets.append(_bracket_record(b, t, scales, offsets))
                    offsets = list(brackets[-1]["offset_counts"])
                    if v_ref is None and brackets[-1]["voltage"] is not None:
                        v_ref = brackets[-1]["voltage"]
                    thrust = scales[0] * (raw_c[0] - offsets[0])
                    torque = scales[1] * (raw_c[1] - offsets[1])
                    st.thrust, st.torque = thrust, torque
                    sched.next_task(t)
                if cmd is None:
                    break
                if not st.armed and phase not in ("spindown", "zero"):
                    # bracket 0 is done (or there is none): arm, then the first command
                    if v_ref is None and math.isfinite(st.voltage):
                        v_ref = st.voltage
                    do_arm()
                try:
                    if st.armed:
                        check_limits(t, thrust, torque)
                        check_stall(t)
                finally:  # the breaching sample is kept too
                    r_ = make_row(t, t_host, raw_c, thrust, torque,
                                  phase == "sample" and sched.settled)
                    if phase == "zero" and bracket is not None:
                        bracket.rows.append(r_)  # written once the bracket holds
                        bracket.readings.append((float(raw_c[0]), float(raw_c[1])))
                        if math.isfinite(st.voltage):
                            bracket.voltages.append(st.voltage)
                    else:
                        writer.write(r_)
                send(_pulses(profile, throttle, pitch), t)
                if progress is not None:
                    progress(Progress(
                        _label(profile, seg_id, step_id, phase), t - (t_first or t),
                        sched.time_left(t), dict(throttle), thrust, torque, rpm_by,
                        st.voltage, st.current,
                        _margins(lim, thrust, torque, st, rpm_by, v_ref, raw), writer.rows))
            stop_motors()
        except KeyboardInterrupt as exc:
            raise _Abort("interrupt", "interrupted (Ctrl-C)") from exc
        except RotorlinkError as exc:
            lost = "lost" in str(exc).lower() or "closed" in str(exc).lower()
            raise _Abort("link" if lost else "error", f"{type(exc).__name__}: {exc}") from exc
    except _Abort as ab:
        t_breach = max(t_seen, t_last)  # when the host knew (the sample may be older)
        stop_motors()
        flush_bracket()
        phase = "abort"
        throttle, pitch = {}, {}
        aborted = {"reason": ab.reason, "detail": ab.detail, "t_board_s": t_breach,
                   "t_detected_s": t_breach, **ab.extra}
        if ab.reason != "link":
            aborted.update(_tail(board, sub, profile, writer, row, st, scales, offsets, t_breach,
                                 tail_s, host0, link_timeout_s))
            if aborted.get("t_motors_zero_s") is not None:
                aborted["motors_zero_after_sample_s"] = (aborted["t_motors_zero_s"]
                                                         - aborted["t_board_s"])
    except BaseException:
        stop_motors()
        flush_bracket()
        raise
    finally:
        sub.close()
        writer.close()
        if st.armed:
            stop_motors()

    if len(brackets) >= 2:
        zero_check = zero_agreement(
            [BracketStat(b["t_board_s"], (b["offset_counts"][0], b["offset_counts"][1]),
                         (b["noise_counts"][0], b["noise_counts"][1]), b["samples"])
             for b in brackets],
            profile.run.zero_tolerance_noise, ("counts", "counts"), (1.0, 1.0))
        if scales != (1.0, 1.0):  # say it in the run's units too
            for d in zero_check["disagreements"]:
                k = 0 if d["cell"] == "thrust" else 1
                d["diff_load"] = d["diff"] * scales[k]
                d["load_unit"] = ("N", "N*m")[k]
    summary = {
        "format": "rotorlink-bench-summary", "version": 1, **meta, "finished": _iso(),
        "csv": str(csv_path), "rows": writer.rows,
        "board_seconds": (t_last - t_first) if t_first is not None else 0.0,
        "settle": sched.settle_log, "brackets": brackets, "zero_check": zero_check,
        "aborted": aborted, "board_counters": board.board_counters,
    }
    summary_path.write_text(jsonutil.dumps(summary, indent=2) + "\n", encoding="utf-8")
    result = RunResult(csv_path, summary_path, writer.rows, sched.settle_log, summary, aborted,
                       zero_check)
    if aborted is not None:
        err = RunAborted(aborted["reason"], aborted["detail"], str(csv_path))
        err.result = result  # type: ignore[attr-defined]
        raise err
    return result


class _ArmWatch:
    """Whether the board disarmed on its own, judged on the board's clock.
    The ARM takes effect at a board time the host cannot see in the ACK (it
    carries none), and OUTPUTS frames generated before it may arrive after
    the ACK (replies leave ahead of queued telemetry; a slow link delays
    both). So the arm time is that of the first OUTPUTS frame that says
    armed: a disarmed frame before it was sent before the ARM took effect;
    one after it is a disarm. A board that never shows armed is caught once
    frames received after the ACK span ARM_SHOW_S of board time."""

    def __init__(self) -> None:
        self.t_armed: float | None = None  # board time of the first armed OUTPUTS
        self.ack_ns = 0
        self.t_after_ack: float | None = None  # first OUTPUTS received after the ACK

    def sent(self) -> None:
        self.t_armed = None
        self.t_after_ack = None
        self.ack_ns = 1 << 62  # until the ACK: no frame counts as after it

    def acked(self, host_ns: int) -> None:
        self.ack_ns = host_ns

    def check(self, t: float, armed: bool, host_ns: int) -> str | None:
        if armed:
            if self.t_armed is None:
                self.t_armed = t
            return None
        if self.t_armed is not None:
            if t > self.t_armed:
                return (f"the board disarmed on its own at board time {t:.4f} s (armed at "
                        f"{self.t_armed:.4f} s)")
            return None
        if host_ns >= self.ack_ns:
            if self.t_after_ack is None:
                self.t_after_ack = t
            elif t - self.t_after_ack > ARM_SHOW_S:
                return (f"the board acknowledged ARM but its OUTPUTS still say disarmed at "
                        f"board time {t:.4f} s ({ARM_SHOW_S:g} s of frames after the ACK)")
        return None


def _bracket_record(b: _Bracket, t: float, scales: tuple[float, float],
                    offsets: list[float]) -> dict[str, Any]:
    stat = bracket_stat(t, b.readings)
    v = sum(b.voltages) / len(b.voltages) if b.voltages else None
    return {"t_board_s": t, "t_start_s": b.t0, "t_zero_s": b.zero_t0,
            "waited_s": b.zero_t0 - b.t0, "retries": b.retries,
            "offset_counts": list(stat.mean), "noise_counts": list(stat.noise),
            "voltage": v, "samples": stat.samples}


def _tail(board: Any, sub: Any, profile: Profile, writer: RunWriter, row: Any, st: _State,
          scales: tuple[float, float], offsets: list[float], t_breach: float, tail_s: float,
          host0: float, link_timeout_s: float) -> dict[str, Any]:
    """Record the spin-down after an abort; find when OUTPUTS showed every
    ESC at its disarmed value."""
    out: dict[str, Any] = {"t_motors_zero_s": None}
    escs = [(r.esc_channel, r.esc_min_us) for r in profile.stand.rotors]
    tail_wait = SampleWait(board, sub, link_timeout_s)
    keepalive = timesync_keepalive(board)
    with contextlib.suppress(RotorlinkError):
        while True:
            s = tail_wait.next(keepalive)
            if s is None:
                break
            if s.t_board_us is None:
                continue
            t = s.t_board_us / 1e6
            if s.name == "OUTPUTS":
                pulses = s.msg.field("pulse_us")
                if out["t_motors_zero_s"] is None and t >= t_breach and all(
                        pulses[ch] <= lo for ch, lo in escs):
                    out["t_motors_zero_s"] = t
                    out["motors_zero_after_s"] = t - t_breach
            elif s.name == "RPM":
                st.rpm = list(s.msg.field("rpm"))
            elif s.name == "POWER":
                st.voltage = s.msg.scaled("voltage")
                st.current = s.msg.scaled("current")
            elif s.name == "LOADCELL":
                raw_c = (int(s.msg.field("raw")[0]), int(s.msg.field("raw")[1]))
                row(t, s.t_host_ns / 1e9 - host0, raw_c, scales[0] * (raw_c[0] - offsets[0]),
                    scales[1] * (raw_c[1] - offsets[1]), False)
            if t - t_breach >= tail_s and out["t_motors_zero_s"] is not None:
                break
            if t - t_breach >= 10 * tail_s:
                break
    return out


def _label(profile: Profile, seg: int, step: int, phase: str) -> str:
    if seg < 0 or seg >= len(profile.segments):
        return f"zero bracket ({phase})"
    s = profile.segments[seg]
    if s.kind in ("step", "grid"):
        return f"segment {seg + 1}/{len(profile.segments)} {s.kind} point {step + 1}/" \
               f"{len(s.points)} {phase}"
    return f"segment {seg + 1}/{len(profile.segments)} {s.kind} {phase}"


def _margins(lim: Any, thrust: float, torque: float, st: _State, rpm: dict[str, float],
             v_ref: float | None, raw: bool) -> dict[str, float]:
    m: dict[str, float] = {}
    if not raw:
        m["thrust"] = 1 - abs(thrust) / lim.thrust_n
        m["torque"] = 1 - abs(torque) / lim.torque_nm
    m["current"] = 1 - st.current / lim.current_a
    if math.isfinite(st.voltage):
        m["power"] = 1 - st.voltage * st.current / lim.power_w
        if v_ref is not None:
            m["sag"] = 1 - (v_ref - st.voltage) / lim.voltage_sag_v
    m["rpm"] = 1 - max(rpm.values(), default=0.0) / lim.rpm
    return m


def rotor_by_name(profile: Profile, name: str) -> Rotor:
    return profile.stand.rotor(name)

"""Load-cell calibration: `tare` (the zero) and `calibrate` (a known mass on
the thrust cell, or on a lever arm for the torque cell), stored as JSON with
the date and the residual.

File format (`rotorlink-bench-calibration` version 1)::

    {"format": "rotorlink-bench-calibration", "version": 1,
     "cells": {"0": {"quantity": "thrust", "unit": "N",
                     "offset_counts": 8012.4, "tare_date": "2026-...Z", "noise_counts": 39.8,
                     "scale": 2.3809e-05,          # unit per count
                     "points": [[counts, load], ...],
                     "residual": 0.0004,           # unit, RMS of the fit (one point:
                     "date": "2026-...Z"}}}        #   standard error of the reading)

The tare offset is only the starting zero: every run re-zeroes on its
zero-throttle brackets.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rotorlink import jsonutil
from rotorlink.bench.errors import CalibrationError

G0 = 9.80665
"""Standard gravity, m/s^2 (the kgf and the calibration masses)."""
FORMAT = "rotorlink-bench-calibration"
VERSION = 1
CELLS = {0: ("thrust", "N"), 1: ("torque", "N*m")}
DEFAULT_PATH = Path("bench-calibration.json")


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


@dataclass
class Cell:
    channel: int
    offset_counts: float | None = None
    tare_date: str | None = None
    noise_counts: float | None = None
    scale: float | None = None
    points: list[tuple[float, float]] = field(default_factory=list)
    residual: float | None = None
    date: str | None = None

    @property
    def scale_rel_se(self) -> float:
        """Relative standard error of the scale (0 when not measured)."""
        if self.residual is None or not self.points:
            return 0.0
        return self.residual / max(abs(load) for _, load in self.points)

    @property
    def quantity(self) -> str:
        return CELLS[self.channel][0]

    @property
    def unit(self) -> str:
        return CELLS[self.channel][1]

    def to_dict(self) -> dict[str, Any]:
        return {"quantity": self.quantity, "unit": self.unit,
                "offset_counts": self.offset_counts, "tare_date": self.tare_date,
                "noise_counts": self.noise_counts, "scale": self.scale,
                "points": [list(p) for p in self.points], "residual": self.residual,
                "date": self.date}


@dataclass
class Calibration:
    path: Path
    cells: dict[int, Cell] = field(default_factory=dict)

    def cell(self, channel: int) -> Cell:
        if channel not in CELLS:
            raise CalibrationError(f"load cell channel {channel} does not exist (0 thrust, "
                                   "1 torque)")
        return self.cells.setdefault(channel, Cell(channel))

    def require(self, channels: Sequence[int] = (0, 1)) -> None:
        """Raise CalibrationError unless every channel is tared and calibrated."""
        for ch in channels:
            c = self.cells.get(ch)
            name = CELLS[ch][0]
            if c is None or c.scale is None:
                raise CalibrationError(
                    f"load cell {ch} ({name}) is not calibrated in {self.path}: run "
                    f"`rotorlink bench tare URL` then `rotorlink bench calibrate URL --mass M "
                    f"--channel {ch}{' --arm ARM_M' if ch == 1 else ''}`, or pass --raw "
                    "to record raw counts")
            if c.offset_counts is None:
                raise CalibrationError(f"load cell {ch} ({name}) has no tare in {self.path}: "
                                       "run `rotorlink bench tare URL`")

    def to_dict(self) -> dict[str, Any]:
        return {"format": FORMAT, "version": VERSION,
                "cells": {str(k): v.to_dict() for k, v in sorted(self.cells.items())}}

    def save(self) -> None:
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(jsonutil.dumps(self.to_dict(), indent=2) + "\n", encoding="utf-8")
        tmp.replace(self.path)


def load_calibration(path: str | Path, missing_ok: bool = False) -> Calibration:
    """Read a calibration file (an empty one if `missing_ok` and absent)."""
    p = Path(path)
    if not p.exists():
        if missing_ok:
            return Calibration(p)
        raise CalibrationError(f"{p}: no calibration file: run `rotorlink bench tare URL` and "
                               "`rotorlink bench calibrate URL --mass M --channel N` first, "
                               "or pass --raw to record raw counts")
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise CalibrationError(f"{p}: not a readable calibration file: {exc}") from exc
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise CalibrationError(f"{p}: not a rotorlink bench calibration file "
                               f"(format {d.get('format') if isinstance(d, dict) else None!r})")
    if d.get("version") != VERSION:
        raise CalibrationError(f"{p}: calibration format version {d.get('version')!r}, "
                               f"this tool reads {VERSION}")
    cal = Calibration(p)
    cells = d.get("cells", {})
    if not isinstance(cells, dict):
        raise CalibrationError(f"{p}: cells: must be an object")
    for k, v in cells.items():
        try:
            ch = int(k)
            if ch not in CELLS or not isinstance(v, dict):
                raise ValueError(k)
            c = Cell(ch, _opt(v, "offset_counts"), v.get("tare_date"), _opt(v, "noise_counts"),
                     _opt(v, "scale"), [(float(a), float(b)) for a, b in v.get("points", [])],
                     _opt(v, "residual"), v.get("date"))
        except (TypeError, ValueError) as exc:
            raise CalibrationError(f"{p}: cells.{k}: malformed entry ({exc})") from exc
        if c.scale is not None and (not math.isfinite(c.scale) or c.scale == 0.0):
            raise CalibrationError(f"{p}: cells.{k}.scale: must be finite and non-zero")
        cal.cells[ch] = c
    return cal


def _opt(d: dict[str, Any], key: str) -> float | None:
    v = d.get(key)
    return None if v is None else float(v)


# ------------------------------------------------------------ measuring


@dataclass(frozen=True)
class Reading:
    mean: float
    std: float
    n: int

    @property
    def sem(self) -> float:
        return self.std / math.sqrt(self.n) if self.n > 1 else float("inf")


def read_counts(board: Any, channels: Sequence[int], seconds: float = 1.0,
                timeout: float = 5.0, settle_s: float = 0.25) -> dict[int, Reading]:
    """Mean and spread of the raw HX711 counts of `channels` over `seconds`
    of board time (LOADCELL samples flagged fresh), after `settle_s` of
    board time for the load (a mass just placed) to come to rest."""
    if seconds <= 0:
        raise CalibrationError(f"measuring time must be > 0 s, got {seconds}")
    vals: dict[int, list[float]] = {ch: [] for ch in channels}
    keepalive = timesync_keepalive(board)
    with board.subscribe(["LOADCELL", "TIMESYNC"], low_latency=True) as sub:
        wait = SampleWait(board, sub, timeout)
        # a marker round trip: samples before the board answered it may be
        # older than the load (a backlog on the link), so they do not count
        marker = time.time_ns()
        board.send("TIMESYNC_REQ", host_time_ns=marker)
        t0: int | None = None
        deadline = time.monotonic() + timeout + seconds * 10
        while True:
            s = wait.next(keepalive)
            if s is None or time.monotonic() > deadline:
                raise CalibrationError(
                    f"no LOADCELL samples within {timeout:g} s: is a load cell connected?")
            if s.name == "TIMESYNC":
                if t0 is None and s.msg.field("host_time_ns") == marker:
                    t0 = int(s.msg.field("board_time_us")) + round(settle_s * 1e6)
                continue
            if t0 is None or s.t_board_us is None or s.t_board_us < t0:
                continue
            status = s.msg.field("status")
            raw = s.msg.field("raw")
            for ch in channels:
                if status >> ch & 1:
                    vals[ch].append(float(raw[ch]))
            if s.t_board_us - t0 >= seconds * 1e6:
                break
    out: dict[int, Reading] = {}
    for ch, v in vals.items():
        if len(v) < 2:
            raise CalibrationError(f"load cell {ch} ({CELLS[ch][0]}) gave {len(v)} fresh "
                                   f"samples in {seconds:g} s: not ready (wiring, DOUT stuck?)")
        m = sum(v) / len(v)
        sd = math.sqrt(sum((x - m) ** 2 for x in v) / (len(v) - 1))
        out[ch] = Reading(m, sd, len(v))
    return out


WAIT_SLICE_S = 0.05
"""How often a wait for a sample looks at the link (unread bytes, lost board)."""
KEEPALIVE_S = 0.1
"""A wait for a sample repeats its keepalive this often (wall seconds)."""


def _unread(board: Any) -> int:
    """Bytes waiting unread on the board's transport (0 if it cannot say)."""
    try:
        return int(board.transport.in_waiting())
    except (AttributeError, OSError, TypeError, ValueError):
        return 0


class SampleWait:
    """The next sample of a subscription, waiting in link time; what the
    last wait that found nothing saw goes into the abort's detail.

    When the queue is empty (the host has caught up with the board),
    `keepalive()` sends one frame first and the wait begins (then a
    TIMESYNC_REQ every KEEPALIVE_S while it lasts). An emulator faster than
    real time paces its clock on the host's frames, so it never runs more
    than its lead ahead of what was read; a board ignores the extra frames.
    Time in which received bytes wait unread does not count (a starved host
    is late, the board is not silent), and the Board's own link watchdog
    (BoardLost, from `board.check()`) ends a wait early. And time in which
    this process did not run does not count either: a look that comes later
    than the slice (WAIT_SLICE_S) it asked for counts as that slice. A host
    starved of the CPU (or a machine whose virtual CPUs were taken away)
    finds no bytes unread after the gap when the board did not run in it
    either, which an emulator on the same machine waiting for the host's
    frame did not: counting the gap made a frozen machine read as a lost
    link. A silent link is still found after
    `timeout` s of looks (later, in wall time, on a starved host)."""

    def __init__(self, board: Any, sub: Any, timeout: float) -> None:
        self.board = board
        self.sub = sub
        self.timeout = timeout
        self.keepalives = 0
        self.wall_s = 0.0
        self.late_s = 0.0  # wall time between looks beyond the slice (not counted)
        self.unread_s = 0.0  # wall time with received bytes waiting (not counted)

    def next(self, keepalive: Callable[[], None]) -> Any:
        """The next sample, or None after `timeout` s of link time without one."""
        s = self.sub.get(timeout=0)
        if s is not None:
            return s
        s = self.sub.get(timeout=0.002)
        if s is not None:
            return s
        keepalive()
        self.keepalives = 1
        self.late_s = self.unread_s = 0.0
        left = self.timeout
        start = last = sent = time.monotonic()
        while True:
            asked = max(0.0, min(left, WAIT_SLICE_S))
            s = self.sub.get(timeout=asked)
            if s is not None:
                return s
            self.board.check()
            now = time.monotonic()
            if now - sent >= KEEPALIVE_S:
                # again: a frame the board took before a stall of either side must
                # not leave both waiting; a TIMESYNC_REQ, not the output command
                # (a host that hears nothing must not feed the board's failsafe)
                self.board.send("TIMESYNC_REQ", host_time_ns=time.time_ns())
                self.keepalives += 1
                sent = now
            gap = now - last
            last = now
            self.wall_s = now - start
            if _unread(self.board) > 0:
                self.unread_s += gap
                continue
            counted = min(gap, asked)
            self.late_s += gap - counted
            left -= counted
            if left <= 0:
                return None

    def silence(self) -> str:
        """What the last wait that ended without a sample saw."""
        return (f"no sample from the board for {self.timeout:g} s of link time (nothing "
                f"waiting unread; {self.keepalives} keepalive frame(s) sent over "
                f"{self.wall_s:.2f} s of wall time, not counted: {self.late_s:.2f} s this "
                f"process did not run, {self.unread_s:.2f} s bytes waited unread): the link "
                "is lost or the board stopped (an emulator may also have had no CPU)")


def timesync_keepalive(board: Any) -> Callable[[], None]:
    """A keepalive that sends a TIMESYNC_REQ (harmless, answered, ignored)."""
    return lambda: board.send("TIMESYNC_REQ", host_time_ns=time.time_ns())


def quiet_streams(board: Any) -> None:
    """Turn off the streams a stand does not use (IMU at 1 kHz above all)."""
    for name in ("IMU", "IMU_BATCH", "GPS", "RANGE", "RC_INPUT"):
        board.configure_stream(name, 0)


def _require_disarmed(board: Any) -> None:
    st = board.status
    if st is not None and st.field("arm_state") != 0:
        raise CalibrationError("the board is armed: tare and calibration need the motors off")


def tare(board: Any, path: str | Path = DEFAULT_PATH, channels: Sequence[int] = (0, 1),
         seconds: float = 1.0) -> Calibration:
    """Measure the zero of each load cell (nothing on it, motors off) and
    store it in the calibration file (created if absent)."""
    cal = load_calibration(path, missing_ok=True)
    for ch in channels:
        cal.cell(ch)
    _require_disarmed(board)
    quiet_streams(board)
    readings = read_counts(board, channels, seconds)
    date = _now()
    for ch, r in readings.items():
        c = cal.cell(ch)
        c.offset_counts = r.mean
        c.noise_counts = r.std
        c.tare_date = date
        if c.points:
            _fit_scale(c)
    cal.save()
    return cal


def calibrate(board: Any, mass_kg: float, channel: int = 0, path: str | Path = DEFAULT_PATH,
              arm_m: float | None = None, seconds: float = 1.0,
              ready: Callable[[str], None] | None = None) -> Calibration:
    """Add one known-load point to a tared cell and refit its scale.

    `mass_kg` sits on the thrust cell (channel 0: load M g newtons) or on a
    lever `arm_m` metres from the torque axis (channel 1: M g r N*m).
    `ready(message)` is called to have the mass placed and returns once it
    is (the CLI prompts, `--yes` skips the prompt)."""
    if not (math.isfinite(mass_kg) and mass_kg > 0):
        raise CalibrationError(f"--mass must be a positive mass in kg, got {mass_kg}")
    cal = load_calibration(path, missing_ok=True)
    c = cal.cell(channel)
    if channel == 1:
        if arm_m is None or not (math.isfinite(arm_m) and arm_m > 0):
            raise CalibrationError("the torque cell (channel 1) needs --arm: the lever length "
                                   "in metres from the torque axis to the mass")
        load = mass_kg * G0 * arm_m
    else:
        if arm_m is not None:
            raise CalibrationError("--arm applies to the torque cell (channel 1) only")
        load = mass_kg * G0
    if c.offset_counts is None:
        raise CalibrationError(f"load cell {channel} ({c.quantity}) has no tare in {cal.path}: "
                               "run `rotorlink bench tare URL` with nothing on it first")
    _require_disarmed(board)
    quiet_streams(board)
    where = f"on a {arm_m:g} m arm of the torque cell" if channel == 1 else "on the thrust cell"
    if ready is not None:
        ready(f"place {mass_kg:g} kg {where} ({load:.4g} {c.unit})")
    r = read_counts(board, [channel], seconds)[channel]
    if c.noise_counts and r.std > 5 * c.noise_counts:
        raise CalibrationError(
            f"load cell {channel} ({c.quantity}) is not steady under the mass: {r.std:.1f} "
            f"counts rms against {c.noise_counts:.1f} at the tare (still swinging? touching?)")
    delta = r.mean - c.offset_counts
    if abs(delta) < 10 * max(c.noise_counts or 0.0, r.std / math.sqrt(r.n), 1.0):
        raise CalibrationError(
            f"load cell {channel} ({c.quantity}) moved {delta:.1f} counts under {load:.4g} "
            f"{c.unit} (noise {c.noise_counts or 0:.1f}): is the mass on the cell?")
    c.points.append((r.mean, load))
    _fit_scale(c, r)
    c.date = _now()
    cal.save()
    return cal


def _fit_scale(c: Cell, last: Reading | None = None) -> None:
    """Least squares through the tare point: load = scale (counts - offset)."""
    assert c.offset_counts is not None
    xs = [cnt - c.offset_counts for cnt, _ in c.points]
    ys = [load for _, load in c.points]
    sxx = sum(x * x for x in xs)
    c.scale = sum(x * y for x, y in zip(xs, ys, strict=True)) / sxx
    if len(xs) >= 2:
        c.residual = math.sqrt(sum((y - c.scale * x) ** 2 for x, y in zip(xs, ys, strict=True))
                               / (len(xs) - 1))
    elif last is not None:
        c.residual = abs(c.scale) * last.sem


def set_scale(path: str | Path, channel: int, scale: float, source: str) -> Calibration:
    """Store a scale known without a mass (the load cell's certificate, or
    the emulated cell's documented model), keeping the tare. `source` says
    where it came from; the residual stays unknown (None)."""
    if not (math.isfinite(scale) and scale != 0.0):
        raise CalibrationError(f"scale must be finite and non-zero, got {scale}")
    cal = load_calibration(path, missing_ok=True)
    c = cal.cell(channel)
    c.scale = scale
    c.points = []
    c.residual = None
    c.date = f"{_now()} ({source})"
    cal.save()
    return cal

"""Bench profiles: the stand, its limits and the test segments, from TOML
(or built by the CLI shortcuts), validated completely before anything moves.

Throttles are in percent (0-100) of each ESC's `min_us..max_us` range, pitch
servo positions in -1..1 of `neutral_us +- half_range_us`. Times are board
seconds. A profile file::

    [stand]
    name = "single rotor"
    pwm_rate_hz = 333              # rate group of the ESC and servo channels
    [[stand.rotor]]
    name = "upper"
    esc_channel = 0                # ESC (output kind MOTOR)
    pitch_channel = 2              # optional pitch servo (kind SERVO)
    rpm_channel = 0                # RPM input
    pulses_per_rev = 2
    prop_diameter_m = 0.2          # optional: C_T, C_P, C_Q, figure of merit

    [limits]
    thrust_n = 10.0                # |thrust| on the thrust cell
    torque_nm = 0.5
    current_a = 20.0
    power_w = 250.0
    rpm = 6000.0                   # any rotor
    voltage_sag_v = 1.5            # below the zero-throttle voltage at start
    max_throttle_pct = 80.0        # no segment may ask for more

    [settle]                       # the steady-state detector (defaults)
    tolerance = 0.01               # relative change allowed between window halves
    thrust_abs_n = 0.005           # ... or this much thrust
    rpm_abs = 10.0                 # ... or this many rpm
    window_s = 0.3
    timeout_s = 5.0

    [run]
    zero_s = 1.0                   # zero-throttle bracket before, between, after segments
    stall_s = 0.5                  # RPM silent this long while commanded > stall_throttle_pct
    stall_throttle_pct = 5.0
    failsafe_ms = 300              # the board's own link-loss failsafe (hold: a third)
    rest_rpm = 60.0                # a zero bracket is taken only with every rotor below this
    rest_timeout_s = 10.0          #   (and the ESCs at zero, the thrust steady); wait this long
    zero_tolerance_noise = 3.0     # consecutive brackets may differ by this x the cells' noise

    [[segment]]
    kind = "step"                  # step | ramp | grid | hold
    rotors = ["upper"]             # default: every rotor, same command
    levels = [25, 30, 35, 40, 45, 50]
    sample_s = 1.0
    pitch = 0.0

    [[segment]]
    kind = "ramp"
    from = 40
    to = 80
    duration_s = 10.0
    up_and_down = true

    [[segment]]
    kind = "grid"                  # throttle x pitch, each rotor in turn
    throttle = [30, 40, 50]        #   (together = true: all rotors at once)
    pitch = [-0.5, 0.0, 0.5]
    sample_s = 0.5

    [[segment]]
    kind = "hold"
    throttle = 50
    duration_s = 5.0

Errors name the file, the line and the field:
`step.toml:12: segment[1].levels[3]: 95 % is above limits.max_throttle_pct (80 %)`.
"""

from __future__ import annotations

import importlib.resources
import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rotorlink.bench.errors import ProfileError

OUTPUT_CHANNELS = 8
RPM_CHANNELS = 2
KINDS = ("step", "ramp", "grid", "hold")


@dataclass(frozen=True)
class Rotor:
    name: str
    esc_channel: int
    rpm_channel: int
    pitch_channel: int | None = None
    pulses_per_rev: int = 2
    esc_min_us: int = 1000
    esc_max_us: int = 2000
    servo_neutral_us: int = 1500
    servo_half_range_us: int = 500
    prop_diameter_m: float | None = None

    def esc_us(self, throttle_pct: float) -> int:
        span = self.esc_max_us - self.esc_min_us
        return round(self.esc_min_us + span * throttle_pct / 100.0)

    def servo_us(self, pitch: float) -> int:
        return round(self.servo_neutral_us + self.servo_half_range_us * pitch)


@dataclass(frozen=True)
class Stand:
    name: str
    rotors: tuple[Rotor, ...]
    pwm_rate_hz: int = 333

    def rotor(self, name: str) -> Rotor:
        for r in self.rotors:
            if r.name == name:
                return r
        raise KeyError(name)


@dataclass(frozen=True)
class Limits:
    thrust_n: float = 20.0
    torque_nm: float = 1.0
    current_a: float = 30.0
    power_w: float = 300.0
    rpm: float = 10000.0
    voltage_sag_v: float = 2.0
    max_throttle_pct: float = 100.0
    vibration_ms2: float = math.inf
    """RMS of the board IMU's acceleration magnitude about its mean over
    VIBRATION_WINDOW_S, for a board mounted on the stand; optional (off)."""

    def items(self) -> list[tuple[str, float]]:
        out = [
            ("thrust_n", self.thrust_n),
            ("torque_nm", self.torque_nm),
            ("current_a", self.current_a),
            ("power_w", self.power_w),
            ("rpm", self.rpm),
            ("voltage_sag_v", self.voltage_sag_v),
        ]
        if math.isfinite(self.vibration_ms2):
            out.append(("vibration_ms2", self.vibration_ms2))
        return out


@dataclass(frozen=True)
class Settle:
    tolerance: float = 0.01
    thrust_abs_n: float = 0.005
    rpm_abs: float = 10.0
    window_s: float = 0.3
    timeout_s: float = 5.0


@dataclass(frozen=True)
class Point:
    """One commanded operating point of a step or grid segment."""

    throttle: dict[str, float]  # rotor name -> %
    pitch: dict[str, float]  # rotor name -> -1..1 (rotors with a pitch servo)


@dataclass(frozen=True)
class Segment:
    kind: str
    rotors: tuple[str, ...]
    points: tuple[Point, ...] = ()
    settle: Settle = field(default_factory=Settle)
    sample_s: float = 1.0
    ramp_from: float = 0.0
    ramp_to: float = 0.0
    duration_s: float = 0.0
    up_and_down: bool = False
    pitch: dict[str, float] = field(default_factory=dict)
    hold_throttle: float = 0.0

    def board_seconds(self) -> float:
        """Upper bound of the time it takes (settle timeouts included)."""
        if self.kind in ("step", "grid"):
            return len(self.points) * (self.settle.timeout_s + self.sample_s)
        if self.kind == "ramp":
            return self.duration_s * (2 if self.up_and_down else 1)
        return self.duration_s


@dataclass(frozen=True)
class Run:
    zero_s: float = 1.0
    stall_s: float = 0.5
    stall_throttle_pct: float = 5.0
    failsafe_ms: int = 300
    """The board's link-loss failsafe (CONFIG_FAILSAFE; hold is a third of it)."""
    rest_rpm: float = 60.0
    """A zero bracket needs every rotor below this (the board's RPM reads 0
    once no pulse came for its timeout) and every ESC at its zero value."""
    rest_timeout_s: float = 10.0
    """Board seconds a bracket waits for the rotors to come to rest; then the run aborts."""
    zero_tolerance_noise: float = 3.0
    """Consecutive brackets may differ by this many times the cells' noise
    (record.zero_agreement); more and the run is reported as disagreeing."""


@dataclass(frozen=True)
class Profile:
    name: str
    stand: Stand
    limits: Limits
    segments: tuple[Segment, ...]
    run: Run = field(default_factory=Run)
    source: str = "<cli>"
    settle: Settle = field(default_factory=Settle)

    def board_seconds(self) -> float:
        z = self.run.zero_s * (len(self.segments) + 1)
        return z + sum(s.board_seconds() for s in self.segments)

    def max_throttle(self) -> float:
        return max((max(p.throttle.values()) for s in self.segments for p in s.points),
                   default=0.0)


# ------------------------------------------------------------------ lines

_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\]]+?)\s*\]\]?\s*(#.*)?$")
_KEY = re.compile(r"^\s*([A-Za-z0-9_.\"' -]+?)\s*=")


def key_lines(text: str) -> dict[str, int]:
    """Line (1-based) of every key in a TOML text, with arrays of tables
    indexed: `segment[1].levels`, `stand.rotor[0].esc_channel`."""
    lines: dict[str, int] = {}
    counts: dict[str, int] = {}
    table = ""
    for no, line in enumerate(text.splitlines(), start=1):
        m = _HEADER.match(line)
        if m:
            name = re.sub(r"[\"' ]", "", m.group(2))
            if m.group(1) == "[[":
                # nested arrays ([[stand.rotor]]) restart per parent; flat naming is enough
                idx = counts.get(name, 0)
                counts[name] = idx + 1
                table = f"{name}[{idx}]"
            else:
                table = name
            lines.setdefault(table, no)
            continue
        m = _KEY.match(line)
        if m:
            key = re.sub(r"[\"' ]", "", m.group(1))
            lines.setdefault(f"{table}.{key}" if table else key, no)
    return lines


class _Checker:
    """Reads typed values out of the parsed TOML, raising ProfileError with
    the file, line and field of the first problem."""

    def __init__(self, where: str, lines: Mapping[str, int]) -> None:
        self.where = where
        self.lines = lines

    def error(self, key: str, msg: str) -> ProfileError:
        probe = key
        line = self.lines.get(probe)
        while line is None:
            shorter = re.sub(r"(\.[^.\[\]]+|\[\d+\])$", "", probe)
            if shorter == probe or not shorter:
                break
            probe = shorter
            line = self.lines.get(probe)
        loc = f"{self.where}:{line}" if line else self.where
        return ProfileError(f"{loc}: {key}: {msg}")

    def table(self, data: Mapping[str, Any], key: str, name: str) -> Mapping[str, Any]:
        v = data.get(key, {})
        if not isinstance(v, Mapping):
            raise self.error(name, f"must be a table, got {type(v).__name__}")
        return v

    def unknown(self, data: Mapping[str, Any], allowed: Sequence[str], prefix: str) -> None:
        for k in data:
            if k not in allowed:
                raise self.error(f"{prefix}.{k}" if prefix else k,
                                 f"unknown field (known: {', '.join(allowed)})")

    def number(self, data: Mapping[str, Any], key: str, name: str, default: float | None,
               lo: float | None = None, hi: float | None = None,
               lo_open: bool = False) -> float:
        if key not in data:
            if default is None:
                raise self.error(name, "is required")
            return default
        return self.value(data[key], name, lo, hi, lo_open)

    def value(self, v: Any, name: str, lo: float | None = None, hi: float | None = None,
              lo_open: bool = False) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.error(name, f"must be a number, got {type(v).__name__} {v!r}")
        x = float(v)
        if lo is not None and (x < lo or (lo_open and x == lo)):
            raise self.error(name, f"must be {'>' if lo_open else '>='} {lo:g}, got {x:g}")
        if hi is not None and x > hi:
            raise self.error(name, f"must be <= {hi:g}, got {x:g}")
        return x

    def integer(self, data: Mapping[str, Any], key: str, name: str, default: int | None,
                lo: int, hi: int) -> int:
        if key not in data:
            if default is None:
                raise self.error(name, "is required")
            return default
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(name, f"must be an integer, got {type(v).__name__} {v!r}")
        if not lo <= v <= hi:
            raise self.error(name, f"must be within {lo}..{hi}, got {v}")
        return v

    def numbers(self, data: Mapping[str, Any], key: str, name: str, lo: float, hi: float,
                default: Sequence[float] | None = None) -> list[float]:
        if key not in data:
            if default is None:
                raise self.error(name, "is required")
            return list(default)
        v = data[key]
        if isinstance(v, int | float) and not isinstance(v, bool):
            v = [v]
        if not isinstance(v, list) or not v:
            raise self.error(name, f"must be a non-empty array of numbers, got {v!r}")
        return [self.value(x, f"{name}[{i}]", lo, hi) for i, x in enumerate(v)]

    def string(self, data: Mapping[str, Any], key: str, name: str, default: str | None) -> str:
        if key not in data:
            if default is None:
                raise self.error(name, "is required")
            return default
        v = data[key]
        if not isinstance(v, str) or not v:
            raise self.error(name, f"must be a non-empty string, got {v!r}")
        return v

    def boolean(self, data: Mapping[str, Any], key: str, name: str, default: bool) -> bool:
        v = data.get(key, default)
        if not isinstance(v, bool):
            raise self.error(name, f"must be true or false, got {v!r}")
        return v


_ROTOR_KEYS = ("name", "esc_channel", "rpm_channel", "pitch_channel", "pulses_per_rev",
               "esc_min_us", "esc_max_us", "servo_neutral_us", "servo_half_range_us",
               "prop_diameter_m")
_SETTLE_KEYS = ("tolerance", "thrust_abs_n", "rpm_abs", "window_s", "timeout_s")
_SEG_KEYS = ("kind", "rotors", "levels", "sample_s", "pitch", "settle", "from", "to",
             "duration_s", "up_and_down", "throttle", "together")


def _stand(c: _Checker, data: Mapping[str, Any]) -> Stand:
    st = c.table(data, "stand", "stand")
    c.unknown(st, ("name", "pwm_rate_hz", "rotor"), "stand")
    rotors_raw = st.get("rotor")
    if rotors_raw is None:
        raise c.error("stand.rotor", "is required: one [[stand.rotor]] table per rotor")
    if not isinstance(rotors_raw, list) or not 1 <= len(rotors_raw) <= 2:
        raise c.error("stand.rotor", "must be one or two [[stand.rotor]] tables "
                      "(single, or coaxial upper and lower)")
    rotors: list[Rotor] = []
    used: dict[int, str] = {}
    for i, r in enumerate(rotors_raw):
        p = f"stand.rotor[{i}]"
        if not isinstance(r, Mapping):
            raise c.error(p, "must be a table")
        c.unknown(r, _ROTOR_KEYS, p)
        name = c.string(r, "name", f"{p}.name", "upper" if i == 0 else "lower")
        if any(x.name == name for x in rotors):
            raise c.error(f"{p}.name", f"rotor name {name!r} used twice")
        esc = c.integer(r, "esc_channel", f"{p}.esc_channel", None, 0, OUTPUT_CHANNELS - 1)
        pitch = (c.integer(r, "pitch_channel", f"{p}.pitch_channel", None, 0,
                           OUTPUT_CHANNELS - 1) if "pitch_channel" in r else None)
        for ch, what in ((esc, "esc_channel"), (pitch, "pitch_channel")):
            if ch is None:
                continue
            if ch in used:
                raise c.error(f"{p}.{what}", f"output channel {ch} is already {used[ch]}")
            used[ch] = f"{name}'s {what}"
        rpm = c.integer(r, "rpm_channel", f"{p}.rpm_channel", None, 0, RPM_CHANNELS - 1)
        if any(x.rpm_channel == rpm for x in rotors):
            raise c.error(f"{p}.rpm_channel", f"RPM input {rpm} is already used")
        lo = c.integer(r, "esc_min_us", f"{p}.esc_min_us", 1000, 500, 2500)
        hi = c.integer(r, "esc_max_us", f"{p}.esc_max_us", 2000, 500, 2500)
        if hi <= lo:
            raise c.error(f"{p}.esc_max_us", f"must be above esc_min_us ({lo}), got {hi}")
        neu = c.integer(r, "servo_neutral_us", f"{p}.servo_neutral_us", 1500, 500, 2500)
        half = c.integer(r, "servo_half_range_us", f"{p}.servo_half_range_us", 500, 1, 1000)
        if neu - half < 500 or neu + half > 2500:
            raise c.error(f"{p}.servo_half_range_us",
                          f"neutral {neu} +- {half} us leaves 500..2500 us")
        diam = (c.number(r, "prop_diameter_m", f"{p}.prop_diameter_m", None, 0.0, 5.0, True)
                if "prop_diameter_m" in r else None)
        rotors.append(Rotor(name, esc, rpm, pitch,
                            c.integer(r, "pulses_per_rev", f"{p}.pulses_per_rev", 2, 1, 64),
                            lo, hi, neu, half, diam))
    rate = c.integer(st, "pwm_rate_hz", "stand.pwm_rate_hz", 333, 50, 490)
    return Stand(c.string(st, "name", "stand.name", "stand"), tuple(rotors), rate)


def _limits(c: _Checker, data: Mapping[str, Any]) -> Limits:
    lim = c.table(data, "limits", "limits")
    keys = ("thrust_n", "torque_nm", "current_a", "power_w", "rpm", "voltage_sag_v",
            "max_throttle_pct")
    c.unknown(lim, (*keys, "vibration_ms2"), "limits")
    for k in keys:
        if k not in lim:
            raise c.error(f"limits.{k}", "is required: every limit must be set for the stand")
    d = Limits()
    values = [c.number(lim, k, f"limits.{k}", getattr(d, k), 0.0,
                       100.0 if k == "max_throttle_pct" else None, True) for k in keys]
    vibration = (c.number(lim, "vibration_ms2", "limits.vibration_ms2", d.vibration_ms2, 0.0,
                          None, True) if "vibration_ms2" in lim else d.vibration_ms2)
    return Limits(**dict(zip(keys, values, strict=True)), vibration_ms2=vibration)


def _settle(c: _Checker, data: Mapping[str, Any], prefix: str, base: Settle) -> Settle:
    c.unknown(data, _SETTLE_KEYS, prefix)
    s = Settle(
        c.number(data, "tolerance", f"{prefix}.tolerance", base.tolerance, 0.0, 1.0, True),
        c.number(data, "thrust_abs_n", f"{prefix}.thrust_abs_n", base.thrust_abs_n, 0.0),
        c.number(data, "rpm_abs", f"{prefix}.rpm_abs", base.rpm_abs, 0.0),
        c.number(data, "window_s", f"{prefix}.window_s", base.window_s, 0.02, 60.0),
        c.number(data, "timeout_s", f"{prefix}.timeout_s", base.timeout_s, 0.05, 600.0),
    )
    if s.timeout_s < s.window_s:
        raise c.error(f"{prefix}.timeout_s",
                      f"must be at least window_s ({s.window_s:g} s), got {s.timeout_s:g}")
    return s


def _throttle(c: _Checker, v: float, name: str, lim: Limits) -> float:
    if v > lim.max_throttle_pct:
        raise c.error(name, f"{v:g} % is above limits.max_throttle_pct "
                      f"({lim.max_throttle_pct:g} %)")
    return v


def _pitch_map(c: _Checker, seg: Mapping[str, Any], p: str, stand: Stand,
               rotors: Sequence[str]) -> dict[str, float]:
    if "pitch" not in seg:
        return {}
    v = c.value(seg["pitch"], f"{p}.pitch", -1.0, 1.0)
    for r in rotors:
        if stand.rotor(r).pitch_channel is None and v != 0.0:
            raise c.error(f"{p}.pitch", f"rotor {r!r} has no pitch_channel")
    return {r: v for r in rotors if stand.rotor(r).pitch_channel is not None}


def _segment(c: _Checker, seg: Any, i: int, stand: Stand, lim: Limits,
             settle: Settle) -> Segment:
    p = f"segment[{i}]"
    if not isinstance(seg, Mapping):
        raise c.error(p, "must be a table")
    c.unknown(seg, _SEG_KEYS, p)
    kind = c.string(seg, "kind", f"{p}.kind", None)
    if kind not in KINDS:
        raise c.error(f"{p}.kind", f"must be one of {', '.join(KINDS)}, got {kind!r}")
    names = [r.name for r in stand.rotors]
    rotors_v = seg.get("rotors", names)
    if isinstance(rotors_v, str):
        rotors_v = [rotors_v]
    if not isinstance(rotors_v, list) or not rotors_v:
        raise c.error(f"{p}.rotors", f"must be a list of rotor names, got {rotors_v!r}")
    for j, r in enumerate(rotors_v):
        if r not in names:
            raise c.error(f"{p}.rotors[{j}]",
                          f"unknown rotor {r!r} (the stand has {', '.join(names)})")
    rotors = tuple(rotors_v)
    allowed = {"step": ("levels", "sample_s", "pitch", "settle"),
               "ramp": ("from", "to", "duration_s", "up_and_down", "pitch"),
               "grid": ("throttle", "pitch", "sample_s", "settle", "together"),
               "hold": ("throttle", "duration_s", "pitch")}[kind]
    for k in seg:
        if k not in ("kind", "rotors") and k not in allowed:
            raise c.error(f"{p}.{k}", f"not a field of a {kind} segment "
                          f"(fields: {', '.join(allowed)})")
    st = settle
    if "settle" in seg:
        st = _settle(c, c.table(seg, "settle", f"{p}.settle"), f"{p}.settle", settle)
    sample = c.number(seg, "sample_s", f"{p}.sample_s", 1.0, 0.02, 600.0)
    if kind == "step":
        levels = c.numbers(seg, "levels", f"{p}.levels", 0.0, 100.0)
        for j, v in enumerate(levels):
            _throttle(c, v, f"{p}.levels[{j}]", lim)
        pitch = _pitch_map(c, seg, p, stand, rotors)
        pts = tuple(Point({r: v for r in rotors}, dict(pitch)) for v in levels)
        return Segment(kind, rotors, pts, st, sample, pitch=pitch)
    if kind == "grid":
        thr = c.numbers(seg, "throttle", f"{p}.throttle", 0.0, 100.0)
        for j, v in enumerate(thr):
            _throttle(c, v, f"{p}.throttle[{j}]", lim)
        pitches = c.numbers(seg, "pitch", f"{p}.pitch", -1.0, 1.0, default=[0.0])
        for r in rotors:
            if stand.rotor(r).pitch_channel is None and any(x != 0.0 for x in pitches):
                raise c.error(f"{p}.pitch", f"rotor {r!r} has no pitch_channel")
        together = c.boolean(seg, "together", f"{p}.together", False)
        groups = [rotors] if together else [(r,) for r in rotors]
        pts_l: list[Point] = []
        for g in groups:
            for pv in pitches:
                for tv in thr:
                    pts_l.append(Point({r: tv for r in g},
                                       {r: pv for r in g if stand.rotor(r).pitch_channel
                                        is not None}))
        return Segment(kind, rotors, tuple(pts_l), st, sample)
    if kind == "ramp":
        a = _throttle(c, c.number(seg, "from", f"{p}.from", None, 0.0, 100.0), f"{p}.from", lim)
        b = _throttle(c, c.number(seg, "to", f"{p}.to", None, 0.0, 100.0), f"{p}.to", lim)
        if a == b:
            raise c.error(f"{p}.to", f"must differ from `from` ({a:g} %)")
        dur = c.number(seg, "duration_s", f"{p}.duration_s", None, 0.0, 3600.0, True)
        return Segment(kind, rotors, (), st, sample, a, b, dur,
                       c.boolean(seg, "up_and_down", f"{p}.up_and_down", False),
                       _pitch_map(c, seg, p, stand, rotors))
    thr_h = c.number(seg, "throttle", f"{p}.throttle", None, 0.0, 100.0)
    _throttle(c, thr_h, f"{p}.throttle", lim)
    dur = c.number(seg, "duration_s", f"{p}.duration_s", None, 0.0, 3600.0, True)
    return Segment(kind, rotors, (), st, sample, duration_s=dur,
                   pitch=_pitch_map(c, seg, p, stand, rotors), hold_throttle=thr_h)


def profile_from_dict(data: Mapping[str, Any], where: str = "<profile>",
                      lines: Mapping[str, int] | None = None) -> Profile:
    """Validate a parsed profile; ProfileError names where and what."""
    c = _Checker(where, lines or {})
    c.unknown(data, ("name", "stand", "limits", "settle", "run", "segment"), "")
    stand = _stand(c, data)
    lim = _limits(c, data)
    settle = _settle(c, c.table(data, "settle", "settle"), "settle", Settle())
    run_t = c.table(data, "run", "run")
    c.unknown(run_t, ("zero_s", "stall_s", "stall_throttle_pct", "failsafe_ms", "rest_rpm",
                      "rest_timeout_s", "zero_tolerance_noise"), "run")
    run = Run(c.number(run_t, "zero_s", "run.zero_s", 1.0, 0.0, 600.0),
              c.number(run_t, "stall_s", "run.stall_s", 0.5, 0.05, 60.0),
              c.number(run_t, "stall_throttle_pct", "run.stall_throttle_pct", 5.0, 0.0, 100.0),
              c.integer(run_t, "failsafe_ms", "run.failsafe_ms", 300, 30, 10000),
              c.number(run_t, "rest_rpm", "run.rest_rpm", 60.0, 0.0, 100000.0),
              c.number(run_t, "rest_timeout_s", "run.rest_timeout_s", 10.0, 0.0, 3600.0, True),
              c.number(run_t, "zero_tolerance_noise", "run.zero_tolerance_noise", 3.0, 0.0,
                       1e6, True))
    if run.zero_s and run.zero_s < settle.window_s:
        raise c.error("run.zero_s", f"must be 0 or at least settle.window_s "
                      f"({settle.window_s:g} s), got {run.zero_s:g}")
    segs = data.get("segment")
    if not isinstance(segs, list) or not segs:
        raise c.error("segment", "is required: at least one [[segment]] table")
    segments = tuple(_segment(c, s, i, stand, lim, settle) for i, s in enumerate(segs))
    name = c.string(data, "name", "name", Path(where).stem if where != "<profile>" else "bench")
    return Profile(name, stand, lim, segments, run, where, settle)


def load_profile(path: str | Path) -> Profile:
    """Read and validate a TOML profile."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ProfileError(f"{p}: cannot read the profile: {exc.strerror or exc}") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{p}: not valid TOML: {exc}") from exc
    return profile_from_dict(data, str(p), key_lines(text))


def shipped_profiles() -> dict[str, Path]:
    """The example profiles shipped with the package, by name."""
    d = importlib.resources.files("rotorlink.bench") / "profiles"  # package data
    return {Path(f.name).stem: Path(str(f)) for f in sorted(d.iterdir(), key=lambda f: f.name)
            if f.name.endswith(".toml")}

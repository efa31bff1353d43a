"""Faults: the ``--fault`` syntax, scenario files, and their mapping onto
the C engine's fault slots."""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rotorlink.sim.errors import ScenarioError

# kind -> (C slot, {param: (default, allowed values or None)}); the C
# arguments a, b, c, d are the parameters in this order.
_DIRS = {"both": 3, "rx": 1, "tx": 2}
_MODES = {"bitflip": 0, "insert": 1, "delete": 2, "burst": 3}
_HX_MODES = {"not_ready": 0, "frozen": 1}
_GPS_LOSS = {"silent": 0, "nofix": 1}
_RC_LOSS = {"silent": 0, "failsafe": 1}

Choice = dict[str, int] | None
KINDS: dict[str, tuple[int, dict[str, tuple[Any, Choice]]]] = {
    "link_drop": (0, {"dir": ("both", _DIRS)}),
    "corrupt": (1, {"rate": (0.01, None), "mode": ("bitflip", _MODES), "burst_len": (8, None),
                    "dir": ("both", _DIRS)}),
    "baud_mismatch": (2, {"ratio": (1.05, None)}),
    "latency": (3, {"ms": (20.0, None), "jitter_ms": (0.0, None)}),
    "imu_stuck": (4, {}),
    "imu_absent": (5, {}),
    "gps_loss": (6, {"mode": ("silent", _GPS_LOSS)}),
    "gps_glitch": (7, {"north_m": (50.0, None), "east_m": (0.0, None), "bad_checksum": (0, None)}),
    "sonar_no_echo": (8, {}),
    "hx711_stuck": (9, {"channel": (0, None), "mode": ("not_ready", _HX_MODES)}),
    "esc_failure": (10, {"rotor": (0, None)}),
    "loop_hang": (11, {}),
    "brownout": (12, {}),
    "rc_loss": (13, {"mode": ("silent", _RC_LOSS)}),
}
ONE_SHOT = {"brownout"}
_RANGES: dict[tuple[str, str], tuple[float, float]] = {
    ("corrupt", "rate"): (0.0, 1.0),
    ("corrupt", "burst_len"): (1, 255),
    ("baud_mismatch", "ratio"): (0.5, 2.0),
    ("latency", "ms"): (0.0, 10000.0),
    ("latency", "jitter_ms"): (0.0, 10000.0),
    ("hx711_stuck", "channel"): (0, 1),
    ("esc_failure", "rotor"): (0, 1),
    ("gps_glitch", "bad_checksum"): (0, 1),
    ("gps_glitch", "north_m"): (-1e6, 1e6),
    ("gps_glitch", "east_m"): (-1e6, 1e6),
}


@dataclass(frozen=True)
class Fault:
    """One fault: kind, parameters, and when (board ms; duration None = forever)."""

    kind: str
    params: dict[str, Any] = field(default_factory=dict)
    at_ms: float = 0.0
    duration_ms: float | None = None

    def args(self) -> tuple[int, float, float, float, float]:
        """The C slot and its four arguments."""
        slot, spec = KINDS[self.kind]
        vals: list[float] = []
        for name, (default, choice) in spec.items():
            v = self.params.get(name, default)
            vals.append(float(choice[v]) if choice is not None else float(v))
        while len(vals) < 4:
            vals.append(0.0)
        return slot, vals[0], vals[1], vals[2], vals[3]

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"kind": self.kind, "at_ms": self.at_ms, **self.params}
        if self.duration_ms is not None:
            d["duration_ms"] = self.duration_ms
        return d


def make_fault(kind: str, params: dict[str, Any], at_ms: float = 0.0,
               duration_ms: float | None = None, where: str = "fault") -> Fault:
    """Checks a fault's kind and parameters; raises ScenarioError naming them."""
    if kind not in KINDS:
        raise ScenarioError(f"{where}: unknown fault kind {kind!r} "
                            f"(known: {', '.join(sorted(KINDS))})")
    spec = KINDS[kind][1]
    clean: dict[str, Any] = {}
    for name, value in params.items():
        if name not in spec:
            allowed = ", ".join(spec) or "none"
            raise ScenarioError(f"{where}: {kind}: unknown parameter {name!r} "
                                f"(allowed: {allowed})")
        _default, choice = spec[name]
        if choice is not None:
            if value not in choice:
                raise ScenarioError(f"{where}: {kind}.{name}: must be one of "
                                    f"{', '.join(choice)}, got {value!r}")
            clean[name] = value
            continue
        if isinstance(value, str):
            try:
                value = float(value)
            except ValueError:
                raise ScenarioError(
                    f"{where}: {kind}.{name}: must be a number, got {value!r}") from None
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ScenarioError(f"{where}: {kind}.{name}: must be a number, got {value!r}")
        lo, hi = _RANGES.get((kind, name), (-1e12, 1e12))
        if not lo <= value <= hi:
            raise ScenarioError(
                f"{where}: {kind}.{name}: must be within {lo:g}..{hi:g}, got {value:g}")
        clean[name] = value
    if not isinstance(at_ms, int | float) or isinstance(at_ms, bool) or at_ms < 0:
        raise ScenarioError(f"{where}: at_ms must be a number >= 0, got {at_ms!r}")
    bad_duration = isinstance(duration_ms, bool) or not isinstance(duration_ms, int | float) \
        or duration_ms <= 0
    if duration_ms is not None and bad_duration:
        raise ScenarioError(f"{where}: duration_ms must be a number > 0, got {duration_ms!r}")
    return Fault(kind, clean, float(at_ms), None if duration_ms is None else float(duration_ms))


_SPEC = re.compile(r"^(?P<kind>[a-z0-9_]+)(?::(?P<params>[^@]*))?"
                   r"(?:@(?P<at>[0-9.]+)(?:\+(?P<dur>[0-9.]+))?)?$")


def parse_spec(text: str) -> Fault:
    """``NAME[:key=val,...][@START_MS[+DURATION_MS]]``."""
    m = _SPEC.match(text.strip())
    if not m:
        raise ScenarioError(
            f"--fault {text!r}: expected NAME[:key=val,...][@START_MS[+DURATION_MS]]")
    params: dict[str, Any] = {}
    if m.group("params"):
        for item in m.group("params").split(","):
            if "=" not in item:
                raise ScenarioError(f"--fault {text!r}: parameter {item!r} is not key=value")
            k, v = item.split("=", 1)
            params[k.strip()] = _auto(v.strip())
    at = float(m.group("at")) if m.group("at") else 0.0
    dur = float(m.group("dur")) if m.group("dur") else None
    return make_fault(m.group("kind"), params, at, dur, where=f"--fault {text!r}")


def _auto(v: str) -> Any:
    try:
        return int(v)
    except ValueError:
        pass
    try:
        return float(v)
    except ValueError:
        return v


@dataclass(frozen=True)
class PilotStep:
    """The scripted pilot from board time at_ms on: sticks and switches (us,
    receiver channels from 0), the takeover switch, the receiver's failsafe."""

    at_ms: float
    channels: tuple[int, ...] | None = None
    takeover: bool | None = None
    failsafe: bool = False


def _pilot_step(entry: dict[str, Any], where: str) -> PilotStep:
    allowed = {"at_ms", "channels", "takeover", "failsafe"}
    extra = set(entry) - allowed
    if extra:
        raise ScenarioError(f"{where}: [[pilot]]: unknown key(s) {', '.join(sorted(extra))} "
                            f"(allowed: {', '.join(sorted(allowed))})")
    at = entry.get("at_ms")
    if isinstance(at, bool) or not isinstance(at, int | float) or at < 0:
        raise ScenarioError(f"{where}: [[pilot]]: at_ms must be a number >= 0, got {at!r}")
    ch = entry.get("channels")
    bad_ch = ch is not None and (not isinstance(ch, list) or not 1 <= len(ch) <= 16 or any(
        isinstance(v, bool) or not isinstance(v, int) or not 800 <= v <= 2200 for v in ch))
    if bad_ch:
        raise ScenarioError(f"{where}: [[pilot]]: channels must be 1..16 integers "
                            f"in 800..2200 us, got {ch!r}")
    for key in ("takeover", "failsafe"):
        v = entry.get(key)
        if v is not None and not isinstance(v, bool):
            raise ScenarioError(f"{where}: [[pilot]]: {key} must be true or false, got {v!r}")
    return PilotStep(float(at), None if ch is None else tuple(ch), entry.get("takeover"),
                     bool(entry.get("failsafe", False)))


def load_pilot(path: str | Path) -> list[PilotStep]:
    """The ``[[pilot]]`` steps of a scenario file (checked by load_scenario too)."""
    p = Path(path)
    data = tomllib.loads(p.read_text(encoding="utf-8"))
    text = p.read_text(encoding="utf-8")
    headers = [no for no, line in enumerate(text.splitlines(), start=1)
               if line.strip().startswith("[[pilot]]")]
    steps = data.get("pilot", [])
    if not isinstance(steps, list):
        raise ScenarioError(f"{p}: 'pilot' must be an array of tables ([[pilot]])")
    return [_pilot_step(dict(e), f"{p}:{headers[i]}" if i < len(headers) else str(p))
            for i, e in enumerate(steps)]


def load_scenario(path: str | Path) -> list[Fault]:
    """A TOML schedule: ``[[fault]]`` tables with kind, at_ms, duration_ms and
    parameters, and ``[[pilot]]`` steps (read with load_pilot)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ScenarioError(f"{p}: cannot read the scenario file: {e.strerror or e}") from e
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{p}: not valid TOML: {e}") from e
    extra = set(data) - {"fault", "pilot"}
    if extra:
        raise ScenarioError(f"{p}: unknown table(s) {', '.join(sorted(extra))}: "
                            "a scenario holds [[fault]] and [[pilot]] entries")
    load_pilot(p)  # checked here too, so every error shows at start
    entries = data.get("fault", [])
    if not isinstance(entries, list):
        raise ScenarioError(f"{p}: 'fault' must be an array of tables ([[fault]])")
    # line of each [[fault]] header, in order
    headers = [no for no, line in enumerate(text.splitlines(), start=1)
               if line.strip().startswith("[[fault]]")]
    out: list[Fault] = []
    for i, entry in enumerate(entries):
        line = headers[i] if i < len(headers) else None
        where = f"{p}:{line}" if line else f"{p}: fault #{i + 1}"
        fields = dict(entry)
        kind = fields.pop("kind", None)
        if kind is None:
            raise ScenarioError(f"{where}: [[fault]] #{i + 1} has no 'kind'")
        at = fields.pop("at_ms", None)
        if at is None:
            raise ScenarioError(f"{where}: [[fault]] #{i + 1} ({kind}) has no 'at_ms'")
        dur = fields.pop("duration_ms", None)
        out.append(make_fault(kind, fields, at, dur, where=where))
    return out

"""The mixer: a `Command` (u_lat, u_lon, u_thr, u_ped) to pulse widths, from
a TOML file (the coaxial helicopter's is `coaxial.toml` next to this module;
its comments explain every sign against the emulator's rig).

    [[channel]]
    channel = 0            # board output 0..7
    kind = "motor"         # motor | servo
    min_us, max_us, neutral_us, failsafe_us, disarmed_us
    gain_us = { u_thr = 1000.0, u_ped = 50.0 }   # pulse = neutral + sum(gain * u)

A file that does not validate raises ConfigError naming the file, the
channel entry and the key.
"""

from __future__ import annotations

import importlib.resources
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rotorlink.fly.control import Command
from rotorlink.fly.errors import ConfigError

DEFAULT_MIXER = Path(str(importlib.resources.files("rotorlink.fly") / "coaxial.toml"))
INPUTS = ("u_lat", "u_lon", "u_thr", "u_ped")
OUTPUT_CHANNELS = 8


@dataclass(frozen=True)
class MixChannel:
    channel: int
    name: str
    kind: str
    min_us: int
    max_us: int
    neutral_us: int
    failsafe_us: int
    disarmed_us: int
    gains: tuple[float, float, float, float]


@dataclass(frozen=True)
class Mixer:
    path: str
    channels: tuple[MixChannel, ...]
    output_rate_hz: int

    def pulses(self, cmd: Command) -> dict[int, int]:
        u = (cmd.u_lat, cmd.u_lon, cmd.u_thr, cmd.u_ped)
        out: dict[int, int] = {}
        for ch in self.channels:
            v = ch.neutral_us + sum(g * x for g, x in zip(ch.gains, u, strict=True))
            out[ch.channel] = round(min(max(v, ch.min_us), ch.max_us))
        return out

    def disarmed(self) -> dict[int, int]:
        return {ch.channel: ch.disarmed_us for ch in self.channels}

    @property
    def motors(self) -> tuple[int, ...]:
        return tuple(ch.channel for ch in self.channels if ch.kind == "motor")


def _int(where: str, d: dict[str, Any], key: str) -> int:
    if key not in d:
        raise ConfigError(f"{where}: missing {key}")
    v = d[key]
    if not isinstance(v, int) or isinstance(v, bool):
        raise ConfigError(f"{where}: {key} must be an integer, got {v!r}")
    return v


def load_mixer(path: str | Path = DEFAULT_MIXER) -> Mixer:
    p = str(path)
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read mixer: {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from exc
    unknown = set(data) - {"channel", "output_rate_hz"}
    if unknown:
        raise ConfigError(f"{p}: unknown key(s) {', '.join(sorted(unknown))}")
    rate = data.get("output_rate_hz", 50)
    if not isinstance(rate, int) or not 50 <= rate <= 333:
        raise ConfigError(f"{p}: output_rate_hz must be an integer 50..333 (servos), got {rate!r}")
    entries = data.get("channel")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{p}: no [[channel]] entries")
    chans: list[MixChannel] = []
    seen: set[int] = set()
    for i, e in enumerate(entries, start=1):
        where = f"{p}: channel entry {i}"
        if not isinstance(e, dict):
            raise ConfigError(f"{where}: not a table")
        allowed = {"channel", "name", "kind", "min_us", "max_us", "neutral_us", "failsafe_us",
                   "disarmed_us", "gain_us"}
        extra = set(e) - allowed
        if extra:
            raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(extra))}")
        ch = _int(where, e, "channel")
        if not 0 <= ch < OUTPUT_CHANNELS:
            raise ConfigError(f"{where}: channel {ch} not in 0..{OUTPUT_CHANNELS - 1}")
        if ch in seen:
            raise ConfigError(f"{where}: channel {ch} listed twice")
        seen.add(ch)
        kind = e.get("kind")
        if kind not in ("motor", "servo"):
            raise ConfigError(f"{where}: kind must be \"motor\" or \"servo\", got {kind!r}")
        lo, hi = _int(where, e, "min_us"), _int(where, e, "max_us")
        neutral, fs, dis = (_int(where, e, k) for k in ("neutral_us", "failsafe_us",
                                                         "disarmed_us"))
        if not 500 <= lo <= hi <= 2500:
            raise ConfigError(f"{where}: need 500 <= min_us <= max_us <= 2500")
        for k, v in (("neutral_us", neutral), ("failsafe_us", fs), ("disarmed_us", dis)):
            if not lo <= v <= hi:
                raise ConfigError(f"{where}: {k} {v} outside {lo}..{hi}")
        gains_in = e.get("gain_us", {})
        if not isinstance(gains_in, dict):
            raise ConfigError(f"{where}: gain_us must be a table")
        for k, v in gains_in.items():
            if k not in INPUTS:
                raise ConfigError(f"{where}: gain_us.{k}: not an input "
                                  f"(one of {', '.join(INPUTS)})")
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise ConfigError(f"{where}: gain_us.{k} must be a number, got {v!r}")
        gains = tuple(float(gains_in.get(k, 0.0)) for k in INPUTS)
        chans.append(MixChannel(ch, str(e.get("name", f"channel {ch}")), kind, lo, hi, neutral,
                                fs, dis, gains))  # type: ignore[arg-type]
    return Mixer(p, tuple(chans), rate)

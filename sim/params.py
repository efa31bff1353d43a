"""Rig parameter files (``--params FILE``): TOML, checked against the C
parameter table, with errors naming the file, the line and the key."""

from __future__ import annotations

import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rotorlink.sim.errors import ParamsError

# TOML string values and their numbers in the C table.
ENUMS: dict[str, dict[str, int]] = {
    "rc.protocol": {"none": 0, "sbus": 1, "ppm": 2},
}
# keys given as one TOML array, spread over C fields
ARRAYS: dict[str, tuple[str, ...]] = {
    "coaxial.inertia": ("coaxial.Ixx", "coaxial.Iyy", "coaxial.Izz"),
}
# free-form tables a writer may add (the bench fit's statistics, provenance)
IGNORED_TABLES = ("meta",)

_HEADER = re.compile(r"^\s*\[\[?\s*([^\]]+?)\s*\]\]?\s*(#.*)?$")
_KEY = re.compile(r"^\s*([A-Za-z0-9_.\"' -]+?)\s*=")


def key_lines(text: str) -> dict[str, int]:
    """Line number (1-based) of every dotted key assigned in a TOML text."""
    lines: dict[str, int] = {}
    table = ""
    for no, line in enumerate(text.splitlines(), start=1):
        m = _HEADER.match(line)
        if m:
            table = m.group(1).replace('"', "").replace("'", "").replace(" ", "")
            lines.setdefault(table, no)
            continue
        m = _KEY.match(line)
        if m:
            key = m.group(1).replace('"', "").replace("'", "").replace(" ", "")
            full = f"{table}.{key}" if table else key
            lines.setdefault(full, no)
    return lines


def _flatten(obj: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in obj.items():
        name = f"{prefix}.{k}" if prefix else k
        if isinstance(v, Mapping):
            out.update(_flatten(v, name))
        else:
            out[name] = v
    return out


def resolve(data: Mapping[str, Any], known: Mapping[str, tuple[float, float]], where: str,
            lines: Mapping[str, int] | None = None) -> dict[str, float]:
    """Turns a parsed TOML document into C parameter values.

    ``known`` maps each C parameter name to its (min, max). ``where`` names
    the source in errors ("fit.toml"); ``lines`` gives each key's line.
    """
    lines = lines or {}

    def err(key: str, msg: str) -> ParamsError:
        line = lines.get(key)
        if line is None:
            # the nearest enclosing table's line
            parts = key.split(".")
            while parts and line is None:
                parts.pop()
                line = lines.get(".".join(parts))
        loc = f"{where}:{line}" if line else where
        return ParamsError(f"{loc}: {key}: {msg}")

    flat = {k: v for k, v in _flatten(data).items() if k.split(".")[0] not in IGNORED_TABLES}
    out: dict[str, float] = {}
    rotor = data.get("rotor")
    if isinstance(rotor, Mapping) and "upper" in rotor and "lower" not in rotor:
        out["rotor.lower.present"] = 0.0  # a stand file with one rotor
    for key, value in flat.items():
        if key in ARRAYS:
            names = ARRAYS[key]
            if not isinstance(value, list) or len(value) != len(names):
                raise err(key, f"must be an array of {len(names)} numbers, got {value!r}")
            for name, v in zip(names, value, strict=True):
                out[name] = _number(v, key, err)
            continue
        if key in ENUMS:
            if not isinstance(value, str) or value not in ENUMS[key]:
                choices = ", ".join(repr(c) for c in ENUMS[key])
                raise err(key, f"must be one of {choices}, got {value!r}")
            out[key] = float(ENUMS[key][value])
            continue
        if key not in known:
            close = [k for k in known if k.rsplit(".", 1)[-1] == key.rsplit(".", 1)[-1]]
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise err(key, f"unknown parameter{hint}")
        out[key] = _number(value, key, err)
    for key, v in out.items():
        lo, hi = known[key]
        if not lo <= v <= hi:
            src = next((k for k, names in ARRAYS.items() if key in names), key)
            raise err(src, f"must be within {lo:g}..{hi:g}, got {v:g}")
    return out


def _number(v: Any, key: str, err: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise err(key, f"must be a number, got {type(v).__name__} {v!r}")
    return float(v)


def load(path: str | Path, known: Mapping[str, tuple[float, float]]) -> dict[str, float]:
    """Reads and checks a parameter file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ParamsError(f"{p}: cannot read the parameter file: {e.strerror or e}") from e
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ParamsError(f"{p}: not valid TOML: {e}") from e
    return resolve(data, known, str(p), key_lines(text))

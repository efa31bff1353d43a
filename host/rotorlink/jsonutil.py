"""Strict JSON for everything rotorlink prints or writes (RFC 8259).

Python's json module writes ``NaN``, ``Infinity`` and ``-Infinity`` by
default, which no other JSON parser accepts (JavaScript's JSON.parse, jq,
serde_json). Here a value that is not a finite number is ``null`` ("no
value"), numpy scalars and arrays become plain numbers and lists, paths
strings, and anything else that is not JSON raises TypeError instead of
being guessed.

    >>> from rotorlink.jsonutil import dumps
    >>> dumps({"rms": float("nan"), "peak": float("inf"), "n": 3})
    '{"rms": null, "peak": null, "n": 3}'
"""

from __future__ import annotations

import json
import math
import os
from typing import Any

__all__ = ["dump", "dumps", "strict"]


def strict(obj: Any) -> Any:
    """`obj` with every non-finite float as None, numpy values as Python ones
and paths as strings."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, bool | int | str) or obj is None:
        return obj
    if isinstance(obj, dict):
        return {k: strict(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [strict(v) for v in obj]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    tolist = getattr(obj, "tolist", None)  # numpy scalars and arrays, without importing numpy
    if callable(tolist):
        return strict(tolist())
    raise TypeError(f"{type(obj).__name__} is not JSON: {obj!r}")


def dumps(obj: Any, **kwargs: Any) -> str:
    """json.dumps of strict(obj); refuses NaN/Infinity if any remained."""
    return json.dumps(strict(obj), allow_nan=False, **kwargs)


def dump(obj: Any, fp: Any, **kwargs: Any) -> None:
    """json.dump of strict(obj) to a text file."""
    json.dump(strict(obj), fp, allow_nan=False, **kwargs)

"""Strict JSON everywhere: `null` for no value, never NaN or Infinity (which
JSON.parse, jq or serde_json reject), and `monitor --once --json`."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rotorlink.jsonutil import dumps, strict


def strict_loads(text: str) -> object:
    def refuse(name: str) -> object:
        raise ValueError(f"not strict JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_non_finite_numbers_are_null_and_numpy_is_plain() -> None:
    text = dumps({"nan": math.nan, "inf": np.float64("inf"), "neg": -math.inf,
                  "arr": np.array([1.5, np.nan]), "i": np.int16(-3), "path": Path("/a/b"),
                  "t": (1, 2.5), "ok": True, "none": None})
    assert strict_loads(text) == {"nan": None, "inf": None, "neg": None, "arr": [1.5, None],
                                  "i": -3, "path": "/a/b", "t": [1, 2.5], "ok": True,
                                  "none": None}
    with pytest.raises(TypeError, match="set is not JSON"):
        strict({"s": {1, 2}})


def test_monitor_once_json() -> None:
    r = subprocess.run([sys.executable, "-m", "rotorlink", "monitor", "--sim", "still", "--once",
                        "--json"], capture_output=True, text=True, timeout=180, check=False)
    assert r.returncode == 0, r.stderr
    snap = strict_loads(r.stdout)
    assert isinstance(snap, dict)
    assert snap["board"]["platform"] == "HOST_EMULATOR"
    assert snap["board"]["status"]["arm_state"] == "DISARMED"
    imu = snap["streams"]["IMU"]
    # the catalogue's nominal 1000 Hz, counted over the one-second window
    assert 800 < imu["rate_hz"] < 1200 and imu["count"] > 500
    assert imu["units"]["accel"] == "m/s^2"
    ax, ay, az = imu["last"]["accel"]
    assert az == pytest.approx(-9.80665, abs=0.5) and abs(ax) < 0.5 and abs(ay) < 0.5
    assert snap["streams"]["STATUS"]["last"]["arm_state"] == "DISARMED"  # enums by name
    assert snap["alerts"] == []


def test_monitor_json_needs_a_window() -> None:
    r = subprocess.run([sys.executable, "-m", "rotorlink", "monitor", "-", "--json"],
                       capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 1
    assert r.stderr.strip() == ("rotorlink: error: --json prints one snapshot: give --once or "
                                "--duration S")

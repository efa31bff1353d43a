"""Plot a few channels of a rotorlink MCAP file, read back with the mcap
library: what Foxglove's plot and map panels show of the same file. Makes the
README's picture: ``python tools/plot_mcap.py run.mcap -o docs/mcap-channels.png``."""

from __future__ import annotations

import argparse
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from rotorlink.export.mcapfile import GPS_FIX_TOPIC, TOPIC_PREFIX, read_mcap


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("file", type=Path)
    ap.add_argument("-o", "--out", type=Path, required=True)
    args = ap.parse_args(argv)
    topics: dict[str, list[tuple[int, dict[str, Any]]]] = defaultdict(list)
    for topic, _log, pub, obj in read_mcap(args.file):
        topics[topic].append((pub, obj))
    t0 = min(v[0][0] for v in topics.values())
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), constrained_layout=True)
    fig.suptitle(f"{args.file.name}: channels of the MCAP file as read back with the mcap "
                 "library (publish time = board time on the host clock)")

    def series(topic: str, key: str, idx: int | None = None) -> tuple[list[float], list[float]]:
        rows = topics.get(TOPIC_PREFIX + topic, [])
        ts = [(p - t0) / 1e9 for p, _ in rows]
        vs = [o[key][idx] if idx is not None else o[key] for _, o in rows]
        return ts, vs

    ax = axes[0][0]
    for i, axis in enumerate("xyz"):
        ax.plot(*series("IMU", "accel", i), lw=0.7, label=f"accel {axis}")
    ax.set(title="/rotorlink/IMU", xlabel="time (s)", ylabel="acceleration (m/s²)")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[0][1]
    ax.plot(*series("LOADCELL", "value", 0), lw=0.9, label="cell 0: thrust (N)")
    ax.plot(*series("LOADCELL", "value", 1), lw=0.9, label="cell 1: torque (N·m)")
    ax.set(title="/rotorlink/LOADCELL", xlabel="time (s)", ylabel="SI value")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[1][0]
    for ch in (0, 1):
        ax.plot(*series("RPM", "rpm", ch), lw=0.9, label=f"rotor {ch} (rpm)")
    ax.set(title="/rotorlink/RPM", xlabel="time (s)", ylabel="speed (rpm)")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[1][1]
    fixes = topics.get(GPS_FIX_TOPIC, [])
    if fixes:
        lat0, lon0 = fixes[0][1]["latitude"], fixes[0][1]["longitude"]
        k = math.pi / 180 * 6_371_000.0  # metres per degree of latitude
        east = [(o["longitude"] - lon0) * k * math.cos(math.radians(lat0)) for _, o in fixes]
        north = [(o["latitude"] - lat0) * k for _, o in fixes]
        ax.plot(east, north, ".", ms=3, label=f"foxglove.LocationFix, from {lat0:.6f} N "
                f"{lon0:.6f} E")
        ax.set_aspect("equal", adjustable="datalim")
    ax.set(title=GPS_FIX_TOPIC + " (what the map panel plots)", xlabel="east (m)",
           ylabel="north (m)")
    ax.legend(loc="upper right", fontsize=8)
    fig.savefig(args.out, dpi=90)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""PNG plots of a flight log, reference against actual (the coaxial
helicopter paper's figures 7-10): position track, height, roll, pitch and
heading. "Actual" is the emulator's truth when the log has it (truth.csv),
and the host's estimate otherwise (both are drawn when there is truth)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from rotorlink.fly.mission import Mission


def _read(path: Path) -> dict[str, list[float]]:
    cols: dict[str, list[float]] = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            for k, v in row.items():
                try:
                    cols.setdefault(k, []).append(float(v))
                except ValueError:
                    cols.setdefault(k, []).append(math.nan)
    return cols


def plot_flight(log_dir: str | Path, mission: Mission | None = None) -> list[str]:
    """Write track.png, height.png, attitude.png (roll, pitch, heading) into log_dir."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = Path(log_dir)
    f = _read(d / "flight.csv")
    if not f.get("t_us"):
        return []
    tr = _read(d / "truth.csv") if (d / "truth.csv").exists() else None
    t = [(x - f["t_us"][0]) / 1e6 for x in f["t_us"]]
    tt = [(x - f["t_us"][0]) / 1e6 for x in tr["truth_t_us"]] if tr else []
    out: list[str] = []

    fig, ax = plt.subplots(figsize=(7, 6))
    ax.plot(f["ref_east"], f["ref_north"], "k--", lw=1, label="reference")
    ax.plot(f["east"], f["north"], "b", lw=1, label="estimate")
    if tr:
        ax.plot(tr["east"], tr["north"], "r", lw=1, label="actual (emulator truth)")
    if mission is not None:
        for leg in mission.legs:
            if leg.command == "NAV_WAYPOINT":
                ax.plot(leg.east, leg.north, "ko")
                ax.annotate(f"WP{leg.seq}", (leg.east, leg.north), textcoords="offset points",
                            xytext=(5, 5))
    ax.plot(0, 0, "g^", ms=10, label="home H")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title("Position track")
    ax.axis("equal")
    ax.grid(True)
    ax.legend()
    out.append(str(d / "track.png"))
    fig.savefig(out[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(t, [-x for x in f["ref_down"]], "k--", lw=1, label="reference")
    ax.plot(t, [-x for x in f["down"]], "b", lw=1, label="estimate")
    if tr:
        ax.plot(tt, [-x for x in tr["down"]], "r", lw=1, label="actual (emulator truth)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("height above home (m)")
    ax.set_title("Height")
    ax.grid(True)
    ax.legend()
    out.append(str(d / "height.png"))
    fig.savefig(out[-1], dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for ax, key, label in zip(axes, ("roll", "pitch", "yaw"), ("roll", "pitch", "heading"),
                              strict=True):
        ax.plot(t, [math.degrees(x) for x in f[f"ref_{key}"]], "k--", lw=1, label="reference")
        ax.plot(t, [math.degrees(x) for x in f[key]], "b", lw=1, label="estimate")
        if tr:
            ax.plot(tt, [math.degrees(x) for x in tr[key]], "r", lw=1, label="actual")
        ax.set_ylabel(f"{label} (deg)")
        ax.grid(True)
        ax.legend(loc="upper right")
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title("Attitude")
    out.append(str(d / "attitude.png"))
    fig.savefig(out[-1], dpi=110)
    plt.close(fig)
    return out

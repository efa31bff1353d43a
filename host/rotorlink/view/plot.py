"""Drawing the viewer: nine panels from a ViewState snapshot.

`draw(fig, state)` (re)draws a matplotlib Figure; `render_png(state, path)`
does it headless with the Agg backend; `show(listener)` animates it in a
window. matplotlib is imported inside the functions: importing this
module chooses no backend.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from rotorlink.view.state import LinkStats, ViewState

WINDOW_S = 30.0
"""Seconds of history shown on the time axes."""
REFRESH_S = 0.25

_PANELS = (
    ("attitude (estimate)", "deg", ("roll", "pitch", "yaw")),
    ("body rates", "deg/s", ("p", "q", "r")),
    ("accelerations", "m/s²", ("ax", "ay", "az")),
    ("altitude", "m", ("alt_sonar", "alt_gps")),
    ("position track", "north m", ()),
    ("outputs", "µs", tuple(f"out{i}" for i in range(8))),
    ("bench: load cells", "N | N·m", ("thrust", "torque")),
    ("bench: rotor speed and power", "rpm", ("rpm0", "rpm1")),
    ("link", "", ()),
)


def _link_text(link: LinkStats, rate: float, status: dict[str, Any], now: float) -> str:
    age = f"{now - link.last_s:.1f} s ago" if link.last_s is not None else "nothing yet"
    lines = [
        f"format: {', '.join(sorted(link.formats)) or '-'}",
        f"from: {', '.join(sorted(link.sources)) or '-'}",
        f"datagrams: {link.datagrams}  ({link.bytes} B)",
        f"messages: {link.messages}  ({rate:.0f}/s)",
        f"lost: {link.lost}  ({link.loss_percent:.2f} %)",
        f"decode errors: {link.errors}",
        f"last datagram: {age}",
    ]
    if status:
        armed = "ARMED" if status.get("armed") else "disarmed"
        lines.append(f"board: {armed}, failsafe {status.get('failsafe', '?')}")
        if "load_percent" in status:
            lines.append(f"board load: {status['load_percent']:.1f} %")
    return "\n".join(lines)


def draw(fig: Any, state: ViewState, window_s: float = WINDOW_S) -> None:
    """Draw every panel of `state` onto `fig` (cleared first)."""
    series, link, status = state.snapshot()
    rate = state.message_rate()
    now = time.monotonic()
    t0 = link.first_s or now
    t_end = (link.last_s or now) - t0
    fig.clear()
    axes = fig.subplots(3, 3)
    for ax, (title, unit, names) in zip(axes.flat, _PANELS, strict=True):
        ax.set_title(title, fontsize=9)
        ax.tick_params(labelsize=7)
        if title == "link":
            ax.axis("off")
            ax.text(0.0, 1.0, _link_text(link, rate, status, now), va="top", ha="left",
                    family="monospace", fontsize=8, transform=ax.transAxes)
            continue
        if title == "position track":
            pts_n = series["north"]
            pts_e = series["east"]
            if pts_n:
                ax.plot([v for _, v in pts_e], [v for _, v in pts_n], lw=1.0)
                ax.plot([pts_e[-1][1]], [pts_n[-1][1]], "o", ms=4)
            ax.set_xlabel("east m", fontsize=7)
            ax.set_ylabel(unit, fontsize=7)
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(True, alpha=0.3)
            continue
        drawn = False
        for name in names:
            pts = series[name]
            if not pts:
                continue
            ts = [t - t0 for t, _ in pts]
            keep = next((i for i, t in enumerate(ts) if t >= t_end - window_s), 0)
            ax.plot(ts[keep:], [v for _, v in pts[keep:]], lw=0.8, label=name)
            drawn = True
        if title.startswith("bench: rotor"):
            twin = ax.twinx()
            twin.tick_params(labelsize=7)
            for name, style in (("voltage", "C2--"), ("current", "C3--")):
                pts = series[name]
                if pts:
                    twin.plot([t - t0 for t, _ in pts], [v for _, v in pts], style, lw=0.8,
                              label=name)
            twin.set_ylabel("V | A", fontsize=7)
            if series["voltage"] or series["current"]:
                twin.legend(fontsize=6, loc="lower right")
        ax.set_ylabel(unit, fontsize=7)
        ax.grid(True, alpha=0.3)
        if drawn:
            ax.legend(fontsize=6, loc="upper left", ncol=4 if len(names) > 4 else 1)
        else:
            ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes,
                    fontsize=8, color="0.5")
    fig.suptitle("rotorlink telemetry", fontsize=10)
    fig.tight_layout()


def render_png(state: ViewState, path: str | Path, window_s: float = WINDOW_S) -> Path:
    """Draw `state` headless (Agg) into a PNG file."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(14, 9), dpi=90)
    FigureCanvasAgg(fig)
    draw(fig, state, window_s)
    out = Path(path)
    fig.savefig(out)
    return out


def show(state: ViewState, window_s: float = WINDOW_S, duration: float | None = None) -> None:
    """An interactive window redrawn every REFRESH_S until closed (or `duration`)."""
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(14, 9))
    start = time.monotonic()
    while plt.fignum_exists(fig.number):
        draw(fig, state, window_s)
        plt.pause(REFRESH_S)
        if duration is not None and time.monotonic() - start >= duration:
            break
    plt.close(fig)

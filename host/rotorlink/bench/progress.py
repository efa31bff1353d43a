"""Progress of a long run: the segment, the time left, the live values and
the margin to each limit. One line refreshed in place on a terminal (rich),
plain lines (one every `every_s` seconds of wall time) otherwise."""

from __future__ import annotations

import sys
import time
from typing import IO

from rotorlink.bench.runner import Progress


def format_progress(p: Progress) -> str:
    thr = " ".join(f"{k} {v:4.1f}%" for k, v in p.throttle.items()) or "0%"
    rpm = " ".join(f"{v:6.0f}" for v in p.rpm.values())
    margins = " ".join(f"{k} {v * 100:3.0f}%" for k, v in p.margins.items())
    return (f"{p.label} | {p.time_left_s:5.1f} s left | throttle {thr} | T {p.thrust:7.3f} N "
            f"Q {p.torque:7.4f} N*m rpm {rpm} | {p.voltage:5.2f} V {p.current:5.2f} A | "
            f"margin {margins}")


class ProgressPrinter:
    """Callable for `run_profile(progress=...)`."""

    def __init__(self, stream: IO[str] | None = None, live: bool | None = None,
                 every_s: float = 1.0) -> None:
        self.stream = stream or sys.stderr
        self.live = self.stream.isatty() if live is None else live
        self.every_s = every_s if not self.live else 0.1
        self._last = 0.0
        self._live = None
        if self.live:
            from rich.console import Console
            from rich.live import Live

            self._live = Live("", console=Console(file=self.stream), auto_refresh=False,
                              transient=False)
            self._live.start()

    def __call__(self, p: Progress) -> None:
        now = time.monotonic()
        if now - self._last < self.every_s:
            return
        self._last = now
        line = format_progress(p)
        if self._live is not None:
            self._live.update(line, refresh=True)
        else:
            print(line, file=self.stream, flush=True)

    def close(self) -> None:
        if self._live is not None:
            self._live.stop()
            self._live = None

"""`serve()`: keep one board forwarded for as long as asked, across board
resets and lost links (what `rotorlink forward` runs)."""

from __future__ import annotations

import time
from collections.abc import Callable

from rotorlink.board import Board, connect
from rotorlink.errors import BoardReset, RotorlinkError
from rotorlink.forward.core import Forwarder, ForwarderStats

RECONNECT_INTERVAL_S = 0.5
POLL_S = 0.05


def _connect(url: str, timeout: float, baudrate: int, link_timeout: float) -> Board:
    # the Board re-opens the session after a reset itself and says so once,
    # from check(), with BoardReset(reopened=True)
    return connect(url, timeout=timeout, baudrate=baudrate, link_timeout=link_timeout,
                   reopen_on_reset=True)


def serve(
    url: str,
    forwarder: Forwarder,
    *,
    duration: float | None = None,
    timeout: float = 1.0,
    baudrate: int = 921600,
    link_timeout: float = 2.0,
    say: Callable[[str], None] = print,
    stats_interval: float = 0.0,
    stop: Callable[[], bool] = lambda: False,
) -> ForwarderStats:
    """Connect to `url`, forward until `duration` s have passed (None: until
    `stop()` is true or Ctrl-C). A lost board is reconnected every
    RECONNECT_INTERVAL_S (said once each way); after a board reset the Board
    re-opens the session (reopen_on_reset) and forwarding goes on. The first
    connection's failure is raised."""
    deadline = None if duration is None else time.monotonic() + duration
    next_stats = time.monotonic() + stats_interval if stats_interval > 0 else None
    first = _connect(url, timeout, baudrate, link_timeout)
    forwarder.attach(first)
    board: Board | None = first
    say(f"forwarding {url} as {forwarder.format} to "
        + ", ".join(str(d.spec) for d in forwarder.destinations))
    lost_since: float | None = None
    try:
        while not stop() and (deadline is None or time.monotonic() < deadline):
            time.sleep(POLL_S)
            if next_stats is not None and time.monotonic() >= next_stats:
                next_stats += stats_interval
                say(format_stats(forwarder.stats()))
            if board is not None:
                try:
                    board.check()
                except RotorlinkError as exc:
                    if isinstance(exc, BoardReset) and exc.reopened:
                        forwarder.reset_seen.clear()
                        say("session re-opened after the board reset")
                        continue
                    say(f"{exc}; reconnecting")
                    forwarder.detach()
                    board.close(disarm=False)
                    board = None
                    lost_since = time.monotonic()
                    continue
                continue
            if lost_since is not None and time.monotonic() - lost_since < RECONNECT_INTERVAL_S:
                continue
            lost_since = time.monotonic()
            try:
                board = _connect(url, timeout, baudrate, link_timeout)
            except RotorlinkError:
                board = None
                continue
            forwarder.attach(board)
            say(f"reconnected to {url}")
    finally:
        forwarder.detach()
        if board is not None:
            board.close(disarm=False)
    return forwarder.stats()


def format_stats(st: ForwarderStats) -> str:
    """One line: what was forwarded and what was dropped, per destination."""
    parts = [f"{st.format}: frames {st.frames} messages {st.messages}"]
    for name, c in st.destinations.items():
        parts.append(
            f"{name} sent {c['datagrams']} unreachable {c['unreachable']} "
            f"full {c['dropped_full']} limited {c['rate_limited']}"
        )
    inb = st.inbound
    parts.append(
        f"inbound {inb['datagrams']} ignored {inb['ignored']} forwarded {inb['forwarded']} "
        f"refused {inb['refused']} malformed {inb['malformed']} unknown {inb['unknown_messages']}"
    )
    if st.auth:
        parts.append("auth " + " ".join(f"{k} {v}" for k, v in st.auth.items()))
    if st.board_resets:
        parts.append(f"board resets {st.board_resets}")
    return "; ".join(parts)

"""Board clock -> host clock: the fit of TIMESYNC round trips a Board
session keeps (`board.clock`), with the bounds the round trips allow."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from rotorlink.errors import InvalidArgument

__all__ = ["ClockSync", "fit_clock"]


@dataclass(frozen=True)
class ClockSync:
    """Board clock -> host clock, from TIMESYNC round trips:
    host_ns ~ board_us * 1000 + offset_ns + (board_us - board_time_us) * skew_ppm / 1000,
    within +-uncertainty_ns (half the best round trip, or the fit's scatter
    if larger). Host time advances (1 + skew_ppm / 1e6) * 1000 ns per board
    microsecond: a board clock that runs fast gives a negative skew. Skew is
    fitted once the round trips span a second of board time, else 0."""

    offset_ns: int
    uncertainty_ns: int
    rtt_ns: int
    rounds: int
    """Round trips the estimate rests on."""
    board_time_us: int
    """64-bit board time of the best round's reply: the fit's reference."""
    skew_ppm: float = 0.0
    skew_bound_ppm: float = 0.0
    """Worst-case error of skew_ppm that the round trips allow (0 unfitted)."""

    def to_host_ns(self, board_us: int) -> int:
        drift = (board_us - self.board_time_us) * self.skew_ppm / 1000.0
        return board_us * 1000 + self.offset_ns + round(drift)

    def to_board_us(self, host_ns: int) -> int:
        k = self.skew_ppm / 1000.0  # ns of offset per us of board time
        return round((host_ns - self.offset_ns + self.board_time_us * k) / (1000.0 + k))


def fit_clock(points: Sequence[tuple[int, int, int]]) -> ClockSync:
    """ClockSync from (host send ns, host receive ns, board us) round trips.

    Rounds slower than both twice the fastest (plus 20 us) and the median
    are dropped: queueing delays them asymmetrically. With at least 3 rounds
    spanning 1 s of board time, offset and skew come from a line through the
    rest, each round weighted by 1 / rtt^2: the board stamped its time at
    some host instant inside the round trip, so a round's midpoint is off by
    at most rtt / 2, and a loaded host's slow rounds must not pull the line
    (unweighted, two 5 ms rounds 2 s apart already move the skew by 2500 ppm).
    `skew_bound_ppm` is the worst case that this error bound allows for the
    fitted skew of a linear clock."""
    if not points:
        raise InvalidArgument("fit_clock needs at least one round trip")
    rtts = sorted(r - s for s, r, _ in points)
    limit = max(2 * rtts[0] + 20_000, rtts[(len(rtts) - 1) // 2])  # at least the better half
    good = [(s + (r - s) // 2, b, r - s) for s, r, b in points if r - s <= limit]
    best_mid, best_b, best_rtt = min(good, key=lambda g: g[2])
    span = max(g[1] for g in good) - min(g[1] for g in good)
    offset = best_mid - best_b * 1000
    k = 0.0
    scatter = 0.0
    bound = 0.0
    if len(good) >= 3 and span >= 1_000_000:
        xs = [float(b - best_b) for _, b, _ in good]
        ys = [float(mid - b * 1000) for mid, b, _ in good]
        es = [max(rtt, 1000) / 2.0 for _, _, rtt in good]  # error bound of each y, ns
        ws = [1.0 / (e * e) for e in es]
        sw = sum(ws)
        mx = sum(w * x for w, x in zip(ws, xs, strict=True)) / sw
        my = sum(w * y for w, y in zip(ws, ys, strict=True)) / sw
        var = sum(w * (x - mx) ** 2 for w, x in zip(ws, xs, strict=True))
        # slope = sum(c_i * y_i): each y's error moves it by at most |c_i| * e_i
        cs = [w * (x - mx) / var for w, x in zip(ws, xs, strict=True)]
        k = sum(c * y for c, y in zip(cs, ys, strict=True))
        bound = sum(abs(c) * e for c, e in zip(cs, es, strict=True))
        offset = round(my - k * mx)
        scatter = (sum(w * (y - (offset + k * x)) ** 2 for w, x, y in zip(ws, xs, ys, strict=True))
                   / sw) ** 0.5
    return ClockSync(
        offset_ns=offset,
        uncertainty_ns=max((best_rtt + 1) // 2, round(scatter)),
        rtt_ns=best_rtt,
        rounds=len(good),
        board_time_us=best_b,
        skew_ppm=k * 1000.0,
        skew_bound_ppm=bound * 1000.0,
    )

"""`rotorlink outputs URL`: configure output channels and move one output
for a given time (a motor test).

Moving an output needs an explicit confirmation that propellers are off
(`--props-off` for automation). The host streams SET_OUTPUTS while the test
runs; if the host dies or the link drops, the board's own link-loss failsafe
is the dead-man: it holds for hold_ms, then drives failsafe values and
disarms by failsafe_ms (set here with `--failsafe-ms`). At the end, and on
any error or Ctrl-C, the channel goes back to its previous pulse and the
board is disarmed."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from rotorlink.board import OUTPUT_CHANNELS, Board, Sample, enum_name, rate_group_of
from rotorlink.cliutil import add_connection_args, open_session
from rotorlink.errors import RotorlinkError
from rotorlink.protocol.catalogue import ENUMS

STREAM_HZ = 50.0
"""SET_OUTPUTS rate during a test: well inside the default 100 ms hold."""


class OutputsError(RotorlinkError):
    """A bad channel specification, or a test that cannot run safely."""


class NotConfirmed(OutputsError):
    """The user did not confirm that the propellers are off."""


@dataclass(frozen=True)
class ChannelConfig:
    channel: int
    kind: str
    min_us: int
    max_us: int
    neutral_us: int
    failsafe_us: int
    disarmed_us: int
    rate_group: int | None = None
    """None: the channel's own group (channels 0-3: 0, 4-7: 1)."""


def parse_channel_config(text: str) -> ChannelConfig:
    """`CH:KIND:MIN:MAX:NEUTRAL:FAILSAFE:DISARMED[:GROUP]`, e.g.
    `0:motor:1000:2000:1000:1000:1000`."""
    parts = text.split(":")
    if len(parts) not in (7, 8):
        raise OutputsError(
            f"channel config {text!r}: expected CH:KIND:MIN:MAX:NEUTRAL:FAILSAFE:DISARMED[:GROUP]"
        )
    kind = parts[1].upper()
    if kind not in ENUMS["output_kind"]:
        raise OutputsError(
            f"channel config {text!r}: kind {parts[1]!r} is not one of "
            + ", ".join(k.lower() for k, _ in sorted(ENUMS["output_kind"].items(),
                                                      key=lambda kv: kv[1]))
        )
    try:
        nums = [int(p) for p in parts[:1] + parts[2:]]
    except ValueError as exc:
        raise OutputsError(f"channel config {text!r}: {exc}") from exc
    channel, lo, hi, neutral, failsafe, disarmed, *group = nums
    if not 0 <= channel < OUTPUT_CHANNELS:
        raise OutputsError(f"channel config {text!r}: channel {channel} not in 0..7")
    for label, v in (("neutral", neutral), ("failsafe", failsafe), ("disarmed", disarmed)):
        if not lo <= v <= hi:
            raise OutputsError(f"channel config {text!r}: {label} {v} us outside {lo}..{hi} us")
    if not 500 <= lo <= hi <= 2500:
        raise OutputsError(f"channel config {text!r}: need 500 <= min <= max <= 2500 us")
    return ChannelConfig(channel, kind, lo, hi, neutral, failsafe, disarmed, *group)


def apply_config(board: Board, configs: Sequence[ChannelConfig]) -> None:
    """Send CONFIG_OUTPUTS for each channel (each waits for its ACK)."""
    for c in configs:
        board.configure_output(
            c.channel, c.kind, c.min_us, c.max_us, c.neutral_us, c.failsafe_us, c.disarmed_us,
            c.rate_group,
        )


@dataclass(frozen=True)
class OutputTestResult:
    channel: int
    pulse_us: int
    seconds: float
    frames_sent: int
    driven_us: list[int]
    """The channel's pulse as read back in OUTPUTS while the test ran."""
    sources: list[str]
    restored_us: int | None
    """The channel's pulse read back after the test."""
    armed: bool
    """Whether the test armed the board (motor channel)."""


def _latest_outputs(sub_get: Callable[[float], Sample | None], timeout: float) -> Sample:
    sample = sub_get(timeout)
    if sample is None:
        raise OutputsError(
            f"no OUTPUTS telemetry from the board within {timeout:.1f} s; is the stream off?"
        )
    last = sample
    while (nxt := sub_get(0.0)) is not None:
        last = nxt
    return last


def output_test(
    board: Board,
    channel: int,
    pulse_us: int,
    seconds: float,
    motor: bool,
    rate_hz: float = STREAM_HZ,
) -> OutputTestResult:
    """Drive `channel` at `pulse_us` for `seconds`, streaming SET_OUTPUTS at
    `rate_hz`; a motor channel is armed first (from its disarmed value) and
    disarmed after. The channel returns to its previous pulse in every case."""
    if not 0 <= channel < OUTPUT_CHANNELS:
        raise OutputsError(f"channel {channel} not in 0..{OUTPUT_CHANNELS - 1}")
    if seconds <= 0:
        raise OutputsError(f"test time must be positive, not {seconds}")
    with board.subscribe("OUTPUTS") as sub:
        before = _latest_outputs(sub.get, max(board.timeout, 1.0))
        initial = list(before.msg.field("pulse_us"))
        previous = initial[channel]
        armed = False
        driven: list[int] = []
        sources: list[str] = []
        sent = 0
        try:
            if motor:
                board.set_outputs(initial)  # every motor at its disarmed value
                board.arm()
                armed = True
            period = 1.0 / rate_hz
            start = time.monotonic()
            next_send = start
            while (now := time.monotonic()) - start < seconds:
                if now >= next_send:
                    board.set_outputs({channel: pulse_us})
                    sent += 1
                    next_send += period
                for s in sub.drain():
                    driven.append(s.msg.field("pulse_us")[channel])
                    sources.append(enum_name("output_source", s.msg.field("source")))
                board.check()
                time.sleep(min(period, max(0.0, next_send - time.monotonic())))
        finally:
            try:
                board.set_outputs({channel: previous})
            finally:
                if armed:
                    board.disarm()
        restored: int | None = None
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            after = sub.get(0.1)
            if after is not None and after.msg.field("pulse_us")[channel] == previous:
                restored = previous
                break
    return OutputTestResult(channel, pulse_us, seconds, sent, driven, sources, restored, armed)


def confirm_props_off(answer: Callable[[str], str] = input) -> None:
    """Ask on the terminal; anything but "yes" aborts."""
    if not sys.stdin.isatty():
        raise NotConfirmed(
            "moving an output needs confirmation that propellers are off: pass --props-off"
        )
    reply = answer("Moving an output can spin a motor. Are the propellers off? Type 'yes': ")
    if reply.strip().lower() != "yes":
        raise NotConfirmed("not confirmed that the propellers are off; nothing moved")


def run(args: argparse.Namespace) -> int:
    configs = [parse_channel_config(c) for c in args.config]
    rates = []
    for r in args.rate:
        try:
            group, hz = (int(x) for x in r.split(":"))
        except ValueError as exc:
            raise OutputsError(f"--rate {r!r}: expected GROUP:HZ") from exc
        rates.append((group, hz))
    if args.test is not None:
        if args.pulse is None:
            raise OutputsError("--test needs --pulse US")
        if not args.props_off:
            confirm_props_off()
    with open_session(args) as board:
        apply_config(board, configs)
        for group, hz in rates:
            board.configure_output_rate(group, hz)
        for c in configs:
            print(f"channel {c.channel}: {c.kind.lower()} {c.min_us}-{c.max_us} us, neutral "
                  f"{c.neutral_us}, failsafe {c.failsafe_us}, disarmed {c.disarmed_us}, "
                  f"group {rate_group_of(c.channel) if c.rate_group is None else c.rate_group}"
                  ": ACK")
        for group, hz in rates:
            print(f"rate group {group}: {hz} Hz: ACK")
        if args.test is None:
            return 0
        if args.failsafe_ms is not None:
            board.configure_failsafe(min(100, args.failsafe_ms), args.failsafe_ms)
        motor = args.motor or any(
            c.channel == args.test and c.kind == "MOTOR" for c in configs
        )
        result = output_test(board, args.test, args.pulse, args.time, motor=motor)
    driven = sorted(set(result.driven_us))
    print(
        f"channel {result.channel}: commanded {result.pulse_us} us for {result.seconds:.1f} s "
        f"({result.frames_sent} SET_OUTPUTS), read back {driven or 'nothing'} us from "
        f"{sorted(set(result.sources)) or 'nothing'}; "
        + (f"back to {result.restored_us} us" if result.restored_us is not None
           else "NOT seen back at its previous pulse")
        + (", disarmed" if result.armed else "")
    )
    return 0 if result.restored_us is not None else 1


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("outputs", help="configure outputs; move one output (motor test)")
    add_connection_args(p, url_required=False)
    p.add_argument(
        "--config",
        action="append",
        default=[],
        metavar="CH:KIND:MIN:MAX:NEUTRAL:FAILSAFE:DISARMED",
        help="configure a channel (kind servo, motor or disabled; optional :GROUP); repeatable",
    )
    p.add_argument("--rate", action="append", default=[], metavar="GROUP:HZ",
                   help="PWM frame rate of a rate group; repeatable")
    p.add_argument("--test", type=int, metavar="CH", help="move this channel")
    p.add_argument("--pulse", type=int, metavar="US", help="pulse width for --test")
    p.add_argument("--time", type=float, default=2.0, metavar="S", help="test duration")
    p.add_argument("--motor", action="store_true",
                   help="the channel is a motor: arm for the test (implied by --config ...:motor)")
    p.add_argument("--failsafe-ms", type=int, metavar="MS",
                   help="link-loss failsafe for the test (the board's dead-man)")
    p.add_argument("--props-off", action="store_true",
                   help="confirm the propellers are off (no prompt)")
    p.set_defaults(func=run)

"""The typed command helpers of `rotorlink.Board`: one method per command of
the catalogue, each building its raw fields and calling `command()` (ACK or
an exception) or `send()` (unacknowledged). The session itself (handshake,
deadlines, the reader) is in `rotorlink.board`, the receive side in
`rotorlink.rx`."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from rotorlink.errors import InvalidArgument
from rotorlink.protocol._catalogue import CATALOGUE
from rotorlink.protocol.catalogue import ENUMS, message_spec

__all__ = ["ARM_MAGIC", "OUTPUT_CHANNELS", "PWM_GROUPS", "REBOOT_MAGIC", "Commands",
           "enum_name", "enum_value", "rate_group_of"]

ARM_MAGIC: int = CATALOGUE["protocol"]["arm_magic"]
REBOOT_MAGIC: int = CATALOGUE["protocol"]["reboot_magic"]
OUTPUT_CHANNELS: int = CATALOGUE["protocol"]["output_channels"]

PWM_GROUPS = 2
"""Channels 0-3 are rate group 0, 4-7 group 1 (board/hal/hal.h CFG_PWM_GROUPS:
one timer per group, hardware/pinmap.toml)."""


def rate_group_of(channel: int) -> int:
    """The PWM rate group a channel's timer belongs to."""
    return channel // (OUTPUT_CHANNELS // PWM_GROUPS)


def enum_name(enum: str, value: int) -> str:
    """The member name of `value` in catalogue enum `enum` (`"?(n)"` if none)."""
    for name, v in ENUMS[enum].items():
        if v == value:
            return name
    return f"?({value})"


def enum_value(enum: str, name: str) -> int:
    """The value of member `name` (any case) of catalogue enum `enum`;
    InvalidArgument naming the members if there is none."""
    members = ENUMS[enum]
    value = members.get(name.upper())
    if value is None:
        known = ", ".join(sorted(members, key=lambda k: members[k]))
        raise InvalidArgument(f"{name!r} is not a {enum} (one of {known})")
    return value


class Commands(ABC):
    """Typed commands over `command()` and `send()` (provided by Board)."""

    _quiet: bool

    @abstractmethod
    def command(self, name: str, timeout: float | None = None, **fields: Any) -> None:
        """Send a command and wait for its ACK; raise on NACK or timeout."""

    @abstractmethod
    def send(self, name: str, **fields: Any) -> int:
        """Send one unacknowledged message; its seq."""

    @abstractmethod
    def _expect_reset(self, expected: bool = True) -> None:
        """The next reset of the board is asked for (REBOOT), not a fault."""


    def arm(self, timeout: float | None = None) -> None:
        """ARM with the catalogue's magic."""
        self.command("ARM", timeout, magic=ARM_MAGIC)

    def disarm(self, timeout: float | None = None) -> None:
        """DISARM (always accepted, even without a session)."""
        self.command("DISARM", timeout)

    def set_outputs(self, pulses: Mapping[int, int] | Sequence[int]) -> int:
        """SET_OUTPUTS: `{channel: pulse_us}` (others unchanged) or all 8
        pulse widths. Unacknowledged; returns the frame's seq."""
        if isinstance(pulses, Mapping):
            values = [0] * OUTPUT_CHANNELS
            mask = 0
            for ch, us in pulses.items():
                if not 0 <= ch < OUTPUT_CHANNELS:
                    raise InvalidArgument(f"output channel {ch} not in 0..{OUTPUT_CHANNELS - 1}")
                values[ch] = int(us)
                mask |= 1 << ch
        else:
            values = [int(v) for v in pulses]
            if len(values) != OUTPUT_CHANNELS:
                raise InvalidArgument(
                    f"{len(values)} pulse widths given, {OUTPUT_CHANNELS} expected"
                )
            mask = (1 << OUTPUT_CHANNELS) - 1
        return self.send("SET_OUTPUTS", mask=mask, pulse_us=values)

    def configure_output(
        self,
        channel: int,
        kind: str,
        min_us: int,
        max_us: int,
        neutral_us: int,
        failsafe_us: int,
        disarmed_us: int,
        rate_group: int | None = None,
    ) -> None:
        """CONFIG_OUTPUTS for one channel; `kind` is SERVO, MOTOR or DISABLED.
        The rate group is fixed by the timers (default: the channel's own)."""
        if rate_group is None:
            rate_group = rate_group_of(channel)
        self.command(
            "CONFIG_OUTPUTS",
            channel=channel,
            kind=enum_value("output_kind", kind),
            min_us=min_us,
            max_us=max_us,
            neutral_us=neutral_us,
            failsafe_us=failsafe_us,
            disarmed_us=disarmed_us,
            rate_group=rate_group,
        )

    def configure_output_rate(self, group: int, rate_hz: int) -> None:
        self.command("CONFIG_OUTPUT_RATE", group=group, rate_hz=rate_hz)

    def configure_stream(self, stream: str | int, rate_hz: int) -> None:
        """CONFIG_STREAMS: telemetry rate of one message (name or id); 0 = off."""
        msg_id = message_spec(stream).msg_id
        self.command("CONFIG_STREAMS", msg_id=msg_id, rate_hz=rate_hz)

    def configure_failsafe(self, hold_ms: int, failsafe_ms: int) -> None:
        self.command("CONFIG_FAILSAFE", hold_ms=hold_ms, failsafe_ms=failsafe_ms)

    def configure_arming(self, required_sensors: Iterable[str]) -> None:
        """CONFIG_ARMING: sensors (sensor_bit names) that must be healthy to arm."""
        mask = 0
        for s in required_sensors:
            mask |= 1 << enum_value("sensor_bit", s)
        self.command("CONFIG_ARMING", required_sensors=mask)

    def configure_imu(self, odr_hz: int) -> None:
        self.command("CONFIG_IMU", odr_hz=odr_hz)

    def configure_loadcell(self, channel: int, scale: float) -> None:
        self.command("CONFIG_LOADCELL", channel=channel, scale=float(scale))

    def configure_rpm(self, channel: int, pulses_per_rev: int) -> None:
        self.command("CONFIG_RPM", channel=channel, pulses_per_rev=pulses_per_rev)

    def configure_rc(
        self,
        protocol: str,
        takeover_channel: int = 0xFF,
        takeover_threshold_us: int = 1700,
        passthrough: Sequence[int] = (0xFF,) * 8,
    ) -> None:
        self.command(
            "CONFIG_RC",
            protocol=enum_value("rc_protocol", protocol),
            takeover_channel=takeover_channel,
            takeover_threshold_us=takeover_threshold_us,
            passthrough=list(passthrough),
        )

    def tare(self, channels: Iterable[int] = (0, 1), samples: int = 16) -> None:
        mask = 0
        for ch in channels:
            mask |= 1 << ch
        self.command("TARE", mask=mask, samples=samples)

    def reboot(self, mode: str = "NORMAL") -> None:
        """REBOOT (NORMAL or BOOTLOADER); the session ends with the reset.
        After the ACK the client sends nothing more (no background TIMESYNC,
        no DISARM on close: the board boots disarmed, and a ROM bootloader
        would take those bytes for its autobaud)."""
        self._expect_reset()
        try:
            self.command("REBOOT", mode=enum_value("reboot_mode", mode), magic=REBOOT_MAGIC)
        except BaseException:
            self._expect_reset(False)
            raise
        self._quiet = True


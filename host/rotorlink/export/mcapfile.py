"""Board telemetry as MCAP (https://mcap.dev), for Foxglove and PlotJuggler.

One channel per message type (``/rotorlink/IMU``, ...), each with the JSON
Schema generated from the catalogue (:mod:`rotorlink.export.schema`), JSON
messages in SI units; GPS fixes also go to ``/rotorlink/gps/fix`` as the
well-known ``foxglove.LocationFix``, so Foxglove's map panel shows the track.

Times: a message's *log time* is the host receive time of the read that
completed its frame; its *publish time* is its board time mapped onto the
host clock through the TIMESYNC round trips seen so far (the same fit
:class:`rotorlink.Board` uses), or the log time until the first round.

:class:`McapRecorder` writes while recording. It closes a chunk (and flushes
it to the file) at least every ``max_delay_s`` (0.25 s by default), so a
recording cut by kill -9, a crash or a full disk is readable up to its last
whole chunk: what it costs is at most ``max_delay_s`` of messages plus the
summary section (a reader then scans the file linearly instead of seeking
by the index; ``mcap recover`` or :func:`rotorlink.export.read_mcap`
rebuilds a complete file). Ctrl-C or :meth:`McapRecorder.close` write the
summary, so a stopped recording is a complete, indexed file.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import EndOfFile, McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import CompressionType, Writer

from rotorlink import __version__
from rotorlink.protocol.catalogue import CATALOGUE_HASH, PROTOCOL_VERSION, message_spec
from rotorlink.protocol.errors import LogWriteError
from rotorlink.protocol.log import LogReader

from .errors import ExportError
from .schema import MessageStream, Record, schema_bytes

TOPIC_PREFIX = "/rotorlink/"
GPS_FIX_TOPIC = "/rotorlink/gps/fix"

# foxglove.LocationFix as JSON Schema (Foxglove's schema of that name: the map panel
# plots any channel whose schema is named so).
LOCATION_FIX_SCHEMA: dict[str, Any] = {
    "title": "foxglove.LocationFix",
    "description": "A navigation satellite fix for any Global Navigation Satellite System",
    "type": "object",
    "properties": {
        "timestamp": {"type": "object", "title": "time",
                      "properties": {"sec": {"type": "integer", "minimum": 0},
                                     "nsec": {"type": "integer", "minimum": 0,
                                              "maximum": 999999999}}},
        "frame_id": {"type": "string"},
        "latitude": {"type": "number", "description": "Latitude in degrees"},
        "longitude": {"type": "number", "description": "Longitude in degrees"},
        "altitude": {"type": "number", "description": "Altitude in meters (above the WGS 84 "
                                                      "ellipsoid)"},
        "position_covariance": {"type": "array", "items": {"type": "number"},
                                "minItems": 9, "maxItems": 9,
                                "description": "ENU position covariance, m^2, row-major"},
        "position_covariance_type": {"type": "integer",
                                     "description": "0 UNKNOWN, 1 APPROXIMATED, "
                                                    "2 DIAGONAL_KNOWN, 3 KNOWN"},
    },
}
_FIX_2D = 2  # NAV-PVT fixType 2 = 2D, 3 = 3D, 4 = GNSS + dead reckoning


def location_fix(r: Record) -> dict[str, Any] | None:
    """A GPS record with a 2D or 3D fix as a ``foxglove.LocationFix`` object, else None."""
    if r.name != "GPS" or r.obj["fix_type"] < _FIX_2D:
        return None
    obj, pub = r.obj, r.publish_ns
    h2, v2 = obj["h_acc"] ** 2, obj["v_acc"] ** 2
    return {"timestamp": {"sec": pub // 1_000_000_000, "nsec": pub % 1_000_000_000},
            "frame_id": "gps", "latitude": obj["lat"], "longitude": obj["lon"],
            "altitude": obj["height"],
            "position_covariance": [h2, 0.0, 0.0, 0.0, h2, 0.0, 0.0, 0.0, v2],
            "position_covariance_type": 2}


class McapWriteError(ExportError, LogWriteError):
    """Writing the MCAP file failed (a full disk, ...): what was flushed stays readable."""


class McapRecorder:
    """Decodes link bytes as they arrive and writes them as MCAP.

    ``feed(data, t_ns)`` takes each read from the link with its host receive
    time (ns); ``close()`` finishes the file. Refuses to overwrite a file.
    ``write``, ``records``, ``bytes_logged`` and ``path`` make it a drop-in
    for :class:`rotorlink.protocol.log.LogWriter` in :func:`rotorlink.log.record`.
    """

    def __init__(self, path: str | os.PathLike[str], *, max_delay_s: float = 0.25,
                 chunk_size: int = 1 << 20) -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise ExportError(f"{self.path}: is a directory; give the MCAP file a name "
                              f"(such as {self.path / 'run.mcap'})")
        try:
            self._file: IO[bytes] = open(self.path, "xb")  # noqa: SIM115 (closed by close())
        except FileExistsError:
            raise ExportError(f"{self.path}: already exists (choose another name)") from None
        except OSError as e:
            raise ExportError(f"{self.path}: cannot write: {e.strerror or e}") from e
        self.max_delay_s = max_delay_s
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=CompressionType.NONE)
        self._failed: str | None = None
        self._closed = False
        self._stream = MessageStream()
        self._channels: dict[str, int] = {}
        self._fix_channel: int | None = None
        self._chunk_t0: float | None = None
        self.messages = 0
        """Messages written so far."""
        self.records = 0
        """Reads from the link fed so far."""
        self.bytes_logged = 0
        """Bytes of those reads."""
        self._guard(self._start)

    # ---- writing ----------------------------------------------------------------------------
    def _start(self) -> None:
        self._writer.start(profile="", library=f"rotorlink {__version__}")
        self._writer.add_metadata("rotorlink", {
            "protocol_version": str(PROTOCOL_VERSION),
            "catalogue_hash": f"0x{CATALOGUE_HASH:08x}",
            "log_time": "host receive time (ns since the Unix epoch)",
            "publish_time": "board time mapped onto the host clock by TIMESYNC",
        })
        self._writer.flush()
        self._file.flush()

    def _guard(self, fn: Any, *args: Any) -> Any:
        if self._failed is not None:
            raise McapWriteError(f"{self.path}: an earlier write failed ({self._failed}); the "
                                 "file is readable up to its last whole chunk")
        try:
            return fn(*args)
        except OSError as e:
            self._failed = e.strerror or str(e)
            raise McapWriteError(f"{self.path}: write failed: {self._failed}; the file is "
                                 "readable up to its last whole chunk") from e

    def _channel(self, name: str) -> int:
        ch = self._channels.get(name)
        if ch is None:
            sid = self._writer.register_schema(f"rotorlink.{name}", "jsonschema",
                                               schema_bytes(name))
            ch = self._channels[name] = self._writer.register_channel(
                TOPIC_PREFIX + name, "json", sid, {"msg_id": str(message_spec(name).msg_id)})
        return ch

    def _fix(self) -> int:
        if self._fix_channel is None:
            sid = self._writer.register_schema("foxglove.LocationFix", "jsonschema",
                                               json.dumps(LOCATION_FIX_SCHEMA).encode())
            self._fix_channel = self._writer.register_channel(GPS_FIX_TOPIC, "json", sid)
        return self._fix_channel

    def _write(self, r: Record) -> None:
        ch = self._channel(r.name)
        self._writer.add_message(ch, log_time=r.log_ns, data=json.dumps(r.obj).encode(),
                                 publish_time=r.publish_ns, sequence=r.msg.seq)
        self.messages += 1
        fix = location_fix(r)
        if fix is not None:
            self._writer.add_message(self._fix(), log_time=r.log_ns,
                                     data=json.dumps(fix).encode(), publish_time=r.publish_ns,
                                     sequence=r.msg.seq)

    def _feed(self, data: bytes, t_ns: int) -> None:
        for r in self._stream.feed(data, t_ns):
            self._write(r)
        now = time.monotonic()
        if self._chunk_t0 is None:
            self._chunk_t0 = now
        elif now - self._chunk_t0 >= self.max_delay_s:
            self._flush()

    def _flush(self) -> None:
        self._writer.flush()
        self._file.flush()
        self._chunk_t0 = None

    def feed(self, data: bytes, t_ns: int) -> None:
        """Decode one read from the link (host receive time ``t_ns``) and write its messages."""
        if self._closed:
            raise McapWriteError(f"{self.path}: write to a closed MCAP file")
        self._guard(self._feed, data, t_ns)
        self.records += 1
        self.bytes_logged += len(data)

    write = feed

    def flush(self) -> None:
        """Close the open chunk and hand it to the file (the recorder does it by itself at
        least every ``max_delay_s`` while data arrives)."""
        self._guard(self._flush)

    def close(self) -> None:
        """Write the summary and close the file (a failure is raised, the file still closes)."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._failed is None:
                self._guard(self._writer.finish)
        finally:
            self._file.close()

    @property
    def decode_errors(self) -> int:
        """Frames the decoder rejected (counted, not written)."""
        return self._stream.decode_errors

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def log_to_mcap(src: str | os.PathLike[str], dst: str | os.PathLike[str],
                raw: bool = False) -> McapRecorder:
    """Convert a ``rotorlink log`` file (or, with ``raw``, a bare byte capture, whose
    messages all get log time 0) to MCAP; returns the closed recorder (its counts)."""
    src = Path(src)
    rec = McapRecorder(dst)
    try:
        if raw:
            try:
                data = src.read_bytes()
            except OSError as e:
                raise ExportError(f"cannot read {src}: {e.strerror or e}") from e
            rec.feed(data, 0)
        else:
            for r in LogReader(src):
                rec.feed(r.data, r.t_ns)
    finally:
        rec.close()
    return rec


def read_mcap(path: str | os.PathLike[str]) -> Iterator[tuple[str, int, int, dict[str, Any]]]:
    """Every message of an MCAP file as ``(topic, log_time, publish_time, object)``, in file
    order; a file cut short (no summary, a torn last chunk) yields what it holds up to its
    last whole chunk."""
    with open(path, "rb") as f:
        try:
            reader: Any = make_reader(f)
            reader.get_summary()
        except McapError:  # no footer (the recording was cut): read it linearly
            f.seek(0)
            reader = NonSeekingReader(f)
        try:
            for _, channel, message in reader.iter_messages(log_time_order=False):
                yield (channel.topic, message.log_time, message.publish_time,
                       json.loads(message.data))
        except EndOfFile:
            return


__all__ = ["GPS_FIX_TOPIC", "TOPIC_PREFIX", "ExportError", "McapRecorder", "McapWriteError",
           "log_to_mcap",
           "read_mcap"]

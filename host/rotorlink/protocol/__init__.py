"""The rotorlink wire protocol in Python (``protocol/SPEC.md``, ``protocol/catalogue.toml``).

Messages
    One class per catalogue message in :mod:`rotorlink.protocol.messages`
    (``messages.IMU``, ``messages.STATUS``, ...). A message is immutable and has
    ``.name`` and ``.msg_id`` (its catalogue name and id), ``.seq`` (the frame's
    sequence number), one typed attribute per field holding the raw value
    (arrays as tuples, a bytes tail as ``bytes``), ``.to_dict()`` (raw values by
    catalogue name), ``.field(name)`` and ``.scaled(name)`` (``raw * scale +
    offset``, a tuple for arrays). A field whose name is one of those reserved
    attributes gets a trailing underscore: ``ACK.msg_id_`` and ``ACK.seq_`` are
    the acknowledged command's id and seq, ``ACK.seq`` is the ACK frame's own.
    Build one with ``messages.IMU.build(seq, t_us=..., ...)`` (typed keywords) or
    ``Message.create(seq, **fields)``. Internally a message is a tuple
    ``(seq, msg_id, raw values...)``; do not rely on positions.

Encoding
    ``Encoder().encode("IMU", t_us=1, accel=(0, 0, 2048), gyro=(0, 0, 0), temp=0)``
    returns the wire bytes (COBS, delimiter included) and advances the encoder's
    sequence number; ``encode_frame(name, seq, **fields)`` takes an explicit one.
    Bad values raise a :class:`~rotorlink.protocol.errors.FieldError` subclass
    naming the message and field.

Streaming decode
    ``StreamDecoder().feed(data)`` returns ``list[Message | DecodeError]``, one
    event per non-empty frame the bytes complete, following SPEC.md section 2
    exactly; ``DecodeError.kind`` is an :class:`Outcome` (``OVERSIZE``, ``COBS``,
    ``TOO_SHORT``, ``CRC``, ``WRONG_VERSION``, ``UNKNOWN_ID``, ``BAD_LENGTH``).
    The decoder never holds more than 247 bytes between calls.

Batch decode and logs
    ``decode_log(source)`` decodes a whole capture (bytes, or the path of a
    rotorlink log written by :class:`LogWriter`) into one numpy structured array
    per message type, vectorised; from a log file each row also carries the
    host receive time ``t_host_ns``. See :mod:`rotorlink.protocol.log` for the
    file format.

    >>> from rotorlink.protocol import decode_log
    >>> cap = decode_log("flight.rlog")           # doctest: +SKIP
    >>> accel = cap.scaled("IMU", "accel")        # doctest: +SKIP  (n, 3) array in m/s^2

Session
    :func:`check_hello` raises :class:`CatalogueMismatch` naming both versions
    and hashes when a board's ``HELLO`` does not match this catalogue.
"""

from rotorlink.protocol import messages
from rotorlink.protocol.batch import Capture, decode_log
from rotorlink.protocol.catalogue import (
    CATALOGUE_HASH,
    ENUMS,
    MESSAGES,
    MESSAGES_BY_ID,
    PROTOCOL_VERSION,
    FieldSpec,
    MessageSpec,
    message_spec,
)
from rotorlink.protocol.codec import (
    COUNTERS,
    DecodeError,
    Encoder,
    Outcome,
    StreamDecoder,
    decode_frame,
    encode_frame,
    encode_message,
)
from rotorlink.protocol.errors import (
    CatalogueMismatch,
    FieldCountError,
    FieldError,
    FieldRangeError,
    FieldTypeError,
    LogFormatError,
    LogWriteError,
    MissingFieldError,
    ProtocolError,
    SequenceError,
    UnexpectedFieldError,
    UnknownMessageError,
)
from rotorlink.protocol.log import LogReader, LogRecord, LogWriter
from rotorlink.protocol.message import Message
from rotorlink.protocol.session import check_hello

__all__ = [
    "CATALOGUE_HASH",
    "COUNTERS",
    "ENUMS",
    "MESSAGES",
    "MESSAGES_BY_ID",
    "PROTOCOL_VERSION",
    "Capture",
    "CatalogueMismatch",
    "DecodeError",
    "Encoder",
    "FieldCountError",
    "FieldError",
    "FieldRangeError",
    "FieldSpec",
    "FieldTypeError",
    "LogFormatError",
    "LogReader",
    "LogRecord",
    "LogWriteError",
    "LogWriter",
    "Message",
    "MessageSpec",
    "MissingFieldError",
    "Outcome",
    "ProtocolError",
    "SequenceError",
    "StreamDecoder",
    "UnexpectedFieldError",
    "UnknownMessageError",
    "check_hello",
    "decode_frame",
    "decode_log",
    "encode_frame",
    "encode_message",
    "message_spec",
    "messages",
]

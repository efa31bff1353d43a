"""Record a board's byte stream from Python: :func:`rotorlink.record`.

    import time
    import rotorlink
    from rotorlink.protocol import decode_log

    with rotorlink.connect("socket://127.0.0.1:PORT") as board:
        with rotorlink.record(board, "run.rlog") as rec:   # in the background
            board.configure_stream("IMU", 500)
            time.sleep(5)
        print(rec.records, rec.bytes_logged)
    cap = decode_log("run.rlog")                            # numpy, per message type

The file is the one `rotorlink log` writes (rotorlink.protocol.log): every
frame the board sends from the call on, stamped with its host receive time,
so `rotorlink decode` and :func:`rotorlink.protocol.decode_log` read it. The
recording runs in the Board's reader thread (a batch tap): nothing to poll.
Blocks reach the file at least every 50 ms while the board sends, and all of
it when the recording stops (leaving the block, :meth:`Recording.close`,
also on an exception or Ctrl-C), so only a killed process loses its last
50 ms. A write that fails (a full disk) stops the recording; the error is
raised by the next :meth:`Board.check` or by :meth:`Recording.close`, and the
file is valid up to its last whole record.

For the blocking loop of `rotorlink log` (duration, progress, board resets
as events) see :func:`rotorlink.log.record`.
"""

from __future__ import annotations

import contextlib
import os
import threading
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING

from rotorlink.protocol.errors import LogWriteError
from rotorlink.protocol.log import LogWriter

if TYPE_CHECKING:
    from rotorlink.board import Board
    from rotorlink.rx import RxBatch

__all__ = ["Recording", "record"]


class Recording:
    """A log being written from a Board's received bytes; see :func:`record`."""

    def __init__(self, board: Board, path: str | os.PathLike[str], *,
                 append: bool = False) -> None:
        self._writer = LogWriter(path, append=append)
        self._lock = threading.Lock()
        self._closed = False
        self._remove = board.add_batch_tap(self._tap)

    def _tap(self, batch: RxBatch) -> None:
        # the reader thread: each read's complete frames become one record,
        # stamped with the read's receive time (what decode_log reports)
        if batch.data:
            with self._lock:
                if not self._closed:
                    self._writer.write(batch.data, batch.t_host_ns)

    @property
    def path(self) -> Path:
        return self._writer.path

    @property
    def records(self) -> int:
        """Reads written to the file so far (all of them once closed)."""
        return self._writer.records

    @property
    def bytes_logged(self) -> int:
        """Bytes of those reads."""
        return self._writer.bytes_logged

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Stops recording and writes what is pending (idempotent). Raises
        LogWriteError if the file could not be written."""
        self._remove()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._writer.close()

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        if et is None:
            self.close()
            return
        with contextlib.suppress(LogWriteError):  # the exception in flight says what failed first
            self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "recording"
        return f"<Recording {self.path} {state}: {self.records} records>"


def record(board: Board, path: str | os.PathLike[str], *, append: bool = False) -> Recording:
    """Starts recording every byte `board` receives into the rotorlink log
    `path` (a new file unless `append`), in the background, until the
    returned :class:`Recording` is closed or its ``with`` block is left."""
    return Recording(board, path, append=append)

"""Telemetry log (.tlog) of a MAVLink link, both directions, in mavutil's format.

Each record is an 8-byte big-endian timestamp in microseconds since the epoch followed by
the raw MAVLink packet, as MAVProxy and QGroundControl write it; `mavlogdump.py` reads it.

Durability: records are collected in memory and written to the file, whole, in one write
call at least every FLUSH_PERIOD_S of the records' own clock (checked at every record and
at every `poll`, which the runner calls each loop turn), when FLUSH_BYTES are waiting, and
on `close`. A process killed without warning (SIGKILL) therefore loses at most the last
FLUSH_PERIOD_S of records, and never leaves half a record behind. The data reaches the
operating system, not the disk (no fsync): a kill loses nothing more, a power cut may.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from pathlib import Path

FLUSH_PERIOD_S = 0.5  # records wait at most this long in memory [s of the writer's clock]
FLUSH_BYTES = 64 * 1024  # ... and at most this many bytes [B]
_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Attach to a pymavlink connection: logs every packet it sends and every one fed in.

    clock: the wall clock [s since the epoch] that stamps the records and paces the flushes
    (the runner passes time.time); the writer reads no other clock.
    """

    def __init__(
        self,
        path: str | Path,
        conn,
        clock: Callable[[], float],
        flush_period_s: float = FLUSH_PERIOD_S,
    ) -> None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        # unbuffered: the only buffer is ours, written whole by flush()
        self._fh = open(path, "wb", buffering=0)  # noqa: SIM115 - closed in close()
        self.path = Path(path)
        self._clock = clock
        self._period_s = flush_period_s
        self._buf = bytearray()
        self._flush_due_s = -float("inf")  # the first record is written at once
        conn.mav.set_send_callback(self._on_send)

    def _write(self, buf: bytes) -> None:
        if self._fh is None:
            return
        now_s = self._clock()
        self._buf += _STAMP.pack(int(now_s * 1.0e6) & ~3)
        self._buf += buf
        if now_s >= self._flush_due_s or len(self._buf) >= FLUSH_BYTES:
            self.flush(now_s)

    def _on_send(self, msg) -> None:
        self._write(bytes(msg.get_msgbuf()))

    def received(self, msg) -> None:
        """Log a received message (call for every message read from the link)."""
        if msg.get_type() != "BAD_DATA":
            self._write(bytes(msg.get_msgbuf()))

    def poll(self, now_s: float) -> None:
        """Write what waits if it has waited FLUSH_PERIOD_S (now_s: the writer's clock [s]);
        the runner calls this every loop turn, so a quiet link is flushed too."""
        if self._buf and now_s >= self._flush_due_s:
            self.flush(now_s)

    def flush(self, now_s: float) -> None:
        """Write every waiting record in one call (now_s: the writer's clock [s])."""
        if self._fh is not None and self._buf:
            view = memoryview(self._buf)
            while view:  # FileIO: one write call for a regular file, looped if partial
                view = view[self._fh.write(view) :]
            view.release()
            self._buf.clear()
        self._flush_due_s = now_s + self._period_s

    def close(self) -> None:
        if self._fh is not None:
            self.flush(self._clock())
            self._fh.close()
            self._fh = None

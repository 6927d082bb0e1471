"""Telemetry log (.tlog) of a MAVLink link, both directions, in mavutil's format.

Each record is an 8-byte big-endian timestamp in microseconds since the epoch followed by
the raw MAVLink packet, as MAVProxy and QGroundControl write it; `mavlogdump.py` reads it.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path


class TlogWriter:
    """Attach to a pymavlink connection: logs every packet it sends and every one fed in."""

    def __init__(self, path: str | Path, conn) -> None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(path, "wb")  # noqa: SIM115 - closed in close()
        self.path = Path(path)
        conn.mav.set_send_callback(self._on_send)

    def _write(self, buf: bytes) -> None:
        if self._fh is not None:
            usec = int(time.time() * 1.0e6) & ~3
            self._fh.write(struct.pack(">Q", usec) + buf)

    def _on_send(self, msg) -> None:
        self._write(bytes(msg.get_msgbuf()))

    def received(self, msg) -> None:
        """Log a received message (call for every message read from the link)."""
        if msg.get_type() != "BAD_DATA":
            self._write(bytes(msg.get_msgbuf()))

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

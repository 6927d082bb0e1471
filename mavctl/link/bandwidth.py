"""What a link sends [B/s], and whether a serial line carries it.

A message's cost on the wire is its MAVLink 2 frame as pymavlink packs it: 10 header bytes,
the payload (fields reordered by size, trailing zero bytes trimmed), 2 CRC bytes (no
signature: the vehicle link is unsigned). A serial line at `baud` with 8N1 carries
baud / 10 bytes per second each way (a start and a stop bit per byte).

    rate [B/s] = sum over the messages of frame_bytes(m) * f_m [Hz]
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from mavctl.link.dialect import mavlink

__all__ = [
    "BITS_PER_BYTE",
    "Flow",
    "byte_rate",
    "frame_bytes",
    "full_frame_bytes",
    "line_bytes_per_s",
    "serial_baud",
    "serial_refusal",
    "serial_summary",
]

BITS_PER_BYTE = 10  # 8N1: start bit, 8 data bits, stop bit
FRAMING_BYTES = 12  # MAVLink 2: 10 header + 2 CRC (unsigned)
_PACKER = mavlink.MAVLink(None, 1, 1)


@dataclass(frozen=True)
class Flow:
    """One message sent at a rate: its name, frame length [B] and rate [Hz]."""

    name: str
    frame_bytes: int
    rate_hz: float

    @property
    def bytes_per_s(self) -> float:
        return self.frame_bytes * self.rate_hz


def frame_bytes(msg) -> int:
    """The MAVLink 2 frame length [B] of a message as pymavlink packs it (zeros trimmed)."""
    return len(msg.pack(_PACKER))


def full_frame_bytes(msg) -> int:
    """The frame length [B] with the whole payload, extensions included (nothing trimmed):
    the bound for a message whose trailing fields may be anything."""
    return FRAMING_BYTES + msg.unpacker.size


def byte_rate(flows: Iterable[Flow]) -> float:
    """The total [B/s] of the flows."""
    return sum(f.bytes_per_s for f in flows)


def serial_baud(url: str) -> int | None:
    """The baud rate of a pymavlink serial connection string "DEVICE,BAUD"
    (mavctl.link.dialect.open_link's form); None for any other link."""
    device, comma, baud = url.partition(",")
    if not comma or ":" in device:
        return None
    try:
        return int(baud)
    except ValueError:
        return None


def line_bytes_per_s(baud: int) -> float:
    """What a serial line at `baud` with 8N1 carries each way [B/s]."""
    return baud / BITS_PER_BYTE


def serial_summary(url: str, out_bytes_per_s: float) -> str:
    """For the start-up line: "vehicle link sends 44.3 kB/s" (+ the share of the line)."""
    text = f"vehicle link sends {out_bytes_per_s / 1e3:.1f} kB/s"
    baud = serial_baud(url)
    if baud:
        share = out_bytes_per_s / line_bytes_per_s(baud)
        text += f" ({share:.0%} of {baud} baud 8N1)"
    return text


def serial_refusal(url: str, out_bytes_per_s: float) -> str | None:
    """A one-line reason to refuse the link if it is serial and its line cannot carry
    out_bytes_per_s [B/s]; None if it can (or the link is not serial)."""
    baud = serial_baud(url)
    if baud is None or out_bytes_per_s <= line_bytes_per_s(baud):
        return None
    need_baud = math.ceil(out_bytes_per_s * BITS_PER_BYTE)
    device = url.partition(",")[0]
    return (
        f"vehicle link needs {out_bytes_per_s / 1e3:.1f} kB/s out (at least {need_baud} baud "
        f"with 8N1); {device} at {baud} carries {line_bytes_per_s(baud) / 1e3:.1f} kB/s"
    )

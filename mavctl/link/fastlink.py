"""MAVLink 2 pack/parse for the vehicle link's hot messages, without pymavlink's generic path.

In lockstep every step crosses the vehicle link three times: the state pair out
(ATTITUDE_QUATERNION + LOCAL_POSITION_NED, mavctl.link.vehicle_link.send_state) and the rotor
command back (HIL_ACTUATOR_CONTROLS). pymavlink packs and parses any message generically:
a per-byte CRC loop in Python, per-field reordering lists, an object per header, and, on a
stream link, one `parse_char` call per message plus `post_message` bookkeeping. For these
three fixed layouts that is most of a step's cost (profiled: about 60 % of the simulator's
time per step and the largest item of the controller's).

This module does the same work for exactly those three messages, and for the simulator's
other per-step streams (HIGHRES_IMU, ATTITUDE, ACTUATOR_OUTPUT_STATUS), with one
precompiled ``struct`` each and the CRC in C, and hands everything else to pymavlink. A
decoded message is built without pymavlink's constructor: its attributes are a copy of
those the constructor sets (taken once from a probe instance) plus the fields:

* CRC: MAVLink's X.25 CRC (CRC-16/MCRF4XX: reflected polynomial 0x1021, init 0xFFFF, no
  final xor) is the bit-reversal of the non-reflected CRC-CCITT of the bit-reversed bytes,
  so it is computed as ``rev16(binascii.crc_hqx(data.translate(REV8), 0xFFFF))``: two C
  calls instead of a Python loop per byte. Tested equal to pymavlink's x25crc.
* pack(msg, mav): the frame pymavlink's ``msg.pack(mav)`` would produce, byte for byte
  (MAVLink 2, trailing zeros of the payload truncated, this link's seq / system /
  component), for the hot types on an unsigned link; any other message, or a signing
  link, goes to ``msg.pack(mav)``. Like ``msg.pack`` it does not advance ``mav.seq``.
* parse_datagram(mav, data): the messages of one datagram. If every frame in it is a
  well-formed unsigned MAVLink 2 frame with a valid CRC, the hot ones are decoded here
  into the same pymavlink message objects pymavlink would return (same fields, header,
  ``_msgbuf``) and the others by pymavlink's ``decode``, frame by frame; otherwise the
  whole datagram goes to pymavlink's robust parser (after dropping any
  partial leftover, since a datagram is complete), so bad CRCs, MAVLink 1, signed or other
  messages behave exactly as before (BAD_DATA and all).

Field layouts are taken from pymavlink's own message classes (wire order, crc_extra), not
re-typed here. Tested: random messages round-trip identically through both paths.
"""

from __future__ import annotations

import binascii
import operator
import struct
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["HOT_MESSAGE_IDS", "pack", "parse_datagram", "x25_crc"]

_REV8 = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))
_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, id
_CRC = struct.Struct("<H")
_MAGIC_V2 = mavlink.PROTOCOL_MARKER_V2
_HEADER_LEN = 10


def _rev16(x: int) -> int:
    return (_REV8[x & 0xFF] << 8) | _REV8[x >> 8]


def x25_crc(data: bytes | bytearray) -> int:
    """MAVLink's X.25 CRC-16 (MCRF4XX) of data, computed by zlib's C CRC-CCITT."""
    return _rev16(binascii.crc_hqx(bytes(data).translate(_REV8), 0xFFFF))


class _Layout:
    """Everything needed to pack/unpack one message type, from its pymavlink class."""

    __slots__ = (
        "cls", "msgid", "crc_extra", "unpacker", "size", "wire", "names", "arrays", "fields",
        "get", "template",
    )  # fmt: skip

    def __init__(self, cls: Any) -> None:
        self.cls = cls
        self.msgid = cls.id
        self.crc_extra = cls.crc_extra
        self.unpacker = cls.unpacker  # the wire layout, e.g. "<QQ16fB"
        self.size = self.unpacker.size
        self.fields = cls.fieldnames
        # wire order: (field name, array length or 0 for a scalar)
        self.names = tuple(cls.ordered_fieldnames)
        self.wire = tuple(zip(self.names, cls.array_lengths, strict=True))
        self.arrays = any(n for _, n in self.wire)
        self.get = operator.attrgetter(*self.names)  # wire-order values
        # what pymavlink's constructor sets besides the fields (type name, field list,
        # instance info, ...), copied into each decoded message instead of calling it
        length = dict(self.wire)
        probe = cls(*([0] * length[f] if length[f] else 0 for f in self.fields))
        self.template = {k: v for k, v in vars(probe).items() if k not in length and k != "_header"}

    def payload(self, msg: Any) -> bytes:
        values = self.get(msg)
        if self.arrays:
            flat: list = []
            for v, (_, n) in zip(values, self.wire, strict=True):
                if n:
                    flat.extend(v)
                else:
                    flat.append(v)
            values = flat
        return self.unpacker.pack(*values)

    def message(self, body: bytes) -> Any:
        """The pymavlink message object of a (zero-padded) payload (header not set)."""
        t = self.unpacker.unpack(body)
        m = object.__new__(self.cls)
        d = m.__dict__
        d.update(self.template)
        if not self.arrays:
            d.update(zip(self.names, t, strict=True))
            return m
        k = 0
        for name, n in self.wire:
            if n:
                d[name] = list(t[k : k + n])
                k += n
            else:
                d[name] = t[k]
                k += 1
        return m


_LAYOUTS = {
    cls.id: _Layout(cls)
    for cls in (
        mavlink.MAVLink_attitude_quaternion_message,
        mavlink.MAVLink_local_position_ned_message,
        mavlink.MAVLink_hil_actuator_controls_message,
        # the simulator's other per-step streams (250 Hz and 50 Hz by default)
        mavlink.MAVLink_highres_imu_message,
        mavlink.MAVLink_attitude_message,
        mavlink.MAVLink_actuator_output_status_message,
    )
}
_BY_CLASS = {lay.cls: lay for lay in _LAYOUTS.values()}
HOT_MESSAGE_IDS = frozenset(_LAYOUTS)


def pack(msg: Any, mav: mavlink.MAVLink) -> bytes:
    """The frame of msg on link mav (as ``msg.pack(mav)``; mav.seq is not advanced)."""
    lay = _BY_CLASS.get(type(msg))
    if lay is None or mav.signing.sign_outgoing:
        return msg.pack(mav)
    payload = lay.payload(msg)
    n = len(payload)
    while n > 1 and payload[n - 1] == 0:  # MAVLink 2 payload truncation (keeps >= 1 byte)
        n -= 1
    body = (
        _HEADER.pack(
            _MAGIC_V2, n, 0, 0, mav.seq, mav.srcSystem, mav.srcComponent, lay.msgid & 0xFFFF, 0
        )
        + payload[:n]
    )
    crc = x25_crc(body[1:] + bytes((lay.crc_extra,)))
    return body + _CRC.pack(crc)


def _fast(mav: mavlink.MAVLink, data: bytes) -> list | None:
    """Decode a datagram of unsigned MAVLink 2 frames: hot frames here, any other frame by
    pymavlink's decode (its CRC and signing rules); None if any frame is not clean."""
    out = []
    i, end = 0, len(data)
    while i < end:
        if end - i < _HEADER_LEN + 2 or data[i] != _MAGIC_V2 or data[i + 2] != 0:
            return None  # not MAVLink 2, truncated, or signed/unknown incompat flags
        mlen = data[i + 1]
        msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
        lay = _LAYOUTS.get(msgid)
        j = i + _HEADER_LEN + mlen + 2
        if j > end:
            return None
        if lay is None:  # another message: pymavlink decodes this one frame
            if mav.signing.secret_key is not None:
                return None  # signing rules, replay state: leave it all to pymavlink
            try:
                out.append(mav.decode(bytearray(data[i:j])))
            except mavlink.MAVError:
                return None
            i = j
            continue
        if mlen > lay.size:
            return None
        frame = data[i:j]
        if _CRC.unpack_from(frame, _HEADER_LEN + mlen)[0] != x25_crc(
            frame[1 : _HEADER_LEN + mlen] + bytes((lay.crc_extra,))
        ):
            return None  # let pymavlink report it
        body = frame[_HEADER_LEN : _HEADER_LEN + mlen]
        m = lay.message(body + bytes(lay.size - mlen))
        m._signed = False
        m._msgbuf = bytearray(frame)
        m._payload = bytearray(frame[6 : _HEADER_LEN + mlen])  # as pymavlink (from byte 6)
        m._crc = _CRC.unpack_from(frame, _HEADER_LEN + mlen)[0]
        m._header = mavlink.MAVLink_header(msgid, 0, frame[3], mlen, frame[4], frame[5], frame[6])
        out.append(m)
        i = j
    return out


def parse_datagram(mav: mavlink.MAVLink, data: bytes) -> list:
    """The messages of one complete datagram (BAD_DATA included, as pymavlink returns them).

    A partial frame left in mav's buffer by an earlier datagram is dropped first: a UDP
    datagram is complete, so a truncated one cannot swallow the next.
    """
    msgs = _fast(mav, data)
    if msgs is not None:
        mav.total_packets_received += len(msgs)
        return msgs
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    return mav.parse_buffer(data) or []


def send(mav: mavlink.MAVLink, msg: Any) -> None:
    """``mav.send(msg)`` with the fast pack: write the frame, advance seq and the counters."""
    buf = pack(msg, mav)
    mav.file.write(buf)
    mav.seq = (mav.seq + 1) % 256
    mav.total_packets_sent += 1
    mav.total_bytes_sent += len(buf)
    if mav.send_callback is not None:
        mav.send_callback(msg, *mav.send_callback_args, **mav.send_callback_kwargs)


def recv_datagram(conn: Any) -> list | None:
    """The messages of the next datagram waiting on a pymavlink UDP connection (its peer
    bookkeeping as ``conn.recv`` does it); None when nothing is waiting. Socket errors
    other than "nothing waiting" propagate."""
    data = conn.recv()
    if not data:
        return None
    return parse_datagram(conn.mav, data)
